// What the recording's saturated / nonlinear flags say: expected exclusions near an
// emitter, or faults of the channel (acquisition/recording_flags.h).
#include "acquisition/recording_flags.h"

#include <algorithm>

#include "io/fault_kind.h"
#include "io/file_util.h"
#include "math/statistics.h"

namespace opmloc {

namespace {

// Samples of [a, b) not covered by the sorted, disjoint intervals `iv`.
long uncovered(long a, long b, const std::vector<std::pair<long, long>>& iv) {
  long n = b - a;
  for (const auto& [s, e] : iv) n -= std::max(0L, std::min(b, e) - std::max(a, s));
  return n;
}

}  // namespace

FlagSummary summarize_flags(const RecordingInfo& info) {
  // Per channel: its blind spans (a source's own channels while it emits: at the rail on
  // real hardware, and never evidence about the channel) and the driven spans.
  std::vector<std::vector<std::pair<long, long>>> blind(info.channels.size());
  std::vector<std::pair<long, long>> driven;
  for (const SampleFlag& f : info.flags)
    if (f.kind == SampleFlagKind::kBlind) blind[f.channel].push_back({f.start, f.stop});
  for (const Span& s : info.schedule) driven.push_back({s.start, s.stop});
  for (auto& b : blind) b = merged_intervals(std::move(b));
  driven = merged_intervals(std::move(driven));
  FlagSummary out;
  for (const SampleFlag& f : info.flags) {
    if (f.kind != SampleFlagKind::kSaturated && f.kind != SampleFlagKind::kNonlinear) continue;
    // Only the samples outside the channel's blind spans count; of those, the ones while
    // another source drives are expected near an emitter (left out, not a fault).
    std::vector<std::pair<long, long>> seen;
    long a = f.start;
    for (const auto& [s, e] : blind[f.channel]) {
      if (e <= a || s >= f.stop) continue;
      if (s > a) seen.push_back({a, s});
      a = std::max(a, e);
    }
    if (a < f.stop) seen.push_back({a, f.stop});
    for (const auto& [s, e] : seen) {
      const long idle = uncovered(s, e, driven);
      out.driven[f.channel] += (e - s) - idle;
      if (idle > 0) out.undriven[{f.channel, to_string(f.kind)}] += idle;
    }
  }
  return out;
}

std::vector<Diagnostic> flag_diagnostics(const RecordingInfo& info) {
  const FlagSummary sum = summarize_flags(info);
  std::vector<Diagnostic> out;
  for (const auto& [key, n] : sum.undriven) {
    const RecChannel& ch = info.channels[key.first];
    const double fraction = static_cast<double>(n) / std::max<long>(1, info.samples);
    Diagnostic d;
    d.kind = fault_kind_from_string(key.second);
    if (d.kind == FaultKind::kOther) d.other_kind = key.second;
    d.sensors = {ch.sensor};
    d.axis = ch.axis;
    d.statistic = static_cast<double>(n);
    d.repaired = true;
    d.evidence = std::to_string(n) + " samples (" + format_number(100 * fraction, "%.2g") + " %) " +
                 (d.kind == FaultKind::kSaturated ? "clipped" : "beyond the linear range") +
                 " while no drive was on, left out of the demodulation";
    out.push_back(std::move(d));
  }
  return out;
}

}  // namespace opmloc
