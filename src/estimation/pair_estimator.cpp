#include "estimation/pair_estimator.h"
#include "io/option_checks.h"

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <ceres/tiny_solver.h>

#include "estimation/noise_model.h"
#include "io/coupling_set.h"
#include "physics/coupling_jacobian.h"
#include "physics/se3.h"

namespace opmloc {

void PairOptions::validate() const {
  loss.validate();
  check_count(max_iterations, 1, 100000, "max_iterations");
}

const char* to_string(PairStatus s) {
  switch (s) {
    case PairStatus::kOk: return "ok";
    case PairStatus::kAmbiguous: return "hemisphere_ambiguous";
    case PairStatus::kUnderdetermined: return "underdetermined";
    case PairStatus::kNoInitialGuess: return "no_initial_guess";
    case PairStatus::kFailed: return "failed";
  }
  return "failed";
}

namespace {

// One coupling of the pair: the source at the origin of its own frame, the receiver at
// (p, Exp(w) R_ref); whitened residual and Jacobian (q x 6, row-major, exact including
// the SO(3) left Jacobian of w).
struct PairTerm {
  EmitterCoils src;
  ReceiverAxes rcv;
  FieldModel model = FieldModel::kExact;
  SmallVector measured;
  NoiseModel noise;
  int num_residuals() const { return noise.residuals(); }
  void evaluate(const double* x, const Mat3d& R_ref, double* res, double* J) const {
    const Vec3d w(x[3], x[4], x[5]);
    const Pose ps;
    const Pose pr{Vec3d(x[0], x[1], x[2]), exp_so3(w) * R_ref};
    CouplingMatrix<double> C;
    CouplingDerivatives D;
    if (J) {
      coupling_with_jacobians(src, rcv, ps, pr, model, false, &C, &D);
    } else {
      C = coupling<double>(src, rcv, ps.position, ps.R, pr.position, pr.R, model);
    }
    const int m = static_cast<int>(C.cols());
    SmallVector h(C.size());
    for (int i = 0; i < C.rows(); ++i)
      for (int j = 0; j < m; ++j) h(i * m + j) = C(i, j) - measured(i * m + j);
    SmallVector r(num_residuals());
    noise.whiten(h, &r);
    for (int a = 0; a < r.size(); ++a) res[a] = r(a);
    if (!J) return;
    if (w.squaredNorm() > 0) D.rcv_pose.rightCols<3>() = D.rcv_pose.rightCols<3>() * so3_left_jacobian(w);
    const Eigen::Matrix<double, Eigen::Dynamic, 6, 0, 9, 6> Jw = noise.whitener().lazyProduct(D.rcv_pose);
    for (int a = 0; a < Jw.rows(); ++a)
      for (int k = 0; k < 6; ++k) J[a * 6 + k] = Jw(a, k);
  }
};

// Whether the Fisher information F determines every component (kPairSingularRcond).
bool determined(const Mat6d& F) {
  const Vec6d d = F.diagonal();
  if (!d.allFinite() || !(d.minCoeff() > 0)) return false;
  const Vec6d s = d.cwiseSqrt().cwiseInverse();
  const Mat6d Fs = s.asDiagonal() * F * s.asDiagonal();
  const Eigen::LLT<Mat6d> llt(Fs);
  return llt.info() == Eigen::Success && llt.rcond() > kPairSingularRcond;
}

PairTerm make_term(const SensorModel& src, const SensorModel& rcv, const std::vector<double>& gains,
                   FieldModel model, const Eigen::MatrixXd& coupling, const Eigen::MatrixXd& cov) {
  PairTerm t;
  t.src = EmitterCoils::of(src);
  t.rcv = ReceiverAxes::of(rcv, gains);
  t.model = model;
  t.measured = flatten_row_major(coupling);
  t.noise = NoiseModel::from_covariance(cov, rcv.n() * src.m());
  return t;
}

// The robust loss on one term (one coupling, q residuals r, Jacobian J row-major q x 6),
// as a transformed residual: r -> a r with a = sqrt(rho(s) / s), s = |r|^2, so that
// |a r|^2 = rho(s) exactly (ceres::TinySolver has no loss functions), and its exact
// Jacobian a J + r (rho'(s) s - rho(s)) / (a s^2) r^T J.
void apply_loss(const Loss& loss, int q, double* r, double* J) {
  double s = 0;
  for (int a = 0; a < q; ++a) s += r[a] * r[a];
  double rho[3];
  loss.evaluate(s, q, rho);
  const double alpha = s > 0 ? std::sqrt(rho[0] / s) : std::sqrt(rho[1]);
  const double beta = s > 0 ? (rho[1] * s - rho[0]) / (alpha * s * s) : 0.0;
  if (J) {
    double rJ[6] = {0, 0, 0, 0, 0, 0};
    for (int a = 0; a < q; ++a)
      for (int c = 0; c < 6; ++c) rJ[c] += r[a] * J[a * 6 + c];
    for (int a = 0; a < q; ++a)
      for (int c = 0; c < 6; ++c) J[a * 6 + c] = alpha * J[a * 6 + c] + beta * r[a] * rJ[c];
  }
  for (int a = 0; a < q; ++a) r[a] *= alpha;
}

// All K terms of the pair (ceres::TinySolver's function concept; jacobian column-major,
// residuals x 6). kResiduals: the total residual count when known at compile time (one
// 3 x 3 coupling: 9, no heap allocation inside the solver), else Eigen::Dynamic.
template <int kResiduals>
struct PairCost {
  enum { NUM_RESIDUALS = kResiduals, NUM_PARAMETERS = 6 };
  using Scalar = double;
  const std::vector<PairTerm>* factors = nullptr;
  int q = 0;
  Loss loss;
  Mat3d R_ref = Mat3d::Identity();
  int NumResiduals() const { return q * static_cast<int>(factors->size()); }
  bool operator()(const double* x, double* res, double* jac) const {
    const int N = NumResiduals();
    double jr[54];
    for (size_t k = 0; k < factors->size(); ++k) {
      double* r = res + k * q;
      (*factors)[k].evaluate(x, R_ref, r, jac ? jr : nullptr);
      if (loss.robust()) apply_loss(loss, q, r, jac ? jr : nullptr);
      if (jac)
        for (int a = 0; a < q; ++a)
          for (int c = 0; c < 6; ++c) jac[c * N + k * q + a] = jr[a * 6 + c];
    }
    return true;
  }
};

template <int kResiduals>
PairSolution refine_sized(std::vector<PairTerm>& factors, const Pose& start, const Loss& loss,
                          int max_iterations, bool unit_weights) {
  PairCost<kResiduals> fn{&factors, factors.front().num_residuals(), loss, start.R};
  ceres::TinySolver<PairCost<kResiduals>> solver;
  solver.options.max_num_iterations = max_iterations;
  solver.options.gradient_tolerance = 1e-14;
  solver.options.parameter_tolerance = 1e-12;
  solver.options.function_tolerance = 1e-12;
  Eigen::Matrix<double, 6, 1> x;
  x << start.position, Vec3d::Zero();
  solver.Solve(fn, &x);
  PairSolution s;
  s.iterations = solver.summary.iterations;
  s.converged = solver.summary.status != ceres::TinySolver<PairCost<kResiduals>>::HIT_MAX_ITERATIONS &&
                std::isfinite(solver.summary.final_cost);
  s.cost = solver.summary.final_cost;
  s.pose = pose_plus(Pose{Vec3d::Zero(), start.R}, x);
  // Fisher information at the solution, re-anchored so that w = 0; each term reweighted
  // by its loss weight there (1 without a robust loss).
  Mat6d F = Mat6d::Zero();
  double xr[6] = {s.pose.position(0), s.pose.position(1), s.pose.position(2), 0, 0, 0};
  double chi2 = 0;
  for (auto& f : factors) {
    const int q = f.num_residuals();
    double r[9], jr[54];
    f.evaluate(xr, s.pose.R, r, jr);
    const Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, 6, Eigen::RowMajor>> Jr(jr, q, 6);
    const double s2 = Eigen::Map<const Eigen::VectorXd>(r, q).squaredNorm();
    if (!loss.robust()) F += Jr.transpose() * Jr;
    else F += loss.weight(s2, q) * (Jr.transpose() * Jr);
    chi2 += loss.chi2(s2, q);
  }
  s.determined = determined(F);
  s.covariance = F.inverse();
  const int N = fn.NumResiduals();
  if (unit_weights && N > 6) s.covariance *= chi2 / (N - 6);
  if (!s.covariance.allFinite()) s.converged = false;
  return s;
}

PairSolution refine(std::vector<PairTerm>& factors, const Pose& start, const Loss& loss,
                    int max_iterations, bool unit_weights) {
  const int total = factors.front().num_residuals() * static_cast<int>(factors.size());
  if (total == 9) return refine_sized<9>(factors, start, loss, max_iterations, unit_weights);
  return refine_sized<Eigen::Dynamic>(factors, start, loss, max_iterations, unit_weights);
}

}  // namespace

std::optional<Pose> closed_form_pair_guess(const PairProblem& P) {
  if (P.src->m() != 3 || P.rcv->n() != 3 || P.couplings.empty()) return std::nullopt;
  Mat3d A, M;
  for (int i = 0; i < 3; ++i) {
    const double g = P.gains.empty() ? 1.0 : P.gains[i];
    A.row(i) = g * P.rcv->measure_axes[i].transpose();
    const Coil& c = P.src->coils[i];
    M.col(i) = c.dipole_moment() * c.axis;
  }
  Mat3d C = Mat3d::Zero();
  for (const auto& c : P.couplings) C += c;
  C /= static_cast<double>(P.couplings.size());
  Eigen::FullPivLU<Mat3d> luA(A), luM(M);
  if (!luA.isInvertible() || !luM.isInvertible()) return std::nullopt;
  const Mat3d X = luA.inverse() * C * luM.inverse();
  const double detX = X.determinant();
  if (!(std::abs(detX) > 0) || !std::isfinite(detX)) return std::nullopt;
  const double k = std::cbrt(std::abs(detX) / 2.0);
  Eigen::JacobiSVD<Mat3d> svd(X, Eigen::ComputeFullV);
  const Vec3d rhat = svd.matrixV().col(0);
  const double d = std::cbrt(kMu0 / (4.0 * kPi * k));
  const Mat3d Rt = X * (1.5 * rhat * rhat.transpose() - Mat3d::Identity()) / k;
  Pose pose;
  pose.position = d * rhat;
  pose.R = project_to_so3(Rt.transpose());
  return pose;
}

PairResult estimate_pair(const PairProblem& P, const PairOptions& opt) {
  opt.validate();
  PairResult out;
  const int n = P.rcv->n(), m = P.src->m(), q = n * m;
  out.dof = q * static_cast<int>(P.couplings.size()) - 6;
  if (q < 6) {
    out.status = PairStatus::kUnderdetermined;
    out.message = "m n = " + std::to_string(q) + " < 6";
    return out;
  }
  if (P.couplings.empty()) {
    out.status = PairStatus::kFailed;
    out.message = "no coupling";
    return out;
  }
  const bool unit = P.covariances.empty();
  std::vector<PairTerm> factors;
  for (size_t k = 0; k < P.couplings.size(); ++k)
    factors.push_back(make_term(*P.src, *P.rcv, P.gains, P.model, P.couplings[k],
                                unit ? Eigen::MatrixXd() : P.covariances[k]));
  std::optional<Pose> start = closed_form_pair_guess(P);
  if (!start && opt.prior_position) {
    start = Pose{*opt.prior_position, opt.prior_rotation.value_or(Mat3d::Identity())};
  }
  if (!start) {
    out.status = PairStatus::kNoInitialGuess;
    out.message = "no closed form for this n x m and no prior";
    return out;
  }
  PairSolution a = refine(factors, *start, opt.loss, opt.max_iterations, unit);
  if (!a.determined && std::isfinite(a.cost)) {  // (converged or not: the null space wanders)
    out.status = PairStatus::kUnderdetermined;
    out.message = "the couplings do not determine all 6 pose components (singular information)";
    out.chosen = a;
    return out;
  }
  // The other hemisphere: a dipole pair's coupling is even in p, so its minimum lies next
  // to -p with the same rotation; from there (the refined p, not the closed-form guess)
  // it converges in a few iterations instead of a full refinement.
  Pose mirror_start = a.converged ? a.pose : *start;
  mirror_start.position = -mirror_start.position;
  PairSolution b = refine(factors, mirror_start, opt.loss, opt.max_iterations, unit);
  if (!a.converged && !b.converged) {
    out.status = PairStatus::kFailed;
    out.message = "Levenberg-Marquardt did not converge";
    out.chosen = a;
    return out;
  }
  if (!b.converged) std::swap(a, b);  // a converged for sure from here on if only one did
  if (!b.converged) {
    out.chosen = a;
    out.status = opt.prior_position ? PairStatus::kOk : PairStatus::kAmbiguous;
    out.message = "mirror solution did not converge";
    return out;
  }
  out.has_mirror = true;
  const double separation = (a.pose.position - b.pose.position).norm();
  if (opt.prior_position) {
    const double da = (a.pose.position - *opt.prior_position).norm();
    const double db = (b.pose.position - *opt.prior_position).norm();
    if (db < da) std::swap(a, b);
    out.chosen = a;
    out.mirror = b;
    if (std::min(da, db) < 0.5 * separation) {
      out.status = PairStatus::kOk;
    } else {
      out.status = PairStatus::kAmbiguous;
      out.message = "prior is not within half the separation of the two solutions";
    }
    return out;
  }
  if (b.cost < a.cost) std::swap(a, b);
  out.chosen = a;
  out.mirror = b;
  out.status = PairStatus::kAmbiguous;
  out.message = "no prior to choose the hemisphere";
  return out;
}

Mat6d pair_fisher(const SensorModel& src, const SensorModel& rcv,
                  const std::vector<double>& gains, const Pose& rel,
                  const std::vector<Eigen::MatrixXd>& covs, FieldModel model) {
  Mat6d F = Mat6d::Zero();
  const double xr[6] = {rel.position(0), rel.position(1), rel.position(2), 0, 0, 0};
  for (const auto& cov : covs) {
    const PairTerm f = make_term(src, rcv, gains, model, Eigen::MatrixXd::Zero(rcv.n(), src.m()), cov);
    const int q = f.num_residuals();
    double r[9], jr[54];
    f.evaluate(xr, rel.R, r, jr);
    const Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, 6, Eigen::RowMajor>> Jr(jr, q, 6);
    F += Jr.transpose() * Jr;
  }
  return F;
}

PairProblem pair_problem(const Layout& layout, const Measurement& m) {
  const Element& rcv = layout.sensor(m.receiver_ref);
  PairProblem P;
  P.src = &layout.element(m.source_ref).model;
  P.rcv = &rcv.model;
  P.gains = rcv.gains;
  P.couplings = {m.coupling};
  if (m.covariance.size() > 0) P.covariances = {m.covariance};
  return P;
}

}  // namespace opmloc
