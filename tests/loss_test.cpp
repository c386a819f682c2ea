// The robust losses of the noise model (estimation/loss.h): rho and its derivatives, the
// IRLS weight, the Ceres functions, validation, and the pair estimator's use of them.
#include <gtest/gtest.h>

#include <ceres/loss_function.h>

#include <cmath>
#include <memory>
#include <random>

#include "estimation/loss.h"
#include "estimation/pair_estimator.h"
#include "io/helmet_presets.h"
#include "io/json_util.h"
#include "test_util.h"

using namespace opmloc;

namespace {

const std::vector<Loss> kRobust = {Loss::huber(1.5), Loss::huber(4.0), Loss::student_t(4.0), Loss::student_t(30.0),
                                   Loss::cauchy(3.0)};
const std::vector<double> kS = {1e-3, 0.5, 2.0, 9.0, 20.0, 150.0, 1e4};
constexpr int kD = 9;  // a 3 x 3 coupling

}  // namespace

TEST(Loss, GaussianIsLeastSquaresWithUnitWeight) {
  const Loss l;
  for (double s : kS) {
    EXPECT_EQ(l.rho(s, kD), s);
    EXPECT_EQ(l.weight(s, kD), 1.0);
    EXPECT_EQ(l.chi2(s, kD), s);
  }
  EXPECT_EQ(make_ceres_loss(l, kD), nullptr);
  EXPECT_FALSE(l.robust());
}

TEST(Loss, FirstAndSecondDerivativesMatchCentralDifferencesForEveryKind) {
  for (const Loss& l : kRobust)
    for (double s : kS) {
      if (l.kind == LossKind::kHuber && std::abs(s - l.param * l.param) < 0.1) continue;  // the kink of rho''
      const double h = 1e-5 * std::max(1.0, s);
      double p[3], m[3], c[3];
      l.evaluate(s + h, kD, p);
      l.evaluate(s - h, kD, m);
      l.evaluate(s, kD, c);
      EXPECT_NEAR(c[1], (p[0] - m[0]) / (2 * h), 1e-7 * std::max(1.0, std::abs(c[1]))) << to_string(l) << " s " << s;
      EXPECT_NEAR(c[2], (p[1] - m[1]) / (2 * h), 1e-7 * std::max(1e-3, std::abs(c[2]))) << to_string(l) << " s " << s;
      EXPECT_EQ(l.weight(s, kD), c[1]);
      EXPECT_EQ(l.rho(s, kD), c[0]);
    }
}

TEST(Loss, CeresFunctionOfEveryKindEvaluatesTheSameRho) {
  for (const Loss& l : kRobust) {
    const std::unique_ptr<ceres::LossFunction> f(make_ceres_loss(l, kD));
    ASSERT_NE(f, nullptr) << to_string(l);
    for (double s : kS) {
      double a[3], b[3];
      f->Evaluate(s, a);
      l.evaluate(s, kD, b);
      for (int k = 0; k < 3; ++k) EXPECT_NEAR(a[k], b[k], 1e-12 * std::max(1.0, std::abs(b[k]))) << to_string(l) << " s " << s;
    }
  }
}

TEST(Loss, HuberIsQuadraticInsideItsScaleAndLinearInTheNormOutside) {
  const Loss l = Loss::huber(2.0);
  EXPECT_EQ(l.rho(3.9, kD), 3.9);
  EXPECT_EQ(l.weight(3.9, kD), 1.0);
  EXPECT_NEAR(l.rho(100.0, kD), 2 * 2.0 * 10.0 - 4.0, 1e-12);
  EXPECT_NEAR(l.weight(100.0, kD), 0.2, 1e-15);
}

TEST(Loss, StudentWeightIsOneAtTheExpectedChi2OfAnInlier) {
  for (int d : {1, 3, 9})
    for (double nu : {1.0, 4.0, 30.0}) EXPECT_NEAR(Loss::student_t(nu).weight(d, d), 1.0, 1e-15) << nu << " " << d;
  // rho is the multivariate t's -2 log-likelihood (constants dropped): (nu + d) log(1 + s / nu).
  EXPECT_NEAR(Loss::student_t(4).rho(9.0, 9), 13.0 * std::log(1.0 + 9.0 / 4.0), 1e-12);
}

TEST(Loss, StudentAndCauchyInfluenceVanishesForLargeResidualsWhileHubersStaysBounded) {
  // The influence of an edge on the estimate: w(s) |r| = w(s) sqrt(s).
  auto influence = [](const Loss& l, double s) { return l.weight(s, kD) * std::sqrt(s); };
  for (const Loss& l : {Loss::student_t(4.0), Loss::cauchy(3.0)}) {
    EXPECT_LT(influence(l, 1e6), 0.05 * influence(l, 9.0)) << to_string(l);
    EXPECT_LT(influence(l, 1e8), influence(l, 1e6)) << to_string(l);
  }
  const Loss h = Loss::huber(1.5);
  EXPECT_NEAR(influence(h, 1e6), 1.5, 1e-12);
  EXPECT_NEAR(influence(h, 9.0), 1.5, 1e-12);
}

