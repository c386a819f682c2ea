// opmloc/estimation/pair_estimator.h — the pose of one receiver in the frame of one
// source from its n x m coupling(s) (the patent's LOC_j step).
//
// Model: c_k = h(p, R) + w_k, k = 1..K (a window of K couplings, receiver fixed), h the
// exact coupling of physics/coupling.h with the source at the origin of its own frame,
// w_k ~ N(0, Sigma_k). The estimate is the maximum-likelihood (weighted least squares)
// solution, by Levenberg–Marquardt (ceres::TinySolver) from a closed-form start:
// for a dipole source, A^-1 C M^-1 = k R^T (3 r r^T - I) (A: gain-scaled receiver
// axes, M: coil moments, k = mu0 / (4 pi d^3)); its singular values (2k, k, k) give the
// distance, the top right singular vector the direction up to sign, and the rest R.
//
// Hemisphere: the dipole part of h is even in r, so +r and -r both fit. Both are refined
// and returned; a prior (p0 in the source frame) chooses the one within half their
// separation, otherwise the result is flagged kAmbiguous — never chosen silently.
//
// Example:
//   PairProblem prob{&src_model, &rcv_model, gains, {C}, {Sigma}};
//   PairOptions opt; opt.prior_position = p0;
//   PairResult r = estimate_pair(prob, opt);
//   if (r.status == PairStatus::kOk) use(r.chosen.pose, r.chosen.covariance);
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "estimation/loss.h"
#include "io/coupling_set.h"
#include "io/poses.h"
#include "physics/coupling.h"

namespace opmloc {

struct PairProblem {
  const SensorModel* src = nullptr;
  const SensorModel* rcv = nullptr;
  std::vector<double> gains;                 ///< receiver gains (empty: 1)
  std::vector<Eigen::MatrixXd> couplings;    ///< K couplings, n x m each (T)
  std::vector<Eigen::MatrixXd> covariances;  ///< K covariances (nm x nm, T^2), or empty
  FieldModel model = FieldModel::kExact;
};

/// The pair problem of one measurement, with the layout's models and receiver gains
/// (and the measurement's covariance, when it has one).
PairProblem pair_problem(const Layout& layout, const Measurement& m);

struct PairOptions {
  std::optional<Vec3d> prior_position;  ///< receiver position in the source frame (m)
  std::optional<Mat3d> prior_rotation;  ///< R_src_rcv, used when no closed form exists
  /// Robust loss (loss.h) per coupling of the window, as the network problem's per edge
  /// (one coupling: the estimate is the least-squares one, its covariance reweighted).
  Loss loss;
  int max_iterations = 50;
  /// Throws InputError "field: expected ..." for a value outside its meaning.
  void validate() const;
};

enum class PairStatus { kOk, kAmbiguous, kUnderdetermined, kNoInitialGuess, kFailed };
const char* to_string(PairStatus s);

struct PairSolution {
  Pose pose;                         ///< receiver in the source frame
  Mat6d covariance = Mat6d::Zero();  ///< of (p, w), w about the source frame's axes
  double cost = 0.0;                 ///< 1/2 sum of squared whitened residuals (1/2 sum rho with a loss)
  int iterations = 0;
  bool converged = false;
  /// The information determines all 6 components (see kPairSingularRcond); when false,
  /// `covariance` is round-off, not a covariance.
  bool determined = true;
};

/// Reciprocal condition number (of the information scaled to unit diagonal) below which a
/// pair's 6 pose components are not all determined: e.g. a receiver whose other axes are
/// left out of this coupling (saturated near the source: sigma 0.01) keeps 3 informative
/// residuals for 6 unknowns; its information is then singular to ~1e-20 and its inverse
/// round-off (negative variances), whose sign and size any change of rounding flips.
inline constexpr double kPairSingularRcond = 1e-12;

struct PairResult {
  PairStatus status = PairStatus::kFailed;
  PairSolution chosen;   ///< the prior's choice (or the lower cost when ambiguous)
  PairSolution mirror;   ///< the other hemisphere's solution
  bool has_mirror = false;
  int dof = 0;           ///< residuals - 6
  std::string message;
};

PairResult estimate_pair(const PairProblem& problem, const PairOptions& options = {});

/// Closed-form dipole initial guess (direction sign +); nullopt when the receiver or
/// source is not tri-axial or the matrices are singular.
std::optional<Pose> closed_form_pair_guess(const PairProblem& problem);

/// Fisher information (6x6) of a pair at the true relative pose, and its inverse, the
/// Cramér–Rao bound, for K couplings with covariances `covs` (size K).
Mat6d pair_fisher(const SensorModel& src, const SensorModel& rcv,
                  const std::vector<double>& gains, const Pose& rel,
                  const std::vector<Eigen::MatrixXd>& covs,
                  FieldModel model = FieldModel::kExact);

}  // namespace opmloc
