// Focused tests of small units the end-to-end suites only reach through a whole solve:
// the noise model's whitener (estimation/noise_model.h) and the gauge's rigid fits
// (estimation/gauge.h). Seeded random draws, no fixtures beyond them.
#include <gtest/gtest.h>

#include <random>
#include <vector>

#include <Eigen/Cholesky>

#include "estimation/gauge.h"
#include "estimation/noise_model.h"
#include "physics/rotation.h"

using namespace opmloc;

namespace {

// A random symmetric positive-definite q x q covariance with entries of order s^2 and
// correlations up to ~0.5.
Eigen::MatrixXd random_covariance(int q, double s, std::mt19937_64* rng) {
  std::normal_distribution<double> n01;
  Eigen::MatrixXd A(q, q);
  for (int i = 0; i < q; ++i)
    for (int j = 0; j < q; ++j) A(i, j) = n01(*rng);
  return s * s * (A * A.transpose() / q + Eigen::MatrixXd::Identity(q, q));
}

Vec3d random_vec(std::mt19937_64* rng, double s) {
  std::normal_distribution<double> n01;
  return s * Vec3d(n01(*rng), n01(*rng), n01(*rng));
}

}  // namespace

TEST(NoiseModel, WhitenerOfAFullCovarianceGivesUnitCovariance) {
  std::mt19937_64 rng(1);
  for (int draw = 0; draw < 20; ++draw) {
    const Eigen::MatrixXd S = random_covariance(9, 1e-13, &rng);
    const NoiseModel nm = NoiseModel::from_covariance(S, 9);
    ASSERT_EQ(nm.residuals(), 9);
    EXPECT_FALSE(nm.diagonal());
    EXPECT_FALSE(nm.unit_weights());
    const Eigen::MatrixXd W = nm.whitener();
    EXPECT_LT((W * S * W.transpose() - Eigen::MatrixXd::Identity(9, 9)).norm(), 1e-10) << draw;
    EXPECT_LT(W.triangularView<Eigen::StrictlyUpper>().toDenseMatrix().norm(), 1e-12 * W.norm()) << "W = L^-1 is lower";
  }
}

// A masked entry is marginalised out: the whitener has no column for it, and it whitens
// the covariance of the entries kept (not the conditional one).
TEST(NoiseModel, MaskedEntriesAreMarginalisedOut) {
  std::mt19937_64 rng(2);
  const Eigen::MatrixXd S = random_covariance(9, 2e-13, &rng);
  std::vector<bool> used(9, true);
  used[2] = used[5] = false;
  const NoiseModel nm = NoiseModel::from_covariance(S, 9, used);
  ASSERT_EQ(nm.residuals(), 7);
  const Eigen::MatrixXd W = nm.whitener();
  EXPECT_EQ(W.col(2).norm(), 0.0);
  EXPECT_EQ(W.col(5).norm(), 0.0);
  EXPECT_LT((W * S * W.transpose() - Eigen::MatrixXd::Identity(7, 7)).norm(), 1e-10);
}

TEST(NoiseModel, WhitenIsTheWhitenersProductDiagonalOrFull) {
  std::mt19937_64 rng(3);
  Eigen::VectorXd e(9);
  for (int i = 0; i < 9; ++i) e(i) = std::normal_distribution<double>(0, 1e-12)(rng);
  Eigen::MatrixXd D = Eigen::MatrixXd::Zero(9, 9);
  for (int i = 0; i < 9; ++i) D(i, i) = std::pow(1e-13 * (1 + i), 2);
  std::vector<bool> used(9, true);
  used[4] = false;
  for (const Eigen::MatrixXd& S : {D, random_covariance(9, 1e-13, &rng)}) {
    const NoiseModel nm = NoiseModel::from_covariance(S, 9, used);
    Eigen::VectorXd r(nm.residuals());
    nm.whiten(e, &r);
    EXPECT_LT((r - nm.whitener() * e).norm(), 1e-12 * r.norm());
  }
  EXPECT_TRUE(NoiseModel::from_covariance(D, 9, used).diagonal());
}

