// `opmloc demodulate` as a library call: the channel health check, the identification
// pass, every span on every core, the response refitted on every span's phases, and the
// couplings corrected with it (acquisition/demodulator.h).
#include "acquisition/demodulator.h"
#include "acquisition/channel_health.h"
#include "acquisition/raw_input.h"
#include "acquisition/span_check.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <thread>

#include "io/file_util.h"
#include "io/parallel.h"
#include "math/stage_timer.h"

namespace opmloc {

void note_driven_exclusions(const RecordingInfo& info, DemodReport* rep) {
  const FlagSummary sum = summarize_flags(info);
  if (sum.driven.empty()) return;
  long n = 0;
  std::string names;
  for (const auto& [c, k] : sum.driven) {
    n += k;
    if (names.size() < 80) names += (names.empty() ? "" : ", ") + info.channels[c].sensor + "/" + std::to_string(info.channels[c].axis);
  }
  rep->warnings.push_back(strformat("%ld samples of %zu channel(s) beyond the linear range while a source drove "
                                    "(expected close to an emitter), left out: %s%s",
                                    n, sum.driven.size(), names.c_str(), names.size() >= 80 ? ", ..." : ""));
}

namespace {

// The health check's options: the linear range from the layout, else the simulation's.
ChannelHealthOptions health_options(const RecordingInfo& info, const Layout* L) {
  ChannelHealthOptions o;
  if (L && !L->sensors().empty() && L->sensors().front().model.linear_range)
    o.linear_range = *L->sensors().front().model.linear_range;
  else if (info.linear_range)
    o.linear_range = *info.linear_range;
  else if (L)
    o.linear_range = kDefaultLinearRange;  // what the vendor reader assumed
  return o;
}

// The health check's diagnostics, then the flags' for the channels it did not name.
std::vector<Diagnostic> health_diagnostics(const ChannelHealth& h, const std::vector<Diagnostic>& flags) {
  std::vector<Diagnostic> out = h.diagnostics;
  auto named = [&](const Diagnostic& d) {
    for (const Diagnostic& e : h.diagnostics)
      if (e.sensors == d.sensors && e.axis == d.axis) return true;
    return false;
  };
  for (const Diagnostic& d : flags)
    if (!named(d)) out.push_back(d);
  return out;
}

}  // namespace

namespace {

// Spans too short for their carriers: refused (InputError saying why), or with
// allow_short_spans a warning.
void refuse_short_spans(const std::string& why, const DemodOptions& opt, DemodReport* rep) {
  if (!opt.allow_short_spans)
    throw InputError("spans too short for their carriers (allow_short_spans demodulates them anyway): " + why);
  rep->warnings.push_back("spans too short for their carriers, couplings unreliable: " + why);
}

}  // namespace

CouplingSet demodulate(const RecordingInfo& recorded, const std::vector<double>& y, const DemodOptions& opt,
                       DemodReport* report, const Layout* layout) {
  const auto t0 = std::chrono::steady_clock::now();
  DemodReport rep;
  // Spans holding too little of their carriers give couplings with mm errors whose
  // sigmas do not say so (issue 21): refused, unless asked for (then a warning); once
  // the settling is known, also spans whose carriers the drift terms absorb.
  if (const std::string why = short_drive(recorded); !why.empty()) refuse_short_spans(why, opt, &rep);
  const ChannelHealth health = check_channel_health(recorded, y, layout, health_options(recorded, layout));
  RecordingInfo info = recorded;  // with what the health check left out
  info.flags.insert(info.flags.end(), health.exclude.begin(), health.exclude.end());
  Demodulator demod(info, y, opt);
  {
    StageTimer timer("demod: identification pass");
    demod.identify(&rep);
  }
  StageTimer timer_all("demod: every span");
  const long settle = demod.settle_samples();
  // Every span with the settling of the first response; then the response refitted on
  // every span's phases, and every coupling corrected with it.
  // The spans on every core (each writes its own slot); the phases and the report's
  // counts then summed in span order, as one thread would.
  const auto groups = simultaneous_spans(info);
  std::vector<std::vector<RawCoupling>> per_group(groups.size());
  std::vector<DemodReport> per_rep(groups.size());
  std::atomic<size_t> done{0};
  const auto main_thread = std::this_thread::get_id();
  parallel_for(groups.size(), opt.jobs, [&](size_t g) {
    const Span& s = info.schedule[groups[g].front()];
    per_group[g] = demod.raw_interval(s.start, s.stop, groups[g], settle, &per_rep[g]);
    const size_t n = ++done;
    if (opt.progress && std::this_thread::get_id() == main_thread) opt.progress(static_cast<double>(n) / groups.size());
  });
  std::vector<RawCoupling> raws;
  std::map<std::string, std::map<double, PhaseSums>> phases;
  for (size_t g = 0; g < groups.size(); ++g) {
    rep.pairs_dropped += per_rep[g].pairs_dropped;
    rep.samples_excluded += per_rep[g].samples_excluded;
    rep.carrier_inflation = std::max(rep.carrier_inflation, per_rep[g].carrier_inflation);
    for (RawCoupling& r : per_group[g]) {
      Demodulator::add_phases(r, &phases);
      raws.push_back(std::move(r));
    }
  }
  if (rep.carrier_inflation > opt.max_carrier_inflation)
    refuse_short_spans(strformat("a carrier amplitude's variance is inflated %.3g-fold by the drift polynomial, line "
                                 "terms and other drives of its span (at most %.3g accepted): the spans hold too few "
                                 "carrier cycles once settled (%.1f ms) to tell the carriers from the drift; lengthen "
                                 "the spans (duration_per_source) or raise the carriers",
                                 rep.carrier_inflation, opt.max_carrier_inflation, settle * 1e3 / info.sample_rate),
                       opt, &rep);
  if (!opt.no_response) {
    // The final estimate supersedes the identification pass's: its warnings replace those.
    for (const std::string& w : demod.response().warnings)
      rep.warnings.erase(std::remove(rep.warnings.begin(), rep.warnings.end(), w), rep.warnings.end());
    demod.set_response(estimate_response(phases, opt.delay_prior, info.sample_rate));
    rep.response = demod.response().summary;
    rep.warnings.insert(rep.warnings.end(), demod.response().warnings.begin(), demod.response().warnings.end());
    if (const std::string why = schedule_mismatch(demod.response()); !why.empty())
      rep.warnings.insert(rep.warnings.begin(), schedule_mismatch_warning(why));
  }
  CouplingSet out;
  out.measurements.resize(raws.size());
  parallel_for(raws.size(), opt.jobs, [&](size_t i) { out.measurements[i] = demod.correct(raws[i]); });
  rep.pairs = static_cast<int>(out.measurements.size());
  rep.settle_s = settle / info.sample_rate;
  if (demod.response().estimated) out.receivers = demod.response().estimates();
  out.diagnostics = health_diagnostics(health, flag_diagnostics(recorded));
  rep.warnings.insert(rep.warnings.end(), health.warnings.begin(), health.warnings.end());
  note_driven_exclusions(recorded, &rep);
  if (opt.progress) opt.progress(1.0);
  rep.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (report) *report = rep;
  return out;
}

}  // namespace opmloc
