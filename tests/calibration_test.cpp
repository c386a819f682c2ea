// Self-calibration: gains, moments and axis tilts estimated with the poses under the
// layout's tolerances, judged against the Bayesian Cramér–Rao bound of the same model;
// honest uncertainty without calibration; the calibrated layout round trip.
#include <gtest/gtest.h>

#include "acquisition/coupling_simulator.h"
#include "io/layout_json.h"
#include "estimation/crb.h"
#include "estimation/edge_model.h"
#include "estimation/metrics.h"
#include "io/helmet_presets.h"
#include "network/localize.h"
#include "test_util.h"

using namespace opmloc;
using opmloc::test::datasheet;

namespace {

CrbOptions bound_options(CalibrationLevel level) {
  return test::crb_options(200e-15, 0.5, 0.20, level);
}

CouplingSet noisy(const Layout& truth, std::uint64_t seed) {
  CouplingSimOptions o;
  o.noise_density = 200e-15;
  o.window = 0.5;
  o.seed = seed;
  return simulate_couplings(truth, o);
}

struct CalErrors {
  double axis = 0, gain = 0;  // RMS over axes: rad, relative
};

// Sensing axes (rigidly aligned like the positions) and gains against the truth.
CalErrors calibration_errors(const PosesFile& P, const Layout& truth) {
  const SE3 T = fit_to_layout(P.sensors, truth);
  double a2 = 0, g2 = 0;
  int n = 0;
  for (size_t i = 0; i < P.sensors.size(); ++i) {
    const CalibrationEstimate& c = *P.sensors[i].calibration;
    const Element& t = truth.sensors()[i];
    for (int k = 0; k < t.model.n(); ++k) {
      const Vec3d v = (T.R * c.sensing_axes[k]).normalized(), vt = t.pose.R * t.model.measure_axes[k];
      a2 += std::pow(std::acos(std::clamp(v.dot(vt), -1.0, 1.0)), 2);
      g2 += std::pow(c.gains[k] / t.gains[k] - 1.0, 2);
      ++n;
    }
  }
  return {std::sqrt(a2 / n), std::sqrt(g2 / n)};
}

}  // namespace

TEST(Calibration, MonteCarloErrorsAreAtTheBayesianBound) {
  Layout nominal = helmet_preset("adult32");
  set_tolerances(&nominal, datasheet());
  LocalizeOptions lo;
  lo.calibration = CalibrationLevel::kFull;
  double sp = 0, sa = 0, sg = 0, bp = 0, ba = 0, bg = 0, nees = 0, std_p = 0;
  const int draws = 24;
  for (int k = 0; k < draws; ++k) {
    const Layout truth = miscalibrate(perturb_layout(nominal, 0.004, 8 * kPi / 180, 100 + k), datasheet(), 200 + k);
    const PosesFile P = localize(nominal, noisy(truth, 300 + k), lo);
    ASSERT_EQ(P.summary.sensors_ok.value_or(-1), 32);
    const CrbResult crb = layout_crb(truth, bound_options(CalibrationLevel::kFull));
    const ShapeError e = shape_error(P.sensors, truth);
    const CalErrors c = calibration_errors(P, truth);
    double rp, ro;
    rms_std(P.sensors, &rp, &ro);
    sp += std::pow(e.rms_position, 2);
    sa += c.axis * c.axis;
    sg += c.gain * c.gain;
    bp += std::pow(crb.rms_position, 2);
    ba += std::pow(crb.rms_sensing_axis, 2);
    bg += std::pow(crb.rms_gain, 2);
    std_p += rp * rp;
    nees += mean_nees(P.sensors, truth, nominal, true) / 6 / draws;
    EXPECT_FALSE(P.summary.model_mismatch()) << k;
  }
  const double rp = std::sqrt(sp / bp), ra = std::sqrt(sa / ba), rg = std::sqrt(sg / bg);
  std::printf("[ calibration ] adult32, 3 %%/3 %%/2 deg/2 deg, %d draws: RMS error / Bayesian CRB: position %.3f, "
              "sensing axis %.3f, gain %.3f; NEES/dof %.3f; reported std / bound %.3f (bound %.1f um)\n", draws, rp,
              ra, rg, nees, std::sqrt(std_p / bp), 1e6 * std::sqrt(bp / draws));
  for (double r : {rp, ra, rg}) {
    EXPECT_GE(r, 0.8);
    EXPECT_LE(r, 1.25);
  }
  EXPECT_GE(nees, 0.7);
  EXPECT_LE(nees, 1.4);
}

