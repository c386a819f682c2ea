// opmloc/acquisition/channel_health.h — what a channel's own samples say about the
// channel, before any demodulation (`demodulate()` runs it first):
//   - flat: a run of identical samples (a dropout, a channel stuck at a value) is left
//     out; a channel flat (or unreadable) over nearly all its samples is dead
//     (`dead_axis`): no reading, its sensor's other axes kept;
//   - flat tops: runs of identical samples at the channel's own extremes are a rail, at
//     whatever level (a float32 copy of the linear range, a rail below it). They are left
//     out (with a margin), and named `saturated` when the schedule does not explain them:
//     no drive on, a rail below the sensors' linear range, or (with the layout) drives
//     whose predicted field at the channel stays far below the rail (the channel's own
//     baseline put it there).
// Samples of a channel's blind spans (its sensor emitting) are never looked at. A noisy
// channel that reads no coupling (gain 0) is not found here: its samples look like any
// other's; the couplings test (diagnosis/dead_channels.h) finds it.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include "acquisition/recording.h"
#include "io/diagnostic.h"
#include "io/layout.h"

namespace opmloc {

struct ChannelHealthOptions {
  /// Two samples within this fraction of the channel's largest |sample| (and 1e-18 T)
  /// are identical: float32 storage and the recorder's resolution, far below any OPM's
  /// noise per sample.
  double identical = 1e-6;
  long min_flat_run = 20;       ///< identical samples in a row: a dropout, left out
  double dead_fraction = 0.9;   ///< of the readable samples flat or non-finite: dead
  long min_top_run = 2;         ///< identical samples in a row at an extreme: a flat top
  long min_clipped = 6;         ///< samples in flat tops before a channel is called clipped
  long margin = 2;              ///< samples left out on each side of a flat top
  /// A drive whose predicted peak at the channel reaches this fraction of the rail
  /// explains a flat top (nominal poses: a near neighbour may be 2x stronger).
  double explained = 0.4;
  double linear_range = 0;      ///< T, the sensors' range (0: unknown)
  double below_range = 0.9;     ///< a rail below this fraction of the range: a fault
  double baseline = 0.5;        ///< a baseline this near the rail (fraction of it): the channel's doing
  /// Throws InputError "field: expected ..." for a value outside its meaning.
  void validate() const;
};

/// A run of identical samples [start, stop) at `value`.
struct SampleRun {
  long start = 0, stop = 0;
  double value = 0;
};

/// The measurements of one channel's samples (the maths, no decision).
struct ChannelRuns {
  long readable = 0, unreadable = 0;        ///< finite / non-finite samples outside blind spans
  long flat = 0;                            ///< samples in runs of identical samples >= min_flat_run
  std::vector<SampleRun> flat_runs;
  double hi = 0, lo = 0;                    ///< the channel's extremes
  double mean = 0;                          ///< of the readable samples (the baseline)
  std::vector<SampleRun> tops;              ///< runs of identical samples at an extreme
  long topped = 0;                          ///< samples in them
};

/// Channel c of a [samples, channels] row-major array, blind intervals (sorted,
/// disjoint) skipped.
ChannelRuns channel_runs(const std::vector<double>& y, long samples, int channels, int c,
                         const std::vector<std::pair<long, long>>& blind, const ChannelHealthOptions& o);

struct ChannelHealth {
  std::vector<SampleFlag> exclude;  ///< samples to leave out ("dead", "saturated")
  std::vector<Diagnostic> diagnostics;  ///< dead axes, clipped channels (repaired: left out)
  std::vector<int> dead;            ///< channels with no reading
  std::vector<std::string> warnings;
};

/// Every channel of the recording. `layout` (optional) predicts each drive's field at
/// each channel (nominal poses); without it, any drive on explains a flat top at or
/// beyond the linear range.
ChannelHealth check_channel_health(const RecordingInfo& info, const std::vector<double>& samples,
                                   const Layout* layout, const ChannelHealthOptions& options = {});

}  // namespace opmloc
