#include <gtest/gtest.h>

#include <random>

#include "io/poses_io.h"
#include "acquisition/coupling_simulator.h"
#include "io/layout_json.h"
#include "estimation/crb.h"
#include "estimation/edge_model.h"
#include "estimation/metrics.h"
#include "estimation/pair_estimator.h"
#include "io/helmet_presets.h"
#include "network/localize.h"
#include "test_util.h"

using namespace opmloc;
using test::random_rotation;
using test::random_unit;

namespace {

constexpr double kRho = 200e-15;  // T/sqrt(Hz), the patent's OPM noise
constexpr double kWindow = 0.2;   // s

SensorModel patent_model() { return helmet_preset("adult4").default_model; }

struct PairDraw {
  Pose truth;
  Eigen::MatrixXd coupling;
};

PairDraw draw_pair(const SensorModel& m, double sigma, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> dist(0.025, 0.15);
  std::normal_distribution<double> g;
  PairDraw d;
  d.truth.position = dist(rng) * random_unit(rng);
  d.truth.R = random_rotation(rng);
  d.coupling = relative_coupling<double>(EmitterCoils::of(m), ReceiverAxes::of(m, {}), d.truth.position, d.truth.R,
                                        FieldModel::kExact);
  for (int i = 0; i < d.coupling.size(); ++i) d.coupling.data()[i] += sigma * g(rng);
  return d;
}

Eigen::Matrix<double, 6, 1> pose_error(const Pose& est, const Pose& truth) {
  Eigen::Matrix<double, 6, 1> e;
  e.head<3>() = est.position - truth.position;
  e.tail<3>() = log_so3(est.R * truth.R.transpose());
  return e;
}

}  // namespace

TEST(PairEstimator, MonteCarloErrorIsAtTheCramerRaoBound) {
  const SensorModel m = patent_model();
  const double sigma = kRho / std::sqrt(kWindow);
  const Eigen::MatrixXd cov = Eigen::MatrixXd::Identity(9, 9) * sigma * sigma;
  std::mt19937_64 rng(2024);
  double sum_rp = 0, sum_ro = 0, nees = 0, worst = 0;
  const int draws = 300;
  for (int k = 0; k < draws; ++k) {
    const PairDraw d = draw_pair(m, sigma, rng);
    PairProblem P{&m, &m, {}, {d.coupling}, {cov}};
    PairOptions o;
    o.prior_position = d.truth.position + 0.003 * random_unit(rng);
    const PairResult r = estimate_pair(P, o);
    ASSERT_EQ(r.status, PairStatus::kOk) << r.message;
    const Mat6d crb = pair_fisher(m, m, {}, d.truth, {cov}).inverse();
    const auto e = pose_error(r.chosen.pose, d.truth);
    const double rp = e.head<3>().squaredNorm() / crb.block<3, 3>(0, 0).trace();
    const double ro = e.tail<3>().squaredNorm() / crb.block<3, 3>(3, 3).trace();
    sum_rp += rp;
    sum_ro += ro;
    worst = std::max(worst, std::sqrt(std::max(rp, ro)));
    nees += e.dot(r.chosen.covariance.ldlt().solve(e));
  }
  const double ratio_p = std::sqrt(sum_rp / draws), ratio_o = std::sqrt(sum_ro / draws);
  nees /= draws;
  std::printf("[ pair ] RMS error/CRB: position %.3f, orientation %.3f; worst %.2f; NEES/dof %.3f\n",
              ratio_p, ratio_o, worst, nees / 6);
  EXPECT_LE(ratio_p, 1.2);
  EXPECT_LE(ratio_o, 1.2);
  EXPECT_GE(nees / 6, 0.7);
  EXPECT_LE(nees / 6, 1.4);
}

TEST(PairEstimator, WindowOfCouplingsShrinksTheErrorLikeOneOverSqrtK) {
  const SensorModel m = patent_model();
  const double sigma = kRho / std::sqrt(kWindow);
  const Eigen::MatrixXd cov = Eigen::MatrixXd::Identity(9, 9) * sigma * sigma;
  std::mt19937_64 rng(5);
  std::normal_distribution<double> g;
  double sum = 0;
  const int draws = 100, K = 8;
  for (int k = 0; k < draws; ++k) {
    const PairDraw d = draw_pair(m, 0.0, rng);
    PairProblem P{&m, &m, {}, {}, {}};
    for (int w = 0; w < K; ++w) {
      Eigen::MatrixXd c = d.coupling;
      for (int i = 0; i < c.size(); ++i) c.data()[i] += sigma * g(rng);
      P.couplings.push_back(c);
      P.covariances.push_back(cov);
    }
    PairOptions o;
    o.prior_position = d.truth.position;
    const PairResult r = estimate_pair(P, o);
    ASSERT_EQ(r.status, PairStatus::kOk);
    const Mat6d crb = pair_fisher(m, m, {}, d.truth, P.covariances).inverse();
    sum += pose_error(r.chosen.pose, d.truth).head<3>().squaredNorm() / crb.block<3, 3>(0, 0).trace();
  }
  EXPECT_LE(std::sqrt(sum / draws), 1.2);
}