TEST(NoiseModel, NoCovarianceIsUnitWeights) {
  const NoiseModel nm = NoiseModel::from_covariance(Eigen::MatrixXd(), 6);
  EXPECT_TRUE(nm.unit_weights());
  EXPECT_EQ(nm.residuals(), 6);
  EXPECT_LT((Eigen::MatrixXd(nm.whitener()) - Eigen::MatrixXd::Identity(6, 6)).norm(), 1e-15);
}

TEST(Gauge, FitRigidRecoversAKnownMotionFromNoiselessPoints) {
  std::mt19937_64 rng(4);
  for (int draw = 0; draw < 20; ++draw) {
    const SE3 T{exp_so3(random_vec(&rng, 1.0)), random_vec(&rng, 0.1)};
    std::vector<Vec3d> from, to;
    for (int k = 0; k < 12; ++k) {
      from.push_back(random_vec(&rng, 0.1));
      to.push_back(T.apply(from.back()));
    }
    const SE3 F = fit_rigid(from, to);
    EXPECT_LT((F.R - T.R).norm(), 1e-10) << draw;
    EXPECT_LT((F.t - T.t).norm(), 1e-11) << draw;
    EXPECT_NEAR(F.R.determinant(), 1.0, 1e-12);
  }
}

// Weights: a point of weight 0 does not pull the fit, whatever its position.
TEST(Gauge, FitRigidIgnoresAPointOfZeroWeight) {
  std::mt19937_64 rng(5);
  const SE3 T{exp_so3(random_vec(&rng, 0.3)), random_vec(&rng, 0.05)};
  std::vector<Vec3d> from, to;
  std::vector<double> w;
  for (int k = 0; k < 8; ++k) {
    from.push_back(random_vec(&rng, 0.1));
    to.push_back(T.apply(from.back()));
    w.push_back(1.0 + k);
  }
  to[3] += Vec3d(0.5, -0.2, 0.1);  // far off
  w[3] = 0.0;
  const SE3 F = fit_rigid(from, to, w);
  EXPECT_LT((F.R - T.R).norm(), 1e-10);
  EXPECT_LT((F.t - T.t).norm(), 1e-11);
}

// Collinear points leave the roll about their line free: the fit still maps them (the
// SVD's choice of roll), and with no positive weight it is the identity.
TEST(Gauge, FitRigidOfTwoPointsMapsThemAndOfNoWeightIsTheIdentity) {
  const std::vector<Vec3d> from{Vec3d(0, 0, 0), Vec3d(0.1, 0, 0)}, to{Vec3d(0, 0.1, 0), Vec3d(0, 0.2, 0)};
  const SE3 F = fit_rigid(from, to);
  for (int k = 0; k < 2; ++k) EXPECT_LT((F.apply(from[k]) - to[k]).norm(), 1e-14) << k;
  EXPECT_NEAR(F.R.determinant(), 1.0, 1e-12);
  const SE3 I = fit_rigid(from, to, {0.0, 0.0});
  EXPECT_EQ((I.R - Mat3d::Identity()).norm(), 0.0);
  EXPECT_EQ(I.t.norm(), 0.0);
}

// The chordal mean of rotations spread symmetrically about R is R; of one rotation, itself.
TEST(Gauge, AverageRotationsOfASymmetricSpreadIsItsCentre) {
  std::mt19937_64 rng(6);
  const Mat3d R = exp_so3(random_vec(&rng, 1.0));
  std::vector<Mat3d> Rs;
  for (int k = 0; k < 5; ++k) {
    const Vec3d d = random_vec(&rng, 0.05);
    Rs.push_back(R * exp_so3(d));
    Rs.push_back(R * exp_so3(Vec3d(-d)));
  }
  EXPECT_LT((average_rotations(Rs, std::vector<double>(Rs.size(), 1.0)) - R).norm(), 1e-10);
  EXPECT_LT((average_rotations({R}, {2.0}) - R).norm(), 1e-12);
}