TEST(Calibration, ExactlyCalibratedArrayStaysWithinItsOwnBound) {
  Layout nominal = helmet_preset("adult32");
  set_tolerances(&nominal, datasheet());
  LocalizeOptions lo;
  lo.calibration = CalibrationLevel::kFull;
  double sp = 0, bp = 0;
  for (int k = 0; k < 6; ++k) {
    const Layout truth = perturb_layout(nominal, 0.004, 8 * kPi / 180, 400 + k);  // the models are exact
    const PosesFile P = localize(nominal, noisy(truth, 500 + k), lo);
    sp += std::pow(shape_error(P.sensors, truth).rms_position, 2);
    bp += std::pow(layout_crb(truth, bound_options(CalibrationLevel::kFull)).rms_position, 2);
  }
  std::printf("[ calibration ] exactly calibrated array, --calibrate full: RMS error / own bound %.3f\n", std::sqrt(sp / bp));
  EXPECT_LE(std::sqrt(sp / bp), 1.25);
}

// At high SNR (3 fT/sqrt(Hz), 64 sensors) the data fix every direction R a_k tightly while
// each body frame against its tilts, and the network's rotation against the held sensor's
// tilts, are fixed by the priors alone: a plain Levenberg–Marquardt run crawled along those
// curved valleys for 100 iterations and the covariance test then called 25 of 64 sensors
// underdetermined. Solved in rounds with the frames recentred between them, it converges.
TEST(Calibration, HighSnrSolveConvergesWithEverySensorOk) {
  Layout nominal = helmet_preset("adult64");
  set_tolerances(&nominal, datasheet());
  LocalizeOptions lo;
  lo.calibration = CalibrationLevel::kFull;
  for (int k = 0; k < 2; ++k) {
    const Layout truth = miscalibrate(perturb_layout(nominal, 0.004, 8 * kPi / 180, 700 + k), datasheet(), 710 + k);
    CouplingSimOptions o;
    o.noise_density = 3e-15;
    o.window = 0.5;
    o.seed = 720 + k;
    const PosesFile P = localize(nominal, simulate_couplings(truth, o), lo);
    const int iterations = P.summary.joint->iterations;
    const double err = shape_error(P.sensors, truth).rms_position, bound = P.summary.bound_rms_position.value_or(-1.0);
    std::printf("[ calibration ] adult64 at 3 fT/sqrt(Hz), draw %d: %d iterations, %s; error %.2f um, bound %.2f um\n", k,
                iterations, P.summary.joint->termination.c_str(), err * 1e6, bound * 1e6);
    EXPECT_EQ(P.summary.sensors_ok.value_or(-1), 64);
    EXPECT_LT(iterations, 40);
    EXPECT_NE(P.summary.joint->termination.find("CONVERGENCE"), std::string::npos);
    EXPECT_NEAR(P.summary.joint->chi2_per_dof, 1.0, 0.05);
    EXPECT_LT(err, 3 * bound);
  }
}

