// opmloc/estimation/loss.h — the robust part of an edge's noise model, as GTSAM's
// noiseModel::Robust wraps an m-estimator around a Gaussian one: NoiseModel
// (noise_model.h) whitens an edge's residual, r = W (h - c); the Loss then weighs the
// edge by its squared whitened norm s = |r|^2. The cost of the edge is 1/2 rho(s), in
// Ceres' convention (rho, rho', rho'' in s; ceres::LossFunction).
//
// One Loss object per problem, applied per edge (the n x m coupling of one source and one
// receiver as a whole: an outlier is a coupling, not an entry):
//   - the solver's Ceres cost (make_ceres_loss);
//   - the information and so the covariance, reweighted at the solution: each edge's
//     J^T J times its IRLS weight w = rho'(s) (GTSAM's Robust::WhitenSystem);
//   - chi^2 and the model-error test: sum of w s, the chi^2 of that reweighted Gaussian
//     problem (an outlier adds at most what its weight lets through).
// With the Gaussian loss w = 1 and everything is the least-squares problem.
//
// Kinds (d: the edge's whitened residual count; s ~ chi^2_d for an inlier):
//   none      rho = s                                     w = 1
//   huber:k   rho = s (s <= k^2), 2 k sqrt(s) - k^2        w = min(1, k / sqrt(s))
//   cauchy:c  rho = c^2 log(1 + s / c^2)                  w = c^2 / (c^2 + s)
//   student:nu rho = (nu + d) log(1 + s / nu)             w = (nu + d) / (nu + s)
// k and c are whitened norms (sigma units): an inlier edge has |r| ~ sqrt(d) (3 for a
// 3 x 3 coupling), so a Huber or Cauchy loss below that down-weights every edge. The
// Student-t loss is the negative log-likelihood (x 2, constants dropped) of a
// multivariate t with nu degrees of freedom over the edge's d residuals, i.e.
// nu log(1 + s / nu) scaled by (nu + d) / nu: its weight is 1 at s = d, so the
// reweighted covariance and chi^2 of inliers are those of the Gaussian problem, and an
// outlier's weight falls as 1 / s (redescending: its influence vanishes).
//
// To add a loss: a LossKind, its rho and derivatives in Loss::evaluate (loss.cpp), its
// Ceres function in make_ceres_loss, its name in to_string and in the CLI's --loss parser
// (src/cli); the unit tests (tests/loss_test.cpp) check rho' and rho'' numerically.
#pragma once

#include <string>

namespace ceres {
class LossFunction;
}

namespace opmloc {

enum class LossKind { kGaussian, kHuber, kStudentT, kCauchy };
/// "none", "huber", "student", "cauchy" (the CLI's --loss names).
const char* to_string(LossKind kind);

struct Loss {
  LossKind kind = LossKind::kGaussian;
  double param = 0;  ///< huber: k, cauchy: c (whitened norm); student: nu (degrees of freedom)

  static Loss gaussian() { return {}; }
  static Loss huber(double k) { return {LossKind::kHuber, k}; }
  static Loss student_t(double nu) { return {LossKind::kStudentT, nu}; }
  static Loss cauchy(double c) { return {LossKind::kCauchy, c}; }

  bool robust() const { return kind != LossKind::kGaussian; }
  /// Throws InputError "loss: ..." for a non-positive or non-finite parameter.
  void validate() const;
  /// rho(s), rho'(s), rho''(s) at s = squared whitened norm of an edge of d residuals.
  void evaluate(double s, int d, double rho[3]) const;
  double rho(double s, int d) const;
  /// The IRLS weight rho'(s): 1 for the Gaussian loss.
  double weight(double s, int d) const;
  /// The edge's contribution to the reweighted chi^2: weight(s, d) * s.
  double chi2(double s, int d) const { return weight(s, d) * s; }
};

/// "none", "huber:1.5", "student:4", "cauchy:3".
std::string to_string(const Loss& loss);
/// Its inverse (the CLI's --loss, Python's loss=): InputError "loss: expected none,
/// huber:K, student:NU or cauchy:C, got ..." or the parameter's problem (validate()).
Loss loss_from_string(const std::string& text);

/// The Ceres loss of an edge of d residuals (nullptr for the Gaussian loss; the caller,
/// usually a ceres::Problem, owns it). Huber and Cauchy are Ceres' own.
ceres::LossFunction* make_ceres_loss(const Loss& loss, int d);

}  // namespace opmloc
