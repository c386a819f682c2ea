// opmloc/acquisition/recording_flags.h — what a recording's saturated / nonlinear sample
// flags mean: samples beyond the linear range while a source drove are expected close to
// an emitter (left out of the demodulation, not a fault); while no drive was on, the
// channel is beyond its range under the ambient field alone (a fault, a diagnostic).
#pragma once

#include <map>
#include <string>
#include <utility>
#include <vector>

#include "acquisition/recording.h"
#include "io/diagnostic.h"

namespace opmloc {

/// The recording's saturated / nonlinear flags, with the samples in a channel's own
/// blind spans (its sensor emitting: at the rail on real hardware) never counted.
struct FlagSummary {
  /// (channel, kind) -> flagged samples while no drive was on: the channel is beyond
  /// its range under the ambient field alone, a fault.
  std::map<std::pair<int, std::string>, long> undriven;
  /// channel -> flagged samples while another source drove: expected close to an
  /// emitter (the samples are left out; not a fault of the sensor).
  std::map<int, long> driven;
};
FlagSummary summarize_flags(const RecordingInfo& info);

/// The faults among the flags (FlagSummary::undriven) as diagnostics (entries of the poses
/// file's list): one per channel and kind, the flagged samples as the statistic.
std::vector<Diagnostic> flag_diagnostics(const RecordingInfo& info);

}  // namespace opmloc