TEST(PairEstimator, HemisphereNeverWrongWhenThePriorIsWithinHalfTheSeparation) {
  const SensorModel m = patent_model();
  const double sigma = kRho / std::sqrt(kWindow);
  const Eigen::MatrixXd cov = Eigen::MatrixXd::Identity(9, 9) * sigma * sigma;
  std::mt19937_64 rng(99);
  std::uniform_real_distribution<double> frac(0.0, 0.95);
  for (int k = 0; k < 300; ++k) {
    const PairDraw d = draw_pair(m, sigma, rng);
    PairOptions o;
    // Anywhere within 0.95 |r| of the truth: half the separation of +r and -r is |r|.
    o.prior_position = d.truth.position + frac(rng) * d.truth.position.norm() * random_unit(rng);
    PairProblem P{&m, &m, {}, {d.coupling}, {cov}};
    const PairResult r = estimate_pair(P, o);
    ASSERT_EQ(r.status, PairStatus::kOk) << k << " " << r.message;
    // The right hemisphere: on the truth's side (the far pairs carry cm-level noise).
    EXPECT_GT(r.chosen.pose.position.dot(d.truth.position), 0.0) << k;
    ASSERT_TRUE(r.has_mirror);
    EXPECT_LT(r.mirror.pose.position.dot(d.truth.position), 0.0);
  }
}

TEST(PairEstimator, FlagsTheHemisphereWhenThePriorCannotDecide) {
  const SensorModel m = patent_model();
  std::mt19937_64 rng(1);
  const PairDraw d = draw_pair(m, 0.0, rng);
  PairProblem P{&m, &m, {}, {d.coupling}, {}};
  PairOptions o;
  // A prior perpendicular to the direction, as far from +r as from -r.
  o.prior_position = d.truth.position.norm() * d.truth.position.unitOrthogonal() * 1.5;
  EXPECT_EQ(estimate_pair(P, o).status, PairStatus::kAmbiguous);
  EXPECT_EQ(estimate_pair(P, PairOptions{}).status, PairStatus::kAmbiguous);
}

TEST(PairEstimator, ReportsUnderdeterminedPairsWithoutCrashing) {
  SensorModel single = helmet_preset("adult4_single").default_model;  // n = 1, m = 3
  const SensorModel m = patent_model();
  PairProblem P{&m, &single, {}, {Eigen::MatrixXd::Ones(1, 3) * 1e-11}, {}};
  const PairResult r = estimate_pair(P);
  EXPECT_EQ(r.status, PairStatus::kUnderdetermined);
}

// Two of the receiver's three axes left out of this coupling (saturated next to the
// source: value 0, sigma 0.01, as the demodulator writes them): 3 informative residuals
// for 6 unknowns. The information is singular to round-off; the pair must say so instead
// of returning its round-off inverse as a covariance (negative variances, which the
// chaining turned into NaN poses for the whole helmet).
TEST(PairEstimator, AReceiverWithTwoAxesLeftOutIsUnderdeterminedNotOk) {
  const SensorModel m = patent_model();
  const double sigma = kRho / std::sqrt(kWindow);
  std::mt19937_64 rng(5);
  for (int k = 0; k < 20; ++k) {
    PairDraw d = draw_pair(m, sigma, rng);
    Eigen::MatrixXd cov = Eigen::MatrixXd::Identity(9, 9) * sigma * sigma;
    for (int i : {0, 2})
      for (int j = 0; j < 3; ++j) {
        d.coupling(i, j) = 0.0;
        cov(3 * i + j, 3 * i + j) = 1e-4;
      }
    PairProblem P{&m, &m, {}, {d.coupling}, {cov}};
    PairOptions o;
    o.prior_position = d.truth.position;
    const PairResult r = estimate_pair(P, o);
    EXPECT_EQ(r.status, PairStatus::kUnderdetermined) << k << " " << r.message;
    EXPECT_FALSE(r.chosen.determined);
  }
}

