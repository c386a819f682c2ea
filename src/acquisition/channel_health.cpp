#include "acquisition/channel_health.h"
#include "io/option_checks.h"

#include <algorithm>
#include <cmath>
#include <optional>

#include "acquisition/coupling_simulator.h"
#include "io/file_util.h"

namespace opmloc {

void ChannelHealthOptions::validate() const {
  check_range(identical, 0.0, 0.1, "identical");
  check_count(min_flat_run, 2, 1L << 40, "min_flat_run");
  check_range(dead_fraction, 0.0, 1.0, "dead_fraction", LowBound::kOpen);
  check_count(min_top_run, 1, 1L << 40, "min_top_run");
  check_count(min_clipped, 1, 1L << 40, "min_clipped");
  check_count(margin, 0, 1L << 40, "margin");
  check_range(explained, 0.0, 10.0, "explained", LowBound::kOpen);
  check_range(linear_range, 0.0, 1.0, "linear_range");
  check_range(below_range, 0.0, 1.0, "below_range", LowBound::kOpen);
  check_range(baseline, 0.0, 1.0, "baseline");
}

namespace {

constexpr double kFloorT = 1e-18;  // T: identical below this whatever the channel's scale

// One channel's scan, fed sample by sample in time order (pass 1: extremes and mean;
// pass 2, once `tol` is known: runs of identical samples). Every channel's scanner is fed
// row by row, so that the row-major samples are read in their own order: two strided
// passes per channel (a stride of the whole row) were 18 % of `demodulate` on 384 channels.
struct RunScanner {
  const std::vector<std::pair<long, long>>& blind;
  const ChannelHealthOptions& o;
  ChannelRuns r;
  size_t b = 0;  // the next blind interval
  double amax = 0, tol = 0, v = 0;
  long start = -1, last = -2;

