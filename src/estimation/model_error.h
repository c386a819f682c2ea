// opmloc/estimation/model_error.h — honesty when the model does not fit.
//
// Consistency: the chi^2 of a fit is compared with its 99.9 % quantile (kMismatchProbability)
// for its degrees of freedom; beyond it the fit is statistically inconsistent with the
// model (summary.model_mismatch). With a robust loss (loss.h) chi^2 is the reweighted
// one, sum of w s, as NetworkProblem::chi2 computes it. The sensors whose measurements contribute most are named.
//
// Model-error term: an uncalibrated estimate of a layout with tolerances is biased by the
// real sensors' calibration errors c ~ N(0, C_c) (C_c from the tolerances). To first order
// the estimate moves by -F_xx^-1 F_xc c, so its error covariance is
//   Sigma = k F_xx^-1 + F_xx^-1 F_xc C_c F_cx F_xx^-1,
// with F the information of the calibrated problem (x: poses and head coils, c: the
// calibration) and k = max(1, chi^2/dof) covering what the tolerances do not explain.
// Without tolerances only k is available.
#pragma once

#include <utility>
#include <vector>

#include <Eigen/Core>

#include "estimation/network_problem.h"

namespace opmloc {

inline constexpr double kMismatchProbability = 0.999;

struct Consistency {
  double chi2 = 0;
  int dof = 0;
  double quantile = 0;  ///< chi^2 quantile of kMismatchProbability at dof
  bool testable = false;  ///< false with unit weights (no sigma given)
  bool mismatch = false;
  /// Sensors with the largest chi^2 per residual of the edges they take part in.
  std::vector<std::pair<SensorIndex, double>> worst;
};

Consistency test_consistency(const NetworkProblem& problem, const NetworkState& x, int dof,
                             int max_worst = 5);

/// The calibration-error term F_xx^-1 F_xc C_c F_cx F_xx^-1 over the free components of
/// `problem` (an uncalibrated problem; same active sensors, held sensor and head coils),
/// zero when the layout gives no tolerances. `S_xx` is F_xx^-1 of `problem`.
Eigen::MatrixXd calibration_error_covariance(const NetworkProblem& problem, const NetworkState& x,
                                             const Eigen::MatrixXd& S_xx);

}  // namespace opmloc
