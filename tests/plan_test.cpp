// `opmloc plan` (planning/plan.h): the structure of a program (groups, carriers, blind
// emitters, amplitudes), its search (targets, max_duration), and a program played by the
// simulator and localized, against its own prediction.
#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <set>

#include "acquisition/coupling_simulator.h"
#include "acquisition/demodulator.h"
#include "acquisition/recording_simulator.h"
#include "estimation/metrics.h"
#include "io/helmet_presets.h"
#include "network/localize.h"
#include "math/statistics.h"
#include "planning/plan.h"
#include "test_util.h"

using namespace opmloc;

namespace {

PlanOptions quick_options() {
  PlanOptions o;
  o.target_position = 100e-6;
  o.target_axis = 0.5 * kPi / 180;
  return o;
}

using GroupKey = std::pair<double, double>;

std::map<GroupKey, std::vector<const ScheduleFile::TimedSpan*>> groups_of(const ScheduleFile& s) {
  std::map<GroupKey, std::vector<const ScheduleFile::TimedSpan*>> g;
  for (const auto& t : s.timed) g[{t.t_start, t.t_stop}].push_back(&t);
  return g;
}

TEST(Plan, GroupsEmitAtOnceOnDistinctGridCarriersAndEmittersDoNotReceive) {
  const Layout L = helmet_preset("adult32");
  PlanOptions o = quick_options();
  o.band_lo = 30;
  o.band_hi = 40;
  const PlanResult r = plan_drives(L, o);
  const auto groups = groups_of(r.schedule);
  ASSERT_GE(groups.size(), 2u);
  EXPECT_EQ(static_cast<int>(groups.size()), r.chosen.groups);
  double end = 0;
  for (const auto& [key, spans] : groups) {
    const double window = key.second - key.first - o.settle;
    std::set<std::string> emitters;
    std::set<long> cycles;  // carrier x window: whole numbers, all distinct
    for (const auto* sp : spans) {
      emitters.insert(sp->source);
      for (const auto& d : sp->drives) {
        const double k = d.drive.frequency * window;
        EXPECT_NEAR(k, std::round(k), 1e-6) << "carrier off the grid of the window";
        EXPECT_TRUE(cycles.insert(std::lround(k)).second) << "two coils of a group on one carrier";
        EXPECT_TRUE(d.drive.frequency < o.band_lo - 1e-9 || d.drive.frequency > o.band_hi + 1e-9);
        for (int h = 1; h <= o.harmonics; ++h) EXPECT_GT(std::abs(d.drive.frequency - 50.0 * h), 0.5 / window);
        EXPECT_GE(d.drive.frequency, o.carrier_lo - 1e-9);
        EXPECT_LE(d.drive.frequency, o.carrier_hi + 1e-9);
        EXPECT_LE(std::abs(d.drive.amplitude), std::abs(d.drive.nominal_current) * (1 + 1e-12));
      }
      EXPECT_EQ(static_cast<int>(sp->drives.size()), 3);
    }
    for (const auto* sp : spans)
      for (const auto& rcv : sp->receivers) EXPECT_EQ(emitters.count(rcv), 0u) << rcv << " receives while it emits";
    end = std::max(end, key.second);
  }
  EXPECT_NEAR(end, r.chosen.duration, 1e-9);
  EXPECT_LT(r.chosen.duration, r.sequential_duration / 4);
  // The prediction travels with the schedule and survives a read.
  const ScheduleFile back = parse_schedule(schedule_to_json(r.schedule), "plan.json", L);
  ASSERT_TRUE(back.plan.is_object());
  EXPECT_DOUBLE_EQ(back.plan.at("duration").get<double>(), r.chosen.duration);
  EXPECT_DOUBLE_EQ(back.plan.at("rms_position").get<double>(), r.chosen.rms_position);
}

TEST(Plan, DrivesKeepEveryReceiverWithinItsRangeAtTheNominalLayout) {
  const Layout L = helmet_preset("adult32");
  const PlanOptions o = quick_options();
  const PlanResult r = plan_drives(L, o);
  for (const auto& [key, spans] : groups_of(r.schedule)) {
    std::map<std::string, Eigen::VectorXd> peak;  // receiver -> per axis sum of amplitudes
    for (const auto* sp : spans) {
      const Element& src = L.element(L.ref(sp->source));
      for (const auto& rid : sp->receivers) {
        const auto C = element_coupling(src, L.element(L.ref(rid)), FieldModel::kExact);
        Eigen::VectorXd s = Eigen::VectorXd::Zero(C.rows());
        for (const auto& d : sp->drives) s += C.col(d.drive.coil).cwiseAbs() * (d.drive.amplitude / d.drive.nominal_current);
        auto [it, fresh] = peak.emplace(rid, s);
        if (!fresh) it->second += s;
      }
    }
    // Receivers left out of a span still see it: a receiver's listed spans are all the
    // group's emitters within the zone, which on a 32-sensor helmet is every one.
    for (const auto& [rid, s] : peak) EXPECT_LE(s.maxCoeff(), o.headroom * o.linear_range * 1.0001) << rid;
  }
}

TEST(Plan, MeetsTargetsInTheLeastTimeAndMaxDurationTradesBoundForTime) {
  const Layout L = helmet_preset("adult32");
  PlanOptions o = quick_options();
  const PlanResult fast = plan_drives(L, o);
  EXPECT_TRUE(fast.chosen.targets_met);
  EXPECT_LE(fast.chosen.rms_position, o.target_position);
  // Every cheaper candidate the search evaluated missed the targets.
  for (const auto& c : fast.tried)
    if (c.duration < fast.chosen.duration - 1e-9) {
      EXPECT_FALSE(c.targets_met);
    }
  // A tighter target takes longer; a longer budget gives a lower bound.
  o.target_position = 0.6 * fast.chosen.rms_position;
  const PlanResult tight = plan_drives(L, o);
  EXPECT_GT(tight.chosen.duration, fast.chosen.duration);
  PlanOptions w = quick_options();
  w.max_duration = 2.5 * fast.chosen.duration;
  const PlanResult within = plan_drives(L, w);
  EXPECT_LE(within.chosen.duration, w.max_duration + 1e-9);
  EXPECT_LT(within.chosen.rms_position, fast.chosen.rms_position);
}

// One acquisition's RMS error scatters as a weighted chi^2 over the bound's position
// modes: calibrating, the common scale makes that spread wide, and the plan states its
// 90 % interval and the probability of meeting the target; with a confidence it holds the
// target against that quantile, which takes longer. Without calibration many modes
// average and the interval is narrow.
TEST(Plan, ConfidenceHoldsTheTargetForOneAcquisitionAndTakesLonger) {
  Layout L = helmet_preset("adult32");
  set_tolerances(&L, Tolerances{0.03, 0.03, 2 * kPi / 180, 2 * kPi / 180});
  PlanOptions o = quick_options();
  o.calibration = CalibrationLevel::kFull;
  o.target_position = 260e-6;
  const PlanResult mean = plan_drives(L, o);
  ASSERT_TRUE(mean.chosen.targets_met);
  const PlanCandidate& m = mean.chosen;
  EXPECT_LT(m.rms_position_low, 0.8 * m.rms_position);
  EXPECT_GT(m.rms_position_high, 1.3 * m.rms_position);
  EXPECT_LE(m.rms_position_high, std::sqrt(3.8415) * m.rms_position * 1.02);  // one mode alone: chi^2(1) at 95 %
  EXPECT_GT(m.position_target_probability, 0.5);
  EXPECT_LT(m.position_target_probability, 0.9);
  EXPECT_DOUBLE_EQ(m.position_figure, m.rms_position);
  EXPECT_DOUBLE_EQ(mean.schedule.plan.at("position_target_probability").get<double>(), m.position_target_probability);
  EXPECT_DOUBLE_EQ(mean.schedule.plan.at("rms_position_interval_90")[1].get<double>(), m.rms_position_high);

  o.confidence = 0.9;
  const PlanResult sure = plan_drives(L, o);
  ASSERT_TRUE(sure.chosen.targets_met);
  EXPECT_GT(sure.chosen.duration, m.duration);
  EXPECT_GT(sure.chosen.position_figure, sure.chosen.rms_position);
  EXPECT_LE(sure.chosen.position_figure, o.target_position);
  EXPECT_GE(sure.chosen.position_target_probability, 0.9 - 0.01);

  const PlanResult plain = plan_drives(helmet_preset("adult32"), quick_options());
  const PlanCandidate& p = plain.chosen;
  EXPECT_LT(p.rms_position_low, p.rms_position);
  EXPECT_GT(p.rms_position_high, p.rms_position);
  EXPECT_LT(p.rms_position_high / p.rms_position_low, 0.7 * m.rms_position_high / m.rms_position_low);
}

TEST(WeightedChiSquare, MatchesChiSquareForEqualWeightsAndOneWeight) {
  for (int k : {1, 5, 40, 300}) {
    const WeightedChiSquare q(std::vector<double>(k, 2.0));
    EXPECT_NEAR(q.mean(), 2.0 * k, 1e-9);
    for (double p : {0.05, 0.5, 0.95})
      EXPECT_NEAR(q.quantile(p) / (2.0 * chi2_quantile(p, k)), 1.0, k == 1 && p == 0.05 ? 0.1 : 0.025) << k << " " << p;
    EXPECT_NEAR(q.cdf(2.0 * chi2_quantile(0.7, k)), 0.7, 0.015) << k;
  }
  // One large weight over many small: the spread of the large one survives.
  std::vector<double> w(200, 1e-3);
  w.push_back(1.0);
  const WeightedChiSquare q(w);
  EXPECT_NEAR(q.quantile(0.95), chi2_quantile(0.95, 1) + 0.2, 0.15);
  EXPECT_NEAR(q.quantile(0.05), 0.2, 0.05);
  w.push_back(std::nan(""));  // a covariance gone bad: no answer rather than a wrong one
  const WeightedChiSquare bad(w);
  EXPECT_TRUE(std::isnan(bad.quantile(0.5)));
  EXPECT_TRUE(std::isnan(bad.cdf(1.0)));
}

TEST(Plan, BadOptionsAreInputErrorsNamingTheField) {
  const Layout L = helmet_preset("adult16");
  auto fails = [&](auto edit, const std::string& field) {
    PlanOptions o;
    edit(o);
    try {
      plan_drives(L, o);
      ADD_FAILURE() << "no error for " << field;
    } catch (const InputError& e) {
      EXPECT_EQ(std::string(e.what()).rfind(field, 0), 0u) << e.what();
    }
  };
  fails([](PlanOptions& o) { o.target_position = 0; }, "target_position");
  fails([](PlanOptions& o) { o.carrier_hi = 5; }, "carrier_range");
  fails([](PlanOptions& o) { o.ambient = "outdoors"; }, "ambient");
  fails([](PlanOptions& o) { o.max_duration = 0.01; }, "max_duration");
  fails([](PlanOptions& o) { o.headroom = 2; }, "headroom");
  fails([](PlanOptions& o) { o.confidence = 1; }, "confidence");
  fails([](PlanOptions& o) { o.confidence = 0.2; }, "confidence");
  // A layout whose sensors are out of each other's zone (positions in the wrong unit):
  // no program localizes any sensor, which is an error, not a bound of 0.
  Layout far = helmet_preset("adult16");
  for (int i = 0; i < far.num_sensors(); ++i) {
    Pose p = far.sensors()[i].pose;
    p.position *= 10.0;
    far.set_pose(EmitterRef::of(SensorIndex(i)), p);
  }
  try {
    plan_drives(far, PlanOptions{});
    ADD_FAILURE() << "no error for a layout nothing localizes";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("no program localizes any sensor"), std::string::npos) << e.what();
  }
}

