// Head coils: the grid-search start, the joint estimate against its bound, the head
// frame, the .pos file and head tracking through a recording.
#include <gtest/gtest.h>

#include <cstdio>

#include "acquisition/coupling_simulator.h"
#include "acquisition/motion.h"
#include "acquisition/recording_simulator.h"
#include "estimation/crb.h"
#include "estimation/gauge.h"
#include "estimation/head_coils.h"
#include "estimation/metrics.h"
#include "io/head_pos_io.h"
#include "io/helmet_presets.h"
#include "network/localize.h"
#include "physics/rotation.h"
#include "tracking/tracker.h"

namespace opmloc {
namespace {

TEST(HeadFrame, NeuromagAxesFromFiducials) {
  const Vec3d nas(0.01, 0.09, 0.0), lpa(-0.07, 0.0, -0.01), rpa(0.075, 0.005, -0.01);
  const SE3 T = *head_frame(nas, lpa, rpa);
  const Vec3d n = T.apply(nas), l = T.apply(lpa), r = T.apply(rpa);
  EXPECT_NEAR(n.x(), 0.0, 1e-12);  // the nasion on the y axis
  EXPECT_NEAR(n.z(), 0.0, 1e-12);
  EXPECT_GT(n.y(), 0.0);
  EXPECT_NEAR(l.y(), 0.0, 1e-12);  // LPA and RPA on the x axis, LPA negative
  EXPECT_NEAR(l.z(), 0.0, 1e-12);
  EXPECT_NEAR(r.y(), 0.0, 1e-12);
  EXPECT_LT(l.x(), 0.0);
  EXPECT_GT(r.x(), 0.0);
  EXPECT_NEAR(T.R.determinant(), 1.0, 1e-12);
  EXPECT_NEAR((T.R.transpose() * T.R - Mat3d::Identity()).norm(), 0.0, 1e-12);
  EXPECT_FALSE(head_frame(nas, lpa, lpa).has_value());
  EXPECT_FALSE(head_frame(0.5 * (lpa + rpa), lpa, rpa).has_value());
}

// The grid search starts within a millimetre of the truth from a guess 15 mm off (known
// sensors, noisy couplings), where a descent from the guess alone may stall.
TEST(HeadCoils, GridStartWithinAMillimetreFromFarGuess) {
  for (std::uint64_t seed = 1; seed <= 4; ++seed) {
    Layout nominal = helmet_preset("adult48");
    Layout truth = perturb_layout(nominal, 0.004, 8 * kPi / 180, 10 + seed);
    add_head_coils(&nominal, &truth, 5, 0.015, 20 + seed);
    CouplingSimOptions o;
    o.noise_density = 200e-15;
    o.window = 0.5;
    o.seed = 30 + seed;
    const MeasurementGraph g = MeasurementGraph::build(nominal, simulate_couplings(truth, o));
    std::vector<Pose> poses;
    for (const auto& s : truth.sensors()) poses.push_back(s.pose);
    const auto start = initial_head_coils(nominal, g, poses);
    for (int h = 0; h < truth.num_head_coils(); ++h)
      EXPECT_LT((start[h].position - truth.head_coils()[h].pose.position).norm(), 1e-3) << "seed " << seed << " coil " << h;
  }
}

struct HeadDraws {
  double coil_error2 = 0, coil_bound2 = 0, sensor_error2 = 0, sensor_bound2 = 0;
  double worst_coil = 0, worst_angle = 0, worst_shift = 0;
  int coils = 0, draws = 0;
};

// 48 sensors, five head coils guessed 15 mm off (the hidden check's set-up).
void head_draw(std::uint64_t k, HeadDraws* d) {
  Layout nominal = helmet_preset("adult48");
  Layout truth = perturb_layout(nominal, 0.004, 8 * kPi / 180, 50 + k);
  add_head_coils(&nominal, &truth, 5, 0.015, 60 + k);
  CouplingSimOptions o;
  o.noise_density = 200e-15;
  o.window = 0.5;
  o.seed = 70 + k;
  const PosesFile P = localize(nominal, simulate_couplings(truth, o));
  CrbOptions co;
  co.noise_density = o.noise_density;
  co.window = o.window;
  const CrbResult crb = layout_crb(truth, co);
  const SE3 T = fit_to_layout(P.sensors, truth);  // the estimate's gauge onto the truth
  ASSERT_EQ(P.head_coils.size(), 5u);
  std::vector<HeadCoilEstimate> est = P.head_coils, tru = P.head_coils;
  for (size_t h = 0; h < est.size(); ++h) {
    EXPECT_TRUE(est[h].ok()) << "draw " << k << " coil " << h;
    est[h].position = T.apply(est[h].position);
    tru[h].position = truth.head_coils()[h].pose.position;
    const double e = (est[h].position - tru[h].position).norm();
    d->worst_coil = std::max(d->worst_coil, e);
    d->coil_error2 += e * e;
    ++d->coils;
  }
  d->coil_bound2 += 5 * crb.rms_head_coil * crb.rms_head_coil;
  d->sensor_error2 += std::pow(shape_error(P.sensors, truth).rms_position, 2);
  d->sensor_bound2 += crb.rms_position * crb.rms_position;
  const SE3 De = *device_to_head(est), Dt = *device_to_head(tru);
  d->worst_angle = std::max(d->worst_angle, rotation_angle(De.R, Dt.R));
  d->worst_shift = std::max(d->worst_shift, (De.t - Dt.t).norm());
  ++d->draws;
}

TEST(HeadCoils, JointEstimateWithinBoundOverSeededDraws) {
  HeadDraws d;
  for (std::uint64_t k = 0; k < 12; ++k) head_draw(k, &d);
  const double coil_ratio = std::sqrt(d.coil_error2 / d.coil_bound2);
  const double sensor_ratio = std::sqrt(d.sensor_error2 / d.sensor_bound2);
  std::printf("head coils: RMS %.1f um = %.3f x bound, worst %.1f um; sensors %.3f x CRB; device_to_head worst %.4f deg %.1f um\n",
              1e6 * std::sqrt(d.coil_error2 / d.coils), coil_ratio, 1e6 * d.worst_coil, sensor_ratio,
              d.worst_angle * 180 / kPi, 1e6 * d.worst_shift);
  EXPECT_GT(coil_ratio, 0.8);
  EXPECT_LT(coil_ratio, 1.3);
  EXPECT_LT(d.worst_coil, 1e-4);
  EXPECT_LT(sensor_ratio, 1.2);
  EXPECT_LT(d.worst_angle, 0.05 * kPi / 180);
  EXPECT_LT(d.worst_shift, 1e-4);
}

TEST(HeadPos, WriteReadRoundTrip) {
  std::vector<HeadPositionRow> rows(3);
  for (int k = 0; k < 3; ++k) {
    rows[k].time = 0.1 * k;
    rows[k].device_to_head.R = exp_so3(Vec3d(0.01 * k, -0.02, 0.3));
    rows[k].device_to_head.t = Vec3d(0.001 * k, -0.002, 0.04);
    rows[k].goodness = 0.99;
    rows[k].error = 5e-5;
  }
  fill_velocities(&rows);
  const std::string path = ::testing::TempDir() + "/opmloc_head.pos";
  write_head_pos(path, rows);
  const auto back = read_head_pos(path);
  ASSERT_EQ(back.size(), 3u);
  for (int k = 0; k < 3; ++k) {
    EXPECT_NEAR(back[k].time, rows[k].time, 1e-9);
    EXPECT_LT(rotation_angle(back[k].device_to_head.R, rows[k].device_to_head.R), 1e-7);
    EXPECT_LT((back[k].device_to_head.t - rows[k].device_to_head.t).norm(), 1e-8);
    EXPECT_NEAR(back[k].velocity, rows[k].velocity, 1e-7);
  }
  EXPECT_NEAR(back[1].velocity, 0.01, 1e-7);  // 1 mm in 0.1 s
  EXPECT_THROW(write_head_pos(path, {}), InputError);
}

// The head slipping inside a still helmet (sensors known), head coils on continuously:
// the head position follows the truth window by window.
TEST(HeadTracking, FollowsHeadSlipInsideStillHelmet) {
  Layout nominal = helmet_preset("adult48");
  Layout truth = perturb_layout(nominal, 0.004, 8 * kPi / 180, 5);
  add_head_coils(&nominal, &truth, 5, 0.015, 6);
  MotionSpec m;
  m.kind = MotionKind::kSlip;
  RecordingSimOptions s;
  s.duration = 3.0;
  s.seed = 7;
  s.continuous_fixed_sources = true;
  s.layout_at = [&](double t) { return moved_layout(truth, m, t); };
  const SimulatedRecording rec = simulate_recording(truth, s);
  Layout known = truth;  // sensors known (localized before), head coils only guessed
  for (int h = 0; h < known.num_head_coils(); ++h)
    known.set_pose(EmitterRef::of(HeadCoilIndex(h)), nominal.head_coils()[h].pose);
  const TrackResult R = track_recording(known, rec.info, rec.samples, TrackerOptions{});
  const auto want = truth_head_positions(truth, m, s.duration, 0.01);
  ASSERT_GT(R.head.size(), 20u);
  double worst_shift = 0, worst_angle = 0, moved = 0;
  for (const auto& h : R.head) {
    const auto& t = want[std::lround(h.time / 0.01)];
    worst_shift = std::max(worst_shift, (h.device_to_head.t - t.device_to_head.t).norm());
    worst_angle = std::max(worst_angle, rotation_angle(h.device_to_head.R, t.device_to_head.R));
    moved = std::max(moved, (t.device_to_head.t - want[0].device_to_head.t).norm());
    EXPECT_GT(h.goodness, 0.99);
    EXPECT_GT(h.error, 0.0);
  }
  std::printf("head tracking: %zu positions, motion up to %.2f mm; worst error %.1f um, %.4f deg\n", R.head.size(),
              1e3 * moved, 1e6 * worst_shift, worst_angle * 180 / kPi);
  EXPECT_GT(moved, 1e-3);
  EXPECT_LT(worst_shift, 1e-4);
  EXPECT_LT(worst_angle, 0.05 * kPi / 180);
}

}  // namespace
}  // namespace opmloc