  RunScanner(const std::vector<std::pair<long, long>>& bl, const ChannelHealthOptions& op) : blind(bl), o(op) {
    r.hi = -HUGE_VAL;
    r.lo = HUGE_VAL;
  }
  bool seen(long n) {
    while (b < blind.size() && blind[b].second <= n) ++b;
    return !(b < blind.size() && n >= blind[b].first);
  }
  void first(long n, double x) {
    if (!seen(n)) return;
    if (!std::isfinite(x)) return void(++r.unreadable);
    ++r.readable;
    r.hi = std::max(r.hi, x);
    r.lo = std::min(r.lo, x);
    r.mean += x;
    amax = std::max(amax, std::abs(x));
  }
  void between() {
    if (r.readable > 0) r.mean /= static_cast<double>(r.readable);
    tol = std::max(kFloorT, o.identical * amax);
    b = 0;
  }
  void close_run() {
    const long len = last - start + 1;
    if (start < 0 || len < 2) return;
    const bool top = v >= r.hi - tol || v <= r.lo + tol;
    if (top && len >= o.min_top_run) {
      r.tops.push_back({start, last + 1, v});
      r.topped += len;
    } else if (!top && len >= o.min_flat_run) {
      r.flat_runs.push_back({start, last + 1, v});
      r.flat += len;
    }
  }
  // Runs of identical consecutive readable samples (consecutive: no blind or NaN between).
  void second(long n, double x) {
    if (r.readable == 0 || !seen(n) || !std::isfinite(x)) return;
    if (n == last + 1 && std::abs(x - v) <= tol) {
      last = n;
      return;
    }
    close_run();
    start = last = n;
    v = x;
  }
  ChannelRuns finish() {
    if (r.readable > 0) close_run();
    return std::move(r);
  }
};

// Every channel of a [samples, channels] row-major array at once.
std::vector<ChannelRuns> all_channel_runs(const std::vector<double>& y, long samples, int channels,
                                          const std::vector<std::vector<std::pair<long, long>>>& blind,
                                          const ChannelHealthOptions& o) {
  std::vector<RunScanner> sc;
  sc.reserve(channels);
  for (int c = 0; c < channels; ++c) sc.emplace_back(blind[c], o);
  for (long n = 0; n < samples; ++n) {
    const double* row = y.data() + static_cast<size_t>(n) * channels;
    for (int c = 0; c < channels; ++c) sc[c].first(n, row[c]);
  }
  for (auto& s : sc) s.between();
  for (long n = 0; n < samples; ++n) {
    const double* row = y.data() + static_cast<size_t>(n) * channels;
    for (int c = 0; c < channels; ++c) sc[c].second(n, row[c]);
  }
  std::vector<ChannelRuns> out;
  out.reserve(channels);
  for (auto& s : sc) out.push_back(s.finish());
  return out;
}

}  // namespace

ChannelRuns channel_runs(const std::vector<double>& y, long samples, int channels, int c,
                         const std::vector<std::pair<long, long>>& blind, const ChannelHealthOptions& o) {
  RunScanner s(blind, o);
  const auto at = [&](long n) { return y[static_cast<size_t>(n) * channels + c]; };
  for (long n = 0; n < samples; ++n) s.first(n, at(n));
  s.between();
  for (long n = 0; n < samples; ++n) s.second(n, at(n));
  return s.finish();
}

namespace {

// The largest field (T) the drives of the spans overlapping [a, b) put on channel (sensor
// s, axis k) at the nominal poses: sum of |coupling| x amplitude / nominal current.
double predicted_peak(const RecordingInfo& info, const Layout& L, SensorIndex s, int k, long a, long b) {
  double peak = 0;
  for (const Span& sp : info.schedule) {
    if (sp.stop <= a || sp.start >= b || sp.source == L.sensor(s).id) continue;
    const auto src = L.find(sp.source);
    if (!src) continue;
    const CouplingMatrix<double> C = element_coupling(L.element(*src), L.sensor(s), FieldModel::kDipole);
    for (const Drive& d : sp.drives)
      if (d.stop > a && d.start < b && d.coil < C.cols() && d.nominal_current > 0)
        peak += std::abs(C(k, d.coil)) * std::abs(d.amplitude) / d.nominal_current;
  }
  return peak;
}

bool driven(const RecordingInfo& info, long a, long b) {
  for (const Span& sp : info.schedule)
    for (const Drive& d : sp.drives)
      if (d.stop > a && d.start < b) return true;
  return false;
}

// Samples of the flat tops that the schedule does not explain.
long unexplained_top_samples(const RecordingInfo& info, const Layout* L, int c, const ChannelRuns& r,
                             const ChannelHealthOptions& o) {
  const RecChannel& ch = info.channels[c];
  std::optional<SensorIndex> s;
  if (L)
    if (const auto ref = L->find(ch.sensor); ref && ref->is_sensor()) s = ref->sensor();
  long n = 0;
  for (const auto& [a, b, value] : r.tops) {
    const double level = std::abs(value);
    // A rail below the sensor's range, or one the baseline nearly reaches by itself, is
    // never the drives' doing; else a drive must be on and (with the layout) strong
    // enough at this channel.
    const double toward = value > 0 ? r.mean : -r.mean;  // the baseline's part of the way to this rail
    bool explained = driven(info, a, b) && !(o.linear_range > 0 && level < o.below_range * o.linear_range) &&
                     toward < o.baseline * level;
    if (explained && s) explained = predicted_peak(info, *L, *s, ch.axis, a, b) >= o.explained * level;
    if (!explained) n += b - a;
  }
  return n;
}

Diagnostic channel_diagnostic(const RecChannel& ch, FaultKind kind, double statistic, double threshold,
                              const std::string& evidence) {
  Diagnostic d;
  d.kind = kind;
  d.sensors = {ch.sensor};
  d.axis = ch.axis;
  d.statistic = statistic;
  d.threshold = threshold;
  d.repaired = true;
  d.evidence = evidence;
  return d;
}

// Samples of [a, b) inside the intervals (sorted, disjoint).
long overlap(const std::vector<std::pair<long, long>>& in, long a, long b) {
  long n = 0;
  for (const auto& [u, v] : in) n += std::max(0L, std::min(b, v) - std::max(a, u));
  return n;
}

// The decisions for one channel: dead, dropouts, flat tops. `used`: the samples the
// schedule's spans cover (a dropout outside them, e.g. before the trigger, costs nothing
// and is not counted; empty: all).
void judge_channel(const RecordingInfo& info, const Layout* L, int c, const ChannelRuns& r,
                   const ChannelHealthOptions& o, const std::vector<std::pair<long, long>>& used, ChannelHealth* h,
                   long* dropouts) {
  const RecChannel& ch = info.channels[c];
  const long seen = r.readable + r.unreadable;
  if (seen == 0) return;
  const bool constant = r.readable > 0 && r.hi - r.lo <= std::max(kFloorT, o.identical * std::max(std::abs(r.hi), std::abs(r.lo)));
  const double bad = static_cast<double>(r.flat + r.unreadable) / static_cast<double>(seen);
  if (constant || r.readable == 0 || bad >= o.dead_fraction) {
    h->exclude.push_back({c, 0, info.samples, SampleFlagKind::kDead});
    h->dead.push_back(c);
    const std::string what = r.readable == 0 ? "no finite sample"
                             : constant      ? "every sample " + format_number(r.hi, "%.4g") + " T (a flat channel)"
                                             : format_number(100 * bad, "%.3g") + " % of the samples flat or missing";
    h->diagnostics.push_back(channel_diagnostic(ch, FaultKind::kDeadAxis, constant ? 1.0 : bad, o.dead_fraction,
                                                what + " outside its own emission: no reading, left out; the sensor's "
                                                       "other axes kept"));
    return;
  }
  for (const auto& [a, b, v] : r.flat_runs) {
    h->exclude.push_back({c, a, b, SampleFlagKind::kDead});
    *dropouts += used.empty() ? b - a : overlap(used, a, b);
  }
  if (r.topped < o.min_clipped) return;
  for (const auto& [a, b, v] : r.tops)
    h->exclude.push_back({c, std::max(0L, a - o.margin), std::min(info.samples, b + o.margin), SampleFlagKind::kSaturated});
  const long unexplained = unexplained_top_samples(info, L, c, r, o);
  const std::string levels = format_number(r.hi * 1e9, "%.4g") + " / " + format_number(r.lo * 1e9, "%.4g") + " nT";
  if (unexplained >= o.min_clipped) {
    h->diagnostics.push_back(channel_diagnostic(
        ch, FaultKind::kSaturated, static_cast<double>(unexplained), static_cast<double>(o.min_clipped),
        strformat("%ld samples in %zu flat tops at the channel's extremes (%s), %ld of them where the schedule's drives "
                  "do not reach the rail: clipped, left out",
                  r.topped, r.tops.size(), levels.c_str(), unexplained)));
  } else {
    h->warnings.push_back(strformat("%s/%d: %ld samples in flat tops at %s while a near source drove (expected), left out",
                                    ch.sensor.c_str(), ch.axis, r.topped, levels.c_str()));
  }
}

}  // namespace

ChannelHealth check_channel_health(const RecordingInfo& info, const std::vector<double>& y, const Layout* L,
                                   const ChannelHealthOptions& o) {
  o.validate();
  ChannelHealth h;
  const int C = static_cast<int>(info.channels.size());
  if (C == 0 || info.samples <= 0 || y.size() < static_cast<size_t>(info.samples) * C) return h;
  std::vector<std::vector<std::pair<long, long>>> blind(C);
  for (const SampleFlag& f : info.flags)
    if (f.kind == SampleFlagKind::kBlind && f.channel >= 0 && f.channel < C) blind[f.channel].push_back({f.start, f.stop});
  long dropouts = 0;
  for (int c = 0; c < C; ++c) blind[c] = merged_intervals(std::move(blind[c]));
  std::vector<ChannelRuns> runs = all_channel_runs(y, info.samples, C, blind, o);
  std::vector<std::pair<long, long>> used;
  for (const Span& sp : info.schedule) used.push_back({sp.start, sp.stop});
  used = merged_intervals(std::move(used));
  for (int c = 0; c < C; ++c) judge_channel(info, L, c, std::move(runs[c]), o, used, &h, &dropouts);
  if (dropouts > 0)
    h.warnings.push_back(strformat("%ld samples in runs of identical samples (dropouts) within the schedule's spans "
                                   "left out",
                                   dropouts));
  return h;
}

}  // namespace opmloc
