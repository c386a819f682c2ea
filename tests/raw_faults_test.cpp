// Faults as a recording shows them (issue 21): injected into the samples with the
// simulator, found by the channel-health check before demodulation (flat channels,
// flat tops) or by the calibrated solve (reversals it would absorb), with the healthy
// axes kept and nothing named on clean recordings.
#include <gtest/gtest.h>

#include <algorithm>

#include <cmath>
#include <cstdio>
#include <set>

#include "acquisition/channel_health.h"
#include "acquisition/coupling_simulator.h"
#include "acquisition/demodulator.h"
#include "acquisition/faults.h"
#include "acquisition/recording_simulator.h"
#include "acquisition/span_check.h"
#include "estimation/gauge.h"
#include "io/helmet_presets.h"
#include "network/localize.h"

namespace opmloc {
namespace {

struct Helmet {
  Layout nominal, truth;
};

Helmet helmet(const std::string& preset, std::uint64_t seed) {
  Helmet h;
  h.nominal = helmet_preset(preset);
  h.truth = perturb_layout(h.nominal, 0.004, 8 * kPi / 180, seed);
  return h;
}

SimulatedRecording record(const Helmet& h, std::uint64_t seed, const std::vector<std::string>& faults) {
  RecordingSimOptions rs;
  rs.seed = seed;
  rs.duration_per_source = 0.25;
  rs.faults = parse_faults(faults, h.truth);
  return simulate_recording(h.truth, rs);
}

std::set<std::string> named(const std::vector<Diagnostic>& diagnostics) {
  std::set<std::string> out;
  for (const Diagnostic& d : diagnostics) out.insert(d.kind_name() + " " + d.sensors.at(0));
  return out;
}

std::set<std::string> named(const PosesFile& P) {
  std::set<std::string> out;
  for (const auto& d : P.diagnostics) out.insert(d.kind_name() + " " + d.sensors.at(0));
  return out;
}

// RMS position error (m) of the ok sensors but `skip`, after a rigid fit to the truth.
double rms_others(const PosesFile& P, const Layout& truth, const std::string& skip) {
  std::vector<Vec3d> a, b;
  for (int i = 0; i < truth.num_sensors(); ++i)
    if (P.sensors[i].ok() && truth.sensors()[i].id != skip) {
      a.push_back(P.sensors[i].pose.position);
      b.push_back(truth.sensors()[i].pose.position);
    }
  const SE3 T = fit_rigid(a, b);
  double s = 0;
  for (size_t k = 0; k < a.size(); ++k) s += (T.apply(a[k]) - b[k]).squaredNorm();
  return std::sqrt(s / static_cast<double>(a.size()));
}

TEST(ChannelHealth, FlatZeroAxisIsDeadAndTheSensorsOtherAxesAreKept) {
  const Helmet h = helmet("adult16", 3);
  const SimulatedRecording rec = record(h, 11, {"flat-axis:S005/2"});
  DemodReport rep;
  const CouplingSet C = demodulate(rec.info, rec.samples, DemodOptions{}, &rep, &h.nominal);
  EXPECT_EQ(named(C.diagnostics), (std::set<std::string>{"dead_axis S005"}));
  EXPECT_EQ(C.diagnostics[0].axis, 2);
  int into = 0;
  for (const Measurement& m : C.measurements) {
    if (m.receiver != "S005") continue;
    ++into;
    EXPECT_LT(m.covariance(0, 0), 1e-20);              // axis 0: a reading
    EXPECT_NEAR(m.covariance(2 * 3, 2 * 3), 1e-4, 1e-12);  // axis 2: no reading
    EXPECT_EQ(m.coupling(2, 0), 0.0);
  }
  EXPECT_GT(into, 5);
  const PosesFile P = localize(h.nominal, C);
  EXPECT_EQ(named(P), (std::set<std::string>{"dead_axis S005"}));
  EXPECT_TRUE(P.sensors[4].ok());
}

// An axis that reads noise only (an open loop, a sensor off its resonance): not flat, so
// the channel-health check passes it; its couplings carry no field, which the dead-channel
// test finds after demodulation. The sensor keeps its other two axes and stays ok, and
// nothing else is named.
TEST(ChannelHealth, NoiseOnlyAxisIsDeadFromItsCouplingsAndTheOtherAxesAreKept) {
  const Helmet h = helmet("adult16", 5);
  const SimulatedRecording rec = record(h, 13, {"dead-axis:S006/1"});
  const CouplingSet C = demodulate(rec.info, rec.samples, DemodOptions{}, nullptr, &h.nominal);
  EXPECT_TRUE(C.diagnostics.empty()) << diagnostics_to_json(C.diagnostics).dump();  // nothing wrong with its samples
  const PosesFile P = localize(h.nominal, C);
  EXPECT_EQ(named(P), (std::set<std::string>{"dead_axis S006"}));
  for (const auto& e : P.sensors) EXPECT_TRUE(e.ok()) << e.id;
  const SimulatedRecording twin = record(h, 13, {});
  const PosesFile clean = localize(h.nominal, demodulate(twin.info, twin.samples, DemodOptions{}, nullptr, &h.nominal));
  EXPECT_TRUE(named(clean).empty());
  const double others = rms_others(P, h.truth, "S006"), base = rms_others(clean, h.truth, "S006");
  std::printf("[ raw faults ] noise-only axis: others %.1f um vs %.1f um without the fault\n", others * 1e6, base * 1e6);
  EXPECT_LE(others, 1.3 * base);
}

TEST(ChannelHealth, ClipBelowTheRangeIsSaturatedAndOnlyThatChannelNamed) {
  const Helmet h = helmet("adult16", 4);
  const SimulatedRecording rec = record(h, 12, {"clip:S007/1/0.6nT"});
  const CouplingSet C = demodulate(rec.info, rec.samples, DemodOptions{}, nullptr, &h.nominal);
  EXPECT_EQ(named(C.diagnostics), (std::set<std::string>{"saturated S007"}));
  const PosesFile P = localize(h.nominal, C);
  EXPECT_EQ(named(P), (std::set<std::string>{"saturated S007"}));
  for (const auto& e : P.sensors) EXPECT_TRUE(e.ok()) << e.id;
}

// A float32 rail at the linear range itself (a vendor file: 4e-9 stored as 3.99999998e-9),
// reached because the channel's baseline sits near it.
TEST(ChannelHealth, Float32RailAtTheRangeFromTheBaselineIsSaturated) {
  const Helmet h = helmet("adult16", 5);
  SimulatedRecording rec = record(h, 13, {});
  const int C = static_cast<int>(rec.info.channels.size()), c = 3 * 9 + 1;  // S010 axis 1
  const float rail = 4e-9f;
  for (long n = 0; n < rec.info.samples; ++n) {
    double& x = rec.samples[static_cast<size_t>(n) * C + c];
    if (std::isfinite(x)) x = std::clamp(x + 3.6e-9, -double(rail), double(rail));
  }
  const CouplingSet S = demodulate(rec.info, rec.samples, DemodOptions{}, nullptr, &h.nominal);
  EXPECT_EQ(named(S.diagnostics), (std::set<std::string>{"saturated S010"}));
}

TEST(ChannelHealth, CleanRecordingsNameNothing) {
  int alarms = 0, channels = 0;
  for (std::uint64_t seed = 0; seed < 3; ++seed) {
    const Helmet h = helmet("adult16", 20 + seed);
    const SimulatedRecording rec = record(h, 30 + seed, {});
    const ChannelHealth H = check_channel_health(rec.info, rec.samples, &h.nominal);
    alarms += static_cast<int>(H.diagnostics.size());
    channels += static_cast<int>(rec.info.channels.size());
    EXPECT_TRUE(H.diagnostics.empty()) << diagnostics_to_json(H.diagnostics).dump();
  }
  std::printf("channel health on clean recordings: %d alarms over %d channels\n", alarms, channels);
}

TEST(ChannelHealth, RunsFindFlatTopsAndDropouts) {
  std::vector<double> y(100);
  for (int n = 0; n < 100; ++n) y[n] = 1e-10 * std::sin(0.3 * n);
  for (int n = 10; n < 14; ++n) y[n] = 2e-10;   // a flat top at the maximum
  for (int n = 50; n < 80; ++n) y[n] = 0.5e-10; // a dropout
  const ChannelRuns r = channel_runs(y, 100, 1, 0, {}, ChannelHealthOptions{});
  ASSERT_EQ(r.tops.size(), 1u);
  EXPECT_EQ(r.tops[0].start, 10);
  EXPECT_EQ(r.topped, 4);
  ASSERT_EQ(r.flat_runs.size(), 1u);
  EXPECT_EQ(r.flat, 30);
}

// A dropout within a span is left out and counted; the same samples outside every span
// (e.g. the baseline before the trigger, which no fit uses) are not reported.
TEST(ChannelHealth, DropoutsOutsideTheSchedulesSpansAreNotCounted) {
  const Helmet h = helmet("adult16", 21);
  SimulatedRecording rec = record(h, 31, {});
  const size_t C = rec.info.channels.size();
  const Span first = rec.info.schedule.front();
  const long a = first.start + 10, b = a + 300;
  ASSERT_LT(b, first.stop);
  size_t c = 0;  // a receiver of the span (the emitter's own channels are blind while it emits)
  while (c < C && rec.info.channels[c].sensor == first.source) ++c;
  ASSERT_LT(c, C);
  for (long n = a; n < b; ++n) rec.samples[n * C + c] = rec.samples[a * C + c];
  const auto dropout_warning = [](const ChannelHealth& H) {
    for (const auto& w : H.warnings)
      if (w.find("dropouts") != std::string::npos) return w;
    return std::string();
  };
  const std::string inside = dropout_warning(check_channel_health(rec.info, rec.samples, &h.nominal));
  EXPECT_EQ(inside.rfind("300 samples in runs of identical samples", 0), 0u) << inside;
  RecordingInfo outside = rec.info;  // no span over [a, b) any more
  outside.schedule.erase(std::remove_if(outside.schedule.begin(), outside.schedule.end(),
                                        [&](const Span& s) { return s.start < b && s.stop > a; }),
                         outside.schedule.end());
  ASSERT_LT(outside.schedule.size(), rec.info.schedule.size());
  EXPECT_EQ(dropout_warning(check_channel_health(outside, rec.samples, &h.nominal)), "");
}

// With --calibrate full a reversed coil fits as a 180 degree turn of that coil; the turn
// lies ~90 prior std from the model and the reversal within 5: named and undone.
TEST(AbsorbedPolarity, ReversedCoilUnderFullCalibrationIsNamedAndUndone) {
  Tolerances t;
  t.gain = t.moment = 0.03;
  t.axis = t.coil_axis = 2 * kPi / 180;
  Helmet h = helmet("adult32", 6);
  h.truth = miscalibrate(h.truth, t, 6);
  set_tolerances(&h.nominal, t);
  set_tolerances(&h.truth, t);
  CouplingSimOptions cs;
  cs.noise_density = 200e-15;
  cs.window = 0.5;
  cs.seed = 16;
  LocalizeOptions lo;
  lo.calibration = CalibrationLevel::kFull;
  const PosesFile clean = localize(h.nominal, simulate_couplings(h.truth, cs), lo);
  EXPECT_TRUE(clean.diagnostics.empty());
  cs.faults = parse_faults({"polarity:S012/1"}, h.truth);
  const PosesFile P = localize(h.nominal, simulate_couplings(h.truth, cs), lo);
  EXPECT_EQ(named(P), (std::set<std::string>{"coil_polarity S012"}));
  const double ratio = rms_others(P, h.truth, "S012") / rms_others(clean, h.truth, "S012");
  std::printf("reversed coil, calibrate full: others' RMS %.2f x clean\n", ratio);
  EXPECT_LT(ratio, 1.3);
}

TEST(SpanCheck, ScheduleRefusesSpansTooShortForTheirCarriers) {
  const Layout L = helmet_preset("adult4");
  RecordingSimOptions o;
  o.duration_per_source = 0.05;  // 42 ms at 18 Hz after settling: 0.76 cycles
  try {
    plan_acquisition(L, o);
    ADD_FAILURE() << "accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("carrier cycles"), std::string::npos) << e.what();
  }
  o.duration_per_source = 0.075;  // 1.2 cycles: the cubic drift takes most of it
  try {
    plan_acquisition(L, o);
    ADD_FAILURE() << "accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("inflated"), std::string::npos) << e.what();
  }
  o.duration_per_source = 0.1;
  EXPECT_NO_THROW(plan_acquisition(L, o));
  for (const std::string protocol : {"tdm", "fdm", "cdm"}) {  // the default spans: nearly orthogonal
    RecordingSimOptions d;
    d.protocol = protocol_from_string(protocol);
    const RecordingInfo info = plan_acquisition(L, d);
    double worst = 1;
    for (const Span& s : info.schedule)
      for (const Drive& dr : s.drives) worst = std::max(worst, drive_inflation(s, dr, info.sample_rate, 50));
    EXPECT_LT(worst, 3.0) << protocol;
  }
}

// A recording made otherwise (a FIF and a schedule from another tool) whose drives hold
// less than one carrier cycle: the demodulator refuses it, saying why, instead of
// couplings with mm errors that localize as ok; asked to, it demodulates with a warning.
TEST(SpanCheck, DemodulatorRefusesSpansTooShortForTheirCarriers) {
  const Helmet h = helmet("adult16", 7);
  SimulatedRecording rec = record(h, 17, {});
  DemodReport rep;
  demodulate(rec.info, rec.samples, DemodOptions{}, &rep, &h.nominal);
  for (const std::string& w : rep.warnings) EXPECT_EQ(w.find("too short"), std::string::npos) << w;
  for (Span& s : rec.info.schedule)
    for (Drive& d : s.drives) d.stop = d.start + static_cast<long>(0.05 * rec.info.sample_rate);
  try {
    demodulate(rec.info, rec.samples, DemodOptions{}, nullptr, &h.nominal);
    ADD_FAILURE() << "demodulated";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("carrier cycles"), std::string::npos) << e.what();
  }
  DemodOptions anyway;
  anyway.allow_short_spans = true;
  const CouplingSet C = demodulate(rec.info, rec.samples, anyway, &rep, &h.nominal);
  EXPECT_FALSE(C.measurements.empty());
  bool warned = false;
  for (const std::string& w : rep.warnings) warned |= w.find("too short") != std::string::npos;
  EXPECT_TRUE(warned);
}

// The acceptance of issue 21 for short spans, at spans the cycle count alone lets
// through (0.07 s: 1.1 cycles of 18 Hz behind 100-200 Hz low-passes, whose settling
// leaves less), recorded as another tool would: either a refusal that says why, or every
// sensor within 3 x its reported std.
TEST(SpanCheck, ShortSpansAreRefusedOrEverySensorIsWithinItsStd) {
  int refused = 0, accepted = 0;
  for (double per_source : {0.07, 0.075, 0.1}) {
    const Helmet h = helmet("adult32", 9);
    RecordingSimOptions rs;
    rs.seed = 19;
    rs.duration_per_source = per_source;
    rs.bandwidth_lo = 100;
    rs.bandwidth_hi = 200;
    rs.delay = 1.2e-3;
    rs.allow_short_spans = true;  // a recording made otherwise
    const SimulatedRecording rec = simulate_recording(h.truth, rs);
    CouplingSet C;
    try {
      C = demodulate(rec.info, rec.samples, DemodOptions{}, nullptr, &h.nominal);
    } catch (const InputError& e) {
      ++refused;
      EXPECT_NE(std::string(e.what()).find("too few carrier cycles"), std::string::npos) << e.what();
      continue;
    }
    ++accepted;
    const PosesFile P = localize(h.nominal, C);
    std::vector<Vec3d> a, b;
    for (int i = 0; i < h.truth.num_sensors(); ++i) {
      a.push_back(P.sensors[i].pose.position);
      b.push_back(h.truth.sensors()[i].pose.position);
    }
    const SE3 T = fit_rigid(a, b);
    double worst = 0;
    for (size_t i = 0; i < a.size(); ++i) {
      const double std = std::sqrt(P.sensors[i].covariance.topLeftCorner<3, 3>().trace());
      worst = std::max(worst, (T.apply(a[i]) - b[i]).norm() / std);
    }
    std::printf("%.3f s per source: demodulated, worst sensor at %.2f x its std\n", per_source, worst);
    EXPECT_LT(worst, 3.0) << per_source << " s per source";
  }
  EXPECT_GE(refused, 1);
  EXPECT_GE(accepted, 1);
}

}  // namespace
}  // namespace opmloc