namespace {
struct HelmetRun {
  double ratio_p = 0, ratio_o = 0, nees = 0;
  double patent_ratio_p = 0, patent_ratio_o = 0;
  bool all_ok = true;
};

HelmetRun run_helmet(const std::string& preset, int draws, bool patent, std::uint64_t seed0) {
  const Layout nominal = helmet_preset(preset);
  HelmetRun out;
  double sp = 0, so = 0, pp = 0, po = 0;
  for (int k = 0; k < draws; ++k) {
    const Layout truth = perturb_layout(nominal, 0.004, 8.0 * kPi / 180, seed0 + k);
    CouplingSimOptions so_;
    so_.noise_density = kRho;
    so_.window = kWindow;
    so_.seed = 1000 + seed0 + k;
    const CouplingSet C = simulate_couplings(truth, so_);
    const CrbResult crb = layout_crb(truth, test::crb_options(kRho, kWindow));
    const PosesFile P = localize(nominal, C);
    for (const auto& e : P.sensors) out.all_ok = out.all_ok && e.ok();
    const ShapeError err = shape_error(P.sensors, truth);
    sp += std::pow(err.rms_position / crb.rms_position, 2);
    so += std::pow(err.rms_orientation / crb.rms_orientation, 2);
    out.nees += mean_nees(P.sensors, truth, nominal, true) / draws;
    if (patent) {
      LocalizeOptions lo;
      lo.method = LocalizeMethod::kPatent;
      const ShapeError pe = shape_error(localize(nominal, C, lo).sensors, truth);
      pp += std::pow(pe.rms_position / crb.rms_position, 2);
      po += std::pow(pe.rms_orientation / crb.rms_orientation, 2);
    }
  }
  out.ratio_p = std::sqrt(sp / draws);
  out.ratio_o = std::sqrt(so / draws);
  out.patent_ratio_p = std::sqrt(pp / draws);
  out.patent_ratio_o = std::sqrt(po / draws);
  return out;
}
}  // namespace

TEST(JointSolver, ThirtyTwoSensorHelmetIsAtTheCramerRaoBound) {
  const HelmetRun r = run_helmet("adult32", 6, true, 10);
  std::printf("[ joint adult32 ] RMS shape error/CRB: position %.3f, orientation %.3f; NEES/dof %.3f\n",
              r.ratio_p, r.ratio_o, r.nees / 6);
  std::printf("[ patent adult32 ] RMS shape error/CRB: position %.3f, orientation %.3f\n",
              r.patent_ratio_p, r.patent_ratio_o);
  EXPECT_TRUE(r.all_ok);
  EXPECT_LE(r.ratio_p, 1.2);
  EXPECT_LE(r.ratio_o, 1.2);
  EXPECT_GE(r.nees / 6, 0.7);
  EXPECT_LE(r.nees / 6, 1.4);
}

TEST(JointSolver, SingleAxisHelmetIsLocalizedFromSeveralSources) {
  const HelmetRun r = run_helmet("adult48_single", 2, false, 50);
  std::printf("[ joint adult48_single ] RMS shape error/CRB: position %.3f, orientation %.3f; NEES/dof %.3f\n",
              r.ratio_p, r.ratio_o, r.nees / 6);
  EXPECT_TRUE(r.all_ok);
  EXPECT_LE(r.ratio_p, 1.2);
  EXPECT_LE(r.ratio_o, 1.2);
}

TEST(JointSolver, ReferenceSensorAnchorsTheFrame) {
  const Layout nominal = helmet_preset("adult32");
  const Layout truth = perturb_layout(nominal, 0.004, 0.1, 3);
  CouplingSimOptions o;
  o.noise_density = kRho;
  o.window = kWindow;
  LocalizeOptions lo;
  lo.reference = "S005";
  const PosesFile P = localize(nominal, simulate_couplings(truth, o), lo);
  const PoseEstimate& ref = P.sensors[4];
  EXPECT_NEAR((ref.pose.position - nominal.sensors()[4].pose.position).norm(), 0.0, 1e-12);
  EXPECT_NEAR(ref.covariance.norm(), 0.0, 1e-30);
  // Others: relative to the reference as in the truth.
  const Vec3d d_est = P.sensors[10].pose.position - ref.pose.position;
  const Mat3d Rfix = nominal.sensors()[4].pose.R * truth.sensors()[4].pose.R.transpose();
  const Vec3d d_true = Rfix * (truth.sensors()[10].pose.position - truth.sensors()[4].pose.position);
  EXPECT_LT((d_est - d_true).norm(), 1e-4);
}