TEST(Calibration, ScaleReferenceRemovesMostOfThePriceOfCalibrating) {
  Layout truth = helmet_preset("adult40");
  set_tolerances(&truth, datasheet());
  const double known = layout_crb(truth, bound_options(CalibrationLevel::kNone)).rms_position;
  CrbOptions o = bound_options(CalibrationLevel::kFull);
  const double free_scale = layout_crb(truth, o).rms_position;
  o.trusted = {SensorIndex(0)};
  const double trusted = layout_crb(truth, o).rms_position;
  o.trusted.clear();
  o.distances = {DistancePrior{SensorIndex(0), SensorIndex(20),
                               (truth.sensors()[0].pose.position - truth.sensors()[20].pose.position).norm(), 1e-6}};
  const double distance = layout_crb(truth, o).rms_position;
  std::printf("[ calibration ] adult40 position bound: calibration known %.1f um; calibrated %.1f um; with a trusted "
              "sensor %.1f um; with a known distance %.1f um\n", known * 1e6, free_scale * 1e6, trusted * 1e6, distance * 1e6);
  EXPECT_GT(free_scale, 4 * known);    // the free global scale
  EXPECT_LT(trusted, 0.5 * free_scale);  // anchored
  EXPECT_LT(distance, 0.5 * free_scale);
}

TEST(Calibration, UncalibratedFitOfAMiscalibratedArrayIsFlaggedAndItsStdCoversTheError) {
  Layout nominal = helmet_preset("adult40");
  set_tolerances(&nominal, datasheet());
  const Layout truth = miscalibrate(perturb_layout(nominal, 0.004, 8 * kPi / 180, 7), datasheet(), 7);
  const PosesFile P = localize(nominal, noisy(truth, 8));
  const ShapeError e = shape_error(P.sensors, truth);
  double rp, ro;
  rms_std(P.sensors, &rp, &ro);
  std::printf("[ calibration ] uncalibrated fit: error %.0f um, reported std %.0f um (chi2/dof %.0f, mismatch %d, %s)\n",
              e.rms_position * 1e6, rp * 1e6, P.summary.joint->chi2_per_dof,
              P.summary.model_mismatch(), P.summary.joint->model_error.c_str());
  EXPECT_TRUE(P.summary.model_mismatch());
  EXPECT_FALSE(P.summary.joint->worst.empty());
  EXPECT_GE(rp, 0.5 * e.rms_position);
  EXPECT_LE(rp, 3.0 * e.rms_position);
}

TEST(Calibration, WellCalibratedArrayRaisesNoMismatch) {
  Layout nominal = helmet_preset("adult64");
  set_tolerances(&nominal, datasheet());
  int mismatches = 0;
  for (int k = 0; k < 4; ++k) {
    const Layout truth = perturb_layout(nominal, 0.004, 8 * kPi / 180, 600 + k);
    const PosesFile P = localize(nominal, noisy(truth, 700 + k));
    ASSERT_TRUE(P.summary.joint.has_value());
    mismatches += P.summary.model_mismatch();
  }
  EXPECT_EQ(mismatches, 0);
}

TEST(Calibration, CalibratedLayoutGivesTheSamePosesWithinTheirUncertainty) {
  Layout nominal = helmet_preset("adult32");
  set_tolerances(&nominal, datasheet());
  const Layout truth = miscalibrate(perturb_layout(nominal, 0.004, 8 * kPi / 180, 11), datasheet(), 11);
  const CouplingSet C = noisy(truth, 12);
  LocalizeOptions lo;
  lo.calibration = CalibrationLevel::kFull;
  Layout calibrated;
  const PosesFile P = localize(nominal, C, lo, &calibrated);
  const Layout reread = parse_layout(layout_to_json(calibrated), "calibrated.json");
  // The next session with the calibrated array, without calibrating again.
  const PosesFile Q = localize(reread, C);
  const ShapeError a = shape_error(P.sensors, truth), b = shape_error(Q.sensors, truth);
  double worst = 0;
  for (size_t i = 0; i < P.sensors.size(); ++i) {
    const double d = (P.sensors[i].pose.position - Q.sensors[i].pose.position).norm();
    worst = std::max(worst, d / std::sqrt(P.sensors[i].covariance.block<3, 3>(0, 0).trace()));
  }
  std::printf("[ calibration ] calibrated layout: %.1f um (calibrating) vs %.1f um (reusing it), worst difference "
              "%.2f sigma, chi2/dof %.3f\n", a.rms_position * 1e6, b.rms_position * 1e6, worst,
              Q.summary.joint->chi2_per_dof);
  EXPECT_LE(worst, 1.0);
  EXPECT_FALSE(Q.summary.model_mismatch());
  EXPECT_LT(reread.sensors()[0].model.tolerances.gain, 0.03);  // shrunk to the posterior
}