TEST(Loss, ValidateRejectsNonPositiveOrNonFiniteParametersNamingTheKey) {
  for (const Loss& l : {Loss::huber(0), Loss::student_t(-1), Loss::cauchy(NAN), Loss::huber(INFINITY)}) {
    try {
      l.validate();
      ADD_FAILURE() << to_string(l) << " accepted";
    } catch (const InputError& e) {
      const std::string m = e.what();
      EXPECT_EQ(m.rfind("loss: ", 0), 0u) << m;
      EXPECT_EQ(m.find("--"), std::string::npos) << m;
      EXPECT_EQ(m.find('\n'), std::string::npos) << m;
    }
  }
  EXPECT_NO_THROW(Loss::gaussian().validate());
  EXPECT_NO_THROW(Loss::student_t(4).validate());
  EXPECT_EQ(to_string(Loss::student_t(4)), "student:4");
  EXPECT_EQ(to_string(Loss::huber(1.5)), "huber:1.5");
  EXPECT_EQ(to_string(Loss::gaussian()), "none");
}

TEST(PairEstimator, StudentLossIgnoresAnOutlierCouplingInAWindow) {
  const SensorModel m = helmet_preset("adult4").default_model;
  std::mt19937_64 rng(7);
  std::normal_distribution<double> g;
  const Pose truth{Vec3d(0.03, -0.02, 0.04), test::random_rotation(rng)};
  const Eigen::MatrixXd C = relative_coupling<double>(EmitterCoils::of(m), ReceiverAxes::of(m, {}), truth.position,
                                                      truth.R, FieldModel::kExact);
  const double sigma = 1e-3 * C.cwiseAbs().maxCoeff();
  PairProblem P{&m, &m, {}, {}, {}};
  for (int k = 0; k < 8; ++k) {
    Eigen::MatrixXd c = C;
    for (int i = 0; i < c.size(); ++i) c.data()[i] += sigma * g(rng);
    if (k == 3) c += 0.3 * C.cwiseAbs().maxCoeff() * Eigen::MatrixXd::Random(c.rows(), c.cols());  // the outlier
    P.couplings.push_back(c);
    P.covariances.push_back(Eigen::MatrixXd::Identity(c.size(), c.size()) * sigma * sigma);
  }
  PairOptions o;
  o.prior_position = truth.position;
  const PairResult ls = estimate_pair(P, o);
  o.loss = Loss::student_t(4);
  const PairResult st = estimate_pair(P, o);
  ASSERT_EQ(st.status, PairStatus::kOk) << st.message;
  const double e_ls = (ls.chosen.pose.position - truth.position).norm();
  const double e_st = (st.chosen.pose.position - truth.position).norm();
  const double bound = std::sqrt(st.chosen.covariance.block<3, 3>(0, 0).trace());
  std::printf("[ pair window, 1 outlier of 8 ] position error: least squares %.3g m, student:4 %.3g m (its std %.3g m)\n",
              e_ls, e_st, bound);
  EXPECT_LT(e_st, 0.1 * e_ls);
  EXPECT_LT(e_st, 4 * bound);
}

TEST(PairEstimator, RobustLossOnOneCouplingKeepsTheLeastSquaresEstimate) {
  const SensorModel m = helmet_preset("adult4").default_model;
  std::mt19937_64 rng(3);
  std::normal_distribution<double> g;
  const Pose truth{Vec3d(-0.04, 0.01, 0.05), test::random_rotation(rng)};
  Eigen::MatrixXd c = relative_coupling<double>(EmitterCoils::of(m), ReceiverAxes::of(m, {}), truth.position,
                                                truth.R, FieldModel::kExact);
  const double sigma = 1e-3 * c.cwiseAbs().maxCoeff();
  for (int i = 0; i < c.size(); ++i) c.data()[i] += sigma * g(rng);
  PairProblem P{&m, &m, {}, {c}, {Eigen::MatrixXd::Identity(9, 9) * sigma * sigma}};
  PairOptions o;
  o.prior_position = truth.position;
  const PairResult ls = estimate_pair(P, o);
  for (const Loss& l : kRobust) {
    o.loss = l;
    const PairResult r = estimate_pair(P, o);
    ASSERT_EQ(r.status, PairStatus::kOk) << to_string(l);
    // One term: rho is monotone in s, so the minimiser is the same.
    EXPECT_LT((r.chosen.pose.position - ls.chosen.pose.position).norm(), 1e-9) << to_string(l);
  }
}

TEST(Cli, LocalizeTakesALossAndRejectsABadOneNamingTheFlag) {
  const std::string d = test::workdir("loss_");
  const std::string L = test::shared_examples("mini8_nominal_layout.json");
  const std::string C = test::shared_examples("mini8_couplings_noisy.json");
  const std::string base = "localize --layout " + L + " --couplings " + C + " --output " + d + "/p.json";
  std::string err;
  for (const std::string loss : {"none", "student:4", "huber:1.5", "cauchy:3"}) {
    ASSERT_EQ(test::run_cli(base + " --loss " + loss, &err), 0) << loss << ": " << err;
    const Json P = test::load(d + "/p.json");
    EXPECT_EQ(P["summary"]["sensors_ok"], 8) << loss;
  }
  for (const std::string bad : {"student", "student:", "student:x", "t:4", "huber:1.5x"}) {
    test::expect_input_error(test::run_cli(base + " --loss " + bad, &err), err, "--loss: expected none, huber:K");
  }
  for (const std::string bad : {"student:0", "huber:-1", "cauchy:inf"}) {
    test::expect_input_error(test::run_cli(base + " --loss " + bad, &err), err, "--loss: the ");
  }
}
