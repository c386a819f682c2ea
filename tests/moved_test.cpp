// A moved sensor as a recording shows it (issue 21): 3 mm after its own emission on a
// miscalibrated helmet behind low-passes and a chain delay, localized with --calibrate
// full. The calibrated joint solve spreads the move over the neighbours (they split and
// misfit too); the moved one is found by asking again without it, keeps the couplings
// of one of its poses, and nothing else is named. One bad coupling is an outlier, not a
// move; clean recordings name neither.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <set>

#include "acquisition/coupling_simulator.h"
#include "acquisition/demodulator.h"
#include "acquisition/faults.h"
#include "acquisition/recording_simulator.h"
#include "estimation/gauge.h"
#include "io/helmet_presets.h"
#include "network/localize.h"

namespace opmloc {
namespace {

struct Helmet {
  Layout nominal, truth;
};

// A helmet drawn within the tolerances of `layout --miscalibrate gain=0.03,moment=0.03,
// axis_deg=2,coil_axis_deg=2` (or exactly as modelled: calibrated = false).
Helmet helmet(const std::string& preset, std::uint64_t seed, bool miscalibrated) {
  Helmet h;
  h.nominal = helmet_preset(preset);
  h.truth = perturb_layout(h.nominal, 0.004, 8 * kPi / 180, seed);
  if (!miscalibrated) return h;
  Tolerances t;
  t.gain = t.moment = 0.03;
  t.axis = t.coil_axis = 2 * kPi / 180;
  h.truth = miscalibrate(h.truth, t, seed);
  set_tolerances(&h.nominal, t);
  set_tolerances(&h.truth, t);
  return h;
}

// fdm behind first-order low-passes in [100, 200] Hz and a 1.2 ms delay, demodulated.
CouplingSet recorded(const Helmet& h, std::uint64_t seed, const std::vector<std::string>& faults) {
  RecordingSimOptions rs;
  rs.seed = seed;
  rs.duration_per_source = 0.25;
  rs.bandwidth_lo = 100;
  rs.bandwidth_hi = 200;
  rs.delay = 1.2e-3;
  rs.faults = parse_faults(faults, h.truth);
  const SimulatedRecording rec = simulate_recording(h.truth, rs);
  return demodulate(rec.info, rec.samples, DemodOptions{}, nullptr, &h.nominal);
}

std::set<std::string> named(const PosesFile& P) {
  std::set<std::string> out;
  for (const auto& d : P.diagnostics) out.insert(d.kind_name() + " " + d.sensors.at(0));
  return out;
}

// RMS position error (m) of the sensors but `skip`, after a rigid fit to the truth.
double rms_others(const PosesFile& P, const Layout& truth, const std::string& skip) {
  std::vector<Vec3d> a, b;
  for (int i = 0; i < truth.num_sensors(); ++i)
    if (truth.sensors()[i].id != skip) {
      a.push_back(P.sensors[i].pose.position);
      b.push_back(truth.sensors()[i].pose.position);
    }
  const SE3 T = fit_rigid(a, b);
  double s = 0;
  for (size_t k = 0; k < a.size(); ++k) s += (T.apply(a[k]) - b[k]).squaredNorm();
  return std::sqrt(s / static_cast<double>(a.size()));
}

LocalizeOptions calibrated() {
  LocalizeOptions lo;
  lo.calibration = CalibrationLevel::kFull;
  return lo;
}

// The moved sensor: early, in the middle and late in the source order (the 25th of 32:
// after its emission, seven receptions see the move; one moved later still is seen by
// one or two near couplings, no more than an outlier coupling, and is named one).
TEST(MovedSensor, MovedAfterItsEmissionOnACalibratedHelmetIsNamedAlone) {
  double worst = 0;
  const int order[] = {7, 14, 24};
  for (std::uint64_t seed = 1; seed <= 3; ++seed) {
    const Helmet h = helmet("adult32", 40 + seed, true);
    const int who = order[seed - 1];
    const std::string id = h.truth.sensors()[who].id;
    const PosesFile clean = localize(h.nominal, recorded(h, 50 + seed, {}), calibrated());
    EXPECT_TRUE(clean.diagnostics.empty()) << "seed " << seed;
    const PosesFile P = localize(h.nominal, recorded(h, 50 + seed, {"move:" + id + "/3mm@emitted"}), calibrated());
    EXPECT_EQ(named(P), (std::set<std::string>{"moved " + id})) << "seed " << seed;
    EXPECT_EQ(P.diagnostics.size(), 1u);
    for (const auto& e : P.sensors) EXPECT_EQ(e.status, e.id == id ? Status::kMoved : Status::kOk) << e.id;
    const double ratio = rms_others(P, h.truth, id) / rms_others(clean, h.truth, id);
    std::printf("seed %d, %s moved 3 mm after its emission: others' RMS %.1f um, %.2f x the same helmet without\n",
                static_cast<int>(seed), id.c_str(), rms_others(P, h.truth, id) * 1e6, ratio);
    worst = std::max(worst, ratio);
  }
  EXPECT_LT(worst, 1.3);
}

// Fault-free recordings, 16 to 48 sensors, miscalibrated (calibrated) and exact (not):
// neither `moved` nor `outlier`.
TEST(MovedSensor, CleanRecordingsNameNoMoveAndNoOutlier) {
  const std::vector<std::string> presets = {"adult16", "adult32", "adult48"};
  int alarms = 0, draws = 0;
  for (size_t k = 0; k < presets.size(); ++k)
    for (bool miscal : {true, false}) {
      const Helmet h = helmet(presets[k], 60 + 2 * k + miscal, miscal);
      const PosesFile P = localize(h.nominal, recorded(h, 70 + 2 * k + miscal, {}),
                                   miscal ? calibrated() : LocalizeOptions{});
      ++draws;
      for (const auto& d : P.diagnostics) {
        const bool alarm = d.kind == FaultKind::kMoved || d.kind == FaultKind::kOutlier;
        alarms += alarm;
        EXPECT_FALSE(alarm) << presets[k] << (miscal ? " calibrated: " : ": ") << d.kind_name() << " " << d.evidence;
      }
    }
  std::printf("clean recordings: %d moved/outlier alarms over %d draws\n", alarms, draws);
}

// One coupling off by 20 % (a glitch in its span): both its ends split on it, at a change
// point next to it; the split test refitted without its largest contributor says it is
// one coupling, so it is named an outlier, and no sensor moved.
TEST(SplitTest, OneOutlierCouplingIsNotAMove) {
  int moved = 0, outliers = 0, draws = 0;
  for (std::uint64_t seed = 1; seed <= 3; ++seed) {
    const Helmet h = helmet("adult32", 80 + seed, false);
    CouplingSimOptions cs;
    cs.noise_density = 200e-15;
    cs.window = 0.5;
    cs.seed = 90 + seed;
    CouplingSet C = simulate_couplings(h.truth, cs);
    // The first coupling a sensor receives, from its nearest emitting neighbour: it is
    // at the very start of that receiver's acquisition order.
    const std::string rcv = h.truth.sensors()[5 + 3 * seed].id;
    Measurement* bad = nullptr;
    double nearest = HUGE_VAL;
    for (Measurement& m : C.measurements) {
      if (m.receiver != rcv) continue;
      const double d = (h.truth.element(m.source_ref).pose.position -
                        h.truth.sensor(h.truth.sensor_index(rcv, "receiver")).pose.position).norm();
      if (d < nearest) nearest = d, bad = &m;
    }
    ASSERT_NE(bad, nullptr);
    bad->coupling *= 1.2;
    const PosesFile P = localize(h.nominal, C);
    ++draws;
    for (const auto& d : P.diagnostics) {
      moved += d.kind == FaultKind::kMoved;
      outliers += d.kind == FaultKind::kOutlier;
      EXPECT_NE(d.kind, FaultKind::kMoved) << "seed " << seed << ": " << d.evidence;
    }
  }
  std::printf("one bad coupling: %d moved, %d outliers named over %d draws\n", moved, outliers, draws);
  EXPECT_GE(outliers, draws);
}

}  // namespace
}  // namespace opmloc