TEST(Calibration, NeedsTolerancesAsItsPriors) {
  const Layout nominal = helmet_preset("adult8");
  LocalizeOptions lo;
  lo.calibration = CalibrationLevel::kGains;
  try {
    localize(nominal, simulate_couplings(nominal, CouplingSimOptions{}), lo);
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("tolerances"), std::string::npos) << e.what();
  }
}

// The calibrated edge's whitened Jacobians against central differences of its residual,
// for every block it touches (poses on their manifold, the calibration parameters with
// the tilts' exponential map, the chain and receiver curvatures).
TEST(Calibration, EdgeJacobiansMatchCentralDifferences) {
  Layout L = helmet_preset("adult8");
  set_tolerances(&L, datasheet());
  const Layout truth = miscalibrate(perturb_layout(L, 0.004, 0.1, 3), datasheet(), 3);
  CouplingSet C = noisy(truth, 4);
  for (auto& m : C.measurements) m.frequency = {18.0, 42.0, 78.0};
  C.receivers.clear();
  C.receivers["S002"].gain_curvature_std = 1e-7;
  const MeasurementGraph g = MeasurementGraph::build(L, C);
  NetworkState x = NetworkState::nominal(L);
  std::mt19937_64 rng(5);
  std::normal_distribution<double> n01;
  for (auto& c : x.calib)
    for (int k = 0; k < c.size(); ++k) c(k) = 0.02 * n01(rng);
  x.chain = Eigen::VectorXd::Constant(1, 3e-7);
  x.receiver_curvature = Eigen::VectorXd::Constant(L.num_sensors(), -2e-7);
  int checked = 0;
  for (const Edge& e : g.edges()) {
    if (e.receiver.value != 1) continue;
    ++checked;
    EdgeLinearization lin;
    linearize_edge(L, x, e, FieldModel::kExact, EdgeJacobians::kAll, &lin);
    auto residual = [&](const NetworkState& y) {
      EdgeLinearization l;
      linearize_edge(L, y, e, FieldModel::kExact, EdgeJacobians::kNone, &l);
      return Eigen::VectorXd(l.residual);
    };
    auto check = [&](const BlockJacobian& J, int col, auto perturb, double h, const char* what) {
      NetworkState a = x, b = x;
      perturb(&a, h);
      perturb(&b, -h);
      const Eigen::VectorXd num = (residual(a) - residual(b)) / (2 * h);
      const double scale = std::max(num.norm(), 1e-6);
      EXPECT_LE((J.col(col) - num).norm() / scale, 1e-5) << what << " " << col;
    };
    const int s = e.source.index, r = e.receiver.value;
    for (int k = 0; k < 6; ++k) {
      const double h = k < 3 ? 1e-7 : 1e-6;
      check(lin.J_src_geom, k, [&](NetworkState* y, double d) { Vec6d v = Vec6d::Zero(); v(k) = d; y->pose[s] = pose_plus(y->pose[s], v); }, h, "source pose");
      check(lin.J_rcv_pose, k, [&](NetworkState* y, double d) { Vec6d v = Vec6d::Zero(); v(k) = d; y->pose[r] = pose_plus(y->pose[r], v); }, h, "receiver pose");
    }
    for (int k = 0; k < x.calib[s].size(); ++k) {
      check(lin.J_src_calib, k, [&](NetworkState* y, double d) { y->calib[s](k) += d; }, 1e-6, "source calibration");
      check(lin.J_rcv_calib, k, [&](NetworkState* y, double d) { y->calib[r](k) += d; }, 1e-6, "receiver calibration");
    }
    check(lin.J_chain, 0, [&](NetworkState* y, double d) { y->chain(0) += d; }, 1e-8, "chain curvature");
    check(lin.J_rcv_curvature, 0, [&](NetworkState* y, double d) { y->receiver_curvature(r) += d; }, 1e-8, "receiver curvature");
  }
  EXPECT_GE(checked, 5);
}