// A program played by the simulator (a delay of the chain, 1/f noise, shielded), then
// demodulated and localized: every sensor ok and the error near the prediction (one
// 32-sensor draw scatters: weak global modes). Receivers behind low-passes near the top
// of the band are exercised by bench/plan_bench.sh (128 sensors): on 32 sensors and
// programs under a second, a low-pass missed by the response identification costs up
// to 2x (docs/plan.md).
TEST(Plan, APlayedProgramLocalizesNearItsPrediction) {
  const Layout nominal = helmet_preset("adult32");
  const Layout truth = perturb_layout(nominal, 0.004, 8.0 * kPi / 180, 23);
  PlanOptions po = quick_options();
  po.target_position = 40e-6;
  const PlanResult plan = plan_drives(nominal, po);
  double s2 = 0;
  for (std::uint64_t seed : {11, 12}) {
    RecordingSimOptions so;
    so.program = plan.schedule;
    so.ambient = "shielded";
    so.delay = 1.2e-3;
    so.seed = seed;
    const SimulatedRecording rec = simulate_recording(truth, so);
    const CouplingSet C = demodulate(rec.info, rec.samples);
    const PosesFile loc = localize(nominal, C);
    const ShapeError e = shape_error(loc.sensors, truth);
    std::printf("[ plan ] %.3f s program, seed %lu: %d sensors, %.1f um (predicted %.1f)\n", plan.chosen.duration, seed,
                e.sensors, e.rms_position * 1e6, plan.chosen.rms_position * 1e6);
    EXPECT_EQ(e.sensors, 32);
    EXPECT_LE(e.rms_position, 2.0 * plan.chosen.rms_position);
    s2 += e.rms_position * e.rms_position / 2;
  }
  EXPECT_LE(std::sqrt(s2), 1.5 * plan.chosen.rms_position);
  EXPECT_GE(std::sqrt(s2), 0.4 * plan.chosen.rms_position);
}

}  // namespace
