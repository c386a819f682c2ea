// opmloc/acquisition/schedule.h — the drive program of an acquisition, independent of any
// recording: `opmloc.schedule/1` (INTERFACES.md, "Additions"). The same spans as a
// recording's schedule, every time in seconds from the trigger (time 0) instead of
// sample indices; receivers optional (default: every sensor but the source).
//
// A schedule becomes a recording's schedule once the recording's sample rate and the
// sample of time 0 are known (to_recording_schedule): times are rounded to the nearest
// sample. Waveforms (write_waveforms) are each coil's drive current (A) sampled at a
// given rate, for a DAQ or a vendor API to play.
#pragma once

#include <string>
#include <vector>

#include "acquisition/recording.h"
#include "io/json_util.h"
#include "io/layout.h"

namespace opmloc {

struct ScheduleFile {
  /// The schedule in seconds: Span/Drive start, stop and chip in seconds (as doubles).
  struct TimedDrive {
    Drive drive;
    double t_start = 0, t_stop = 0, chip = 0;
  };
  struct TimedSpan {
    std::string source;
    double t_start = 0, t_stop = 0;
    std::vector<TimedDrive> drives;
    std::vector<std::pair<double, double>> off_slots;
    std::vector<std::string> receivers;  ///< empty: every sensor but the source
  };
  std::vector<TimedSpan> timed;
  /// `"plan"`: what `opmloc plan` predicted for this program (kept through a read; null: none).
  Json plan;
};

/// A recording's schedule in seconds from its first sample.
ScheduleFile schedule_of(const RecordingInfo& info);
Json schedule_to_json(const ScheduleFile& s);
/// Parses and validates (finite, ordered times; known waveform; ids against the layout).
ScheduleFile parse_schedule(const Json& j, const std::string& file, const Layout& layout);
ScheduleFile read_schedule(const std::string& path, const Layout& layout);
void write_schedule(const std::string& path, const ScheduleFile& s);

/// Spans in samples of a recording at `sample_rate` whose time 0 is at sample `t0`
/// (spans beyond [0, samples) are clipped; a span entirely outside is an InputError).
/// Every carrier of `s` below the Nyquist frequency of sample rate fs, or an InputError
/// "sample_rate: ... cannot play <what>: spans[i] ..." (before anything is rendered).
void check_carriers(const ScheduleFile& s, double fs, const std::string& what);

std::vector<Span> to_recording_schedule(const ScheduleFile& s, const Layout& layout, double sample_rate,
                                        double t0_sample, long samples, const std::string& what);

/// Writes DIR/<source>_coil<k>.npy (float64 current in A, one column) and DIR/waveforms.json
/// (sample rate, start times) for every driven coil.
void write_waveforms(const std::string& dir, const ScheduleFile& s, double sample_rate);

}  // namespace opmloc
