// opmloc/acquisition/raw_input.h — any recording the demodulator can read, as a
// RecordingInfo and its samples (T): opmloc's own recording directory (docs/recording.md),
// a FIF raw file (MNE, FieldLine; io/fif_reader.h), or a FIL/BIDS `_meg.bin` with its
// `_channels.tsv` and `_meg.json` (io/fil_reader.h).
//
// For vendor files the layout names each sensor's channels (`channels`, INTERFACES.md),
// the schedule gives the drive program in seconds from time 0, and time 0 is the first
// rising edge of the trigger channel (or `t0`). What a real file does not carry is
// derived, never assumed from NaNs or flags: a source's own channels are left out during
// its spans, samples at or beyond the linear range are left out (flagged "nonlinear"),
// unknown channels are ignored and missing ones reported.
#pragma once

#include <cmath>
#include <string>
#include <vector>

#include "acquisition/recording.h"
#include "acquisition/schedule.h"
#include "io/couplings_io.h"
#include "io/fil_reader.h"
#include "io/layout.h"

namespace opmloc {

/// Linear range assumed for vendor files when neither the layout nor the option gives
/// one (T): opmloc simulate's default.
inline constexpr double kDefaultLinearRange = 4e-9;

struct RawInputOptions {
  std::string layout;    ///< layout file (vendor files)
  std::string schedule;  ///< schedule file (vendor files)
  std::string trigger;   ///< trigger channel name
  double t0 = std::nan("");  ///< s from the first sample to time 0 (instead of the trigger)
  double linear_range = 0;   ///< T (0: the layout's sensor_model.linear_range, else the default)
  std::vector<std::string>* warnings = nullptr;  ///< missing channels etc. (optional)
  /// InputError "field: reason" for a linear range or t0 out of its range.
  void validate() const;
};

/// Reads a recording directory, a .fif or a _meg.bin. Throws InputError "file: key: reason".
RecordingInfo read_any_recording(const std::string& path, const RawInputOptions& options,
                                 std::vector<double>* samples);

/// A vendor recording as read from its file: channel names and samples in SI.
struct VendorSamples {
  std::vector<std::string> names;
  double sample_rate = 0, line_frequency = 0;
  long samples = 0;
  const std::vector<double>* data = nullptr;  ///< [samples, names], T for magnetometers
  /// The same buffer when nothing else needs it afterwards: the picked channels are then
  /// compacted in it and it becomes the recording's samples (no second copy of the
  /// recording, whose fresh pages the kernel would zero; issue 25). Null: copied.
  std::vector<double>* consumable = nullptr;
  std::vector<std::pair<long, long>> gaps;    ///< sample ranges with no data (FIF skips)
};

/// A FIL/BIDS recording's samples as a vendor's: channels with status "bad" in its
/// _channels.tsv get an empty name (no layout picks them; one warning lists them).
VendorSamples fil_vendor_samples(const FilRaw& fil, const std::string& path, std::vector<std::string>* warnings);

/// The recording the demodulator needs from a vendor's samples: the layout's channels
/// picked by name (missing ones reported in `warnings`), the schedule placed at time 0
/// (the trigger's first rising edge, or t0 seconds), a source's own channels left out
/// during its spans, samples at or beyond the linear range and gaps left out. `what`
/// names the input in errors.
RecordingInfo vendor_recording(const VendorSamples& v, const Layout& layout, const std::string& schedule_path,
                               const RawInputOptions& options, const std::string& what, std::vector<double>* samples);
/// The same with the schedule already read (`schedule_what` names it in errors).
RecordingInfo vendor_recording(const VendorSamples& v, const Layout& layout, const ScheduleFile& schedule,
                               const RawInputOptions& options, const std::string& what,
                               const std::string& schedule_what, std::vector<double>* samples);

/// The demodulated couplings made what `localize` reads ("the next stage accepts it"):
/// with a layout, a receiver measured on fewer axes than it has (a channel missing from
/// the file) gets its missing rows as no reading (coupling 0, sigma 0.01 T: the largest
/// sigma the format takes, no information; a `dead_axis` diagnostic reports it);
/// a pair whose values the reader refuses (sigmas beyond 0.01 T from a misplaced schedule,
/// variances that underflow from a wrong calibration factor) is dropped, one warning
/// counting them. Returns the number dropped.
int conform_couplings(CouplingSet* set, const RecordingInfo& info, const Layout* layout,
                      std::vector<std::string>* warnings);

/// The first rising edge of a trigger channel (sample index): the first sample at or
/// above half the channel's peak after one below it. Throws InputError when it never rises.
long first_rising_edge(const std::vector<double>& data, long samples, size_t channels, size_t channel,
                       const std::string& what);

}  // namespace opmloc