TEST(JointSolver, FixedSourcesAnchorTheFrameWithoutAFit) {
  Layout nominal = helmet_preset("adult16");
  // Three fixed tri-axial coil sets around the head.
  for (int k = 0; k < 3; ++k) {
    Element s;
    s.id = "X" + std::to_string(k + 1);
    s.kind = ElementKind::kFixedSource;
    s.pose.position = 0.15 * Vec3d(std::cos(2 * kPi * k / 3), std::sin(2 * kPi * k / 3), 0.3);
    s.model.coils = nominal.default_model.coils;
    for (auto& c : s.model.coils) { c.radius = 0.02; c.turns = 20; }
    nominal.add(s);
  }
  const Layout truth = perturb_layout(nominal, 0.004, 0.1, 8);  // fixed sources stay put
  CouplingSimOptions o;
  o.noise_density = kRho;
  o.window = kWindow;
  o.max_distance = 0.3;
  const PosesFile P = localize(nominal, simulate_couplings(truth, o));
  EXPECT_EQ(P.summary.joint->gauge, "fixed_sources");
  double worst = 0;
  for (size_t i = 0; i < P.sensors.size(); ++i) {
    ASSERT_TRUE(P.sensors[i].ok());
    worst = std::max(worst, (P.sensors[i].pose.position - truth.sensors()[i].pose.position).norm());
  }
  EXPECT_LT(worst, 1e-4);  // absolute, no rigid alignment
  EXPECT_LE(mean_nees(P.sensors, truth, nominal, false) / 6, 1.6);
}

TEST(JointSolver, UnmeasuredSensorIsUnreachableAndTheRestStillOk) {
  const Layout nominal = helmet_preset("adult16");
  CouplingSimOptions o;
  o.noise_density = kRho;
  o.window = kWindow;
  CouplingSet C = simulate_couplings(nominal, o);
  std::erase_if(C.measurements, [](const Measurement& m) { return m.source == "S016" || m.receiver == "S016"; });
  const PosesFile P = localize(nominal, C);
  EXPECT_EQ(P.sensors[15].status, Status::kUnreachable);
  for (int i = 0; i < 15; ++i) EXPECT_TRUE(P.sensors[i].ok()) << i;
  EXPECT_FALSE(poses_to_json(P)["sensors"][15].contains("position"));
}

TEST(Localize, RejectsUnknownMethodAndReference) {
  const Layout nominal = helmet_preset("adult8");
  const CouplingSet C = simulate_couplings(nominal, CouplingSimOptions{});
  LocalizeOptions lo;
  EXPECT_THROW(localize_method("magic", "method"), InputError);
  EXPECT_EQ(localize_method("patent", "method"), LocalizeMethod::kPatent);
  EXPECT_STREQ(to_string(LocalizeMethod::kPatent), "patent");
  lo.reference = "nope";
  EXPECT_THROW(localize(nominal, C, lo), InputError);
}

TEST(Localize, Mini8ExampleFromTheIndependentImplementationIsWithinItsBound) {
  const Layout nominal = read_layout(test::shared_examples("mini8_nominal_layout.json"));
  const Layout truth = read_layout(test::shared_examples("mini8_true_layout.json"));
  const CouplingSet C = read_couplings(test::shared_examples("mini8_couplings_noisy.json"), nominal);
  const PosesFile P = localize(nominal, C);
  const ShapeError e = shape_error(P.sensors, truth);
  const CrbResult crb = layout_crb(truth, test::crb_options(200e-15, 0.2));
  std::printf("[ mini8 ] joint: %.1f um / %.3f deg; CRB %.1f um / %.3f deg\n", e.rms_position * 1e6,
              e.rms_orientation * 180 / kPi, crb.rms_position * 1e6, crb.rms_orientation * 180 / kPi);
  EXPECT_EQ(e.sensors, 8);
  // One draw of 8 sensors: allow the spread of a chi distribution, not a Monte-Carlo mean.
  EXPECT_LE(e.rms_position, 2.0 * crb.rms_position);
  EXPECT_LE(e.rms_orientation, 2.0 * crb.rms_orientation);
}

// The whitened Jacobian skips the whitener's zeros and is bitwise the full product:
// full lower-triangular, per-axis block-diagonal and masked (fewer rows) whiteners.
TEST(EdgeModel, WhitenedJacobianIsBitwiseTheFullProduct) {
  std::mt19937_64 rng(3);
  std::normal_distribution<double> g(0.0, 1.0);
  SmallMatrix D(9, 9);
  for (int i = 0; i < 9; ++i)
    for (int j = 0; j < 9; ++j) D(i, j) = g(rng) * std::pow(10.0, 3 * g(rng));
  for (int kind = 0; kind < 3; ++kind) {
    const int r = kind == 2 ? 7 : 9;
    SmallMatrix W = SmallMatrix::Zero(r, 9);
    for (int i = 0; i < r; ++i) {
      const int row = kind == 2 ? i + (i >= 4 ? 2 : 0) : i;  // masked: entries 4, 5 left out
      for (int k = kind == 1 ? row / 3 * 3 : 0; k <= row; ++k) W(i, k) = g(rng);
    }
    BlockJacobian J;
    whitened_product(W, D, &J);
    const SmallMatrix full = W.lazyProduct(D);
    ASSERT_EQ(J.rows(), full.rows());
    for (int i = 0; i < r; ++i)
      for (int j = 0; j < 9; ++j) EXPECT_EQ(J(i, j), full(i, j)) << kind << " " << i << " " << j;
  }
}
