// The charts of the small manifold fits (estimation/chart.h) against numeric
// differentiation, and solve_in_chart (math/chart_solver.h) on a pose fit from far away.
#include <gtest/gtest.h>

#include <random>

#include "estimation/chart.h"
#include "estimation/network_state.h"
#include "math/chart_solver.h"
#include "physics/se3.h"

using namespace opmloc;

namespace {

Vec3d random_unit(std::mt19937& rng) {
  std::normal_distribution<double> n;
  return Vec3d(n(rng), n(rng), n(rng)).normalized();
}

// Steps at the identity, near it, and far from it (up to ~2.5 rad).
std::vector<double> step_sizes() { return {0.0, 1e-7, 1e-3, 0.3, 1.5, 2.5}; }

}  // namespace

TEST(Chart, PoseStepDerivativeMatchesNumericDifferentiationAtAnyStep) {
  std::mt19937 rng(11);
  const Pose x0{Vec3d(0.01, -0.02, 0.03), exp_so3(Vec3d(0.4, -1.1, 0.7))};
  for (double size : step_sizes()) {
    Vec6d d;
    d << random_unit(rng) * 0.01, random_unit(rng) * size;
    const Pose x = pose_plus(x0, d);
    const Mat6d D = J_tangent_step_pose(d);
    const double h = 1e-6;
    for (int i = 0; i < 6; ++i) {
      Vec6d dp = d, dm = d;
      dp(i) += h;
      dm(i) -= h;
      const Vec6d numeric = (pose_minus(pose_plus(x0, dp), x) - pose_minus(pose_plus(x0, dm), x)) / (2 * h);
      EXPECT_LT((numeric - D.col(i)).norm(), 1e-7) << "step " << size << ", column " << i;
    }
  }
}

TEST(Chart, DirectionStepDerivativeMatchesNumericDifferentiationAtAnyStep) {
  std::mt19937 rng(12);
  for (int trial = 0; trial < 4; ++trial) {
    const Vec3d a = random_unit(rng);
    for (double size : step_sizes()) {
      const Eigen::Vector2d t = Eigen::Vector2d(random_unit(rng).head<2>()).normalized() * size;
      const Vec3d b = direction_exp(a, t);
      const Eigen::Matrix2d D = J_tangent_step_direction(a, t);
      const double h = 1e-6;
      for (int i = 0; i < 2; ++i) {
        Eigen::Vector2d tp = t, tm = t;
        tp(i) += h;
        tm(i) -= h;
        const Eigen::Vector2d numeric =
            (direction_log(b, direction_exp(a, tp)) - direction_log(b, direction_exp(a, tm))) / (2 * h);
        EXPECT_LT((numeric - D.col(i)).norm(), 1e-7) << "step " << size << ", column " << i;
      }
    }
  }
}

TEST(Chart, CoilStepIsTheIdentityOnThePositionAndTheDirectionsOnTheAxis) {
  const Vec3d a = Vec3d(0.2, -0.5, 1.0).normalized();
  Eigen::Matrix<double, 5, 1> d;
  d << 0.01, 0.02, -0.03, 0.4, -0.2;
  const Eigen::Matrix<double, 5, 5> D = J_tangent_step_coil(a, d);
  const Eigen::Matrix2d Dt = J_tangent_step_direction(a, d.tail<2>());
  EXPECT_TRUE((D.topLeftCorner<3, 3>().isIdentity(0.0)));
  EXPECT_TRUE((D.topRightCorner<3, 2>().isZero(0.0)));
  EXPECT_TRUE((D.bottomLeftCorner<2, 3>().isZero(0.0)));
  EXPECT_TRUE((D.bottomRightCorner<2, 2>().isApprox(Dt)));
}

// A rigid motion from noisy point correspondences, started 1.2 rad and 5 cm away: with
// the chart's exact Jacobian TinySolver converges in a few steps to the least-squares pose
// (the same as from a start at the truth); with the identity for the chart's derivative
// it needs far more than the bound asserted here.
TEST(Chart, SolveInChartRecoversAPoseFarFromItsStart) {
  std::mt19937 rng(13);
  std::vector<Vec3d> p(12), noise(12);
  std::normal_distribution<double> n01;
  for (auto& q : p) q = random_unit(rng) * 0.1;
  for (auto& w : noise) w = Vec3d(n01(rng), n01(rng), n01(rng));
  const Pose truth{Vec3d(0.03, -0.01, 0.04), exp_so3(Vec3d(0.3, 0.9, -0.6))};
  const double sigma = 1e-6;
  const int rows = 3 * static_cast<int>(p.size());
  const auto fit = [&](const Pose& start) {
    Pose x = start;
    const auto eval = [&](const Vec6d& d, double* r, double* J) {
      x = pose_plus(start, d);
      StackedRows<6> stack(rows, r, J);
      const Mat6d D = J_tangent_step_pose(d);
      for (size_t k = 0; k < p.size(); ++k) {
        const Vec3d& q = p[k];
        const Vec3d y = truth.R * q + truth.position + sigma * noise[k];
        Eigen::Matrix<double, 3, 6> J_res_tangent;
        J_res_tangent << Mat3d::Identity(), -hat(Vec3d(x.R * q));
        stack.add(Vec3d((x.R * q + x.position - y) / sigma), J_res_tangent / sigma, D);
      }
      return stack.complete();
    };
    const ChartSolution<6> s = solve_in_chart<6>(rows, eval, LmOptions{50, 1e-12});
    return std::make_pair(s, pose_plus(start, s.step));
  };
  const auto [far, got] = fit(Pose{Vec3d::Zero(), Mat3d::Identity()});
  const auto [near, best] = fit(truth);
  ASSERT_TRUE(far.ok);
  EXPECT_TRUE(far.converged);
  EXPECT_LE(far.iterations, 12);
  EXPECT_LT((got.position - best.position).norm(), 1e-12);
  EXPECT_LT(log_so3(got.R * best.R.transpose()).norm(), 1e-10);
  EXPECT_NEAR(far.chi2, near.chi2, 1e-9 * near.chi2);
  EXPECT_GT(near.chi2, 5.0);  // the noise is there: chi2 ~ 36 - 6
}

TEST(Chart, TermsThatDoNotMatchTheRowsAnnouncedMakeTheSolutionNotOk) {
  for (int written : {2, 4}) {
    const auto eval = [&](const Eigen::Vector2d& d, double* r, double* J) {
      StackedRows<2> stack(6, r, J);
      for (int k = 0; k < written; ++k)
        stack.add(Eigen::Vector2d(d - Eigen::Vector2d::Constant(k)), Eigen::Matrix2d::Identity(),
                  Eigen::Matrix2d::Identity());
      return stack.complete();
    };
    const ChartSolution<2> s = solve_in_chart<2>(6, eval, LmOptions{});
    EXPECT_FALSE(s.ok) << written << " terms written";
    EXPECT_TRUE(s.step.isZero(0.0));
  }
}
