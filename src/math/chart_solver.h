// opmloc/math/chart_solver.h — ceres::TinySolver on K unknowns that live on a manifold
// (a pose on SE(3), a direction on S^2, a rigid motion), solved in the chart at the start.
//
// TinySolver has no manifolds: its unknown x is added to (x + dx). Here x is the tangent
// step d from the start state x0, the state is plus(x0, d), and the caller's Jacobian in d
// is its Jacobian in the tangent at the state times the chart's derivative
// d(tangent at plus(x0, d)) / dd (estimation/chart.h: blockdiag(I, J_l(w)) for a pose).
// That is exact for any d, so TinySolver's steps, acceptance and stopping rules are the
// solver's own; the pair estimator (estimation/pair_estimator.cpp) works the same way.
// Used for the one-sensor and one-coil fits (diagnosis/consistency.cpp,
// tracking/head_tracker.cpp).
//
// Stopping (TinySolver's rules, Ceres 2.1): `max_iterations` trial steps (accepted and
// rejected), a step below step_tolerance x (|d| + step_tolerance) (relative to the
// distance travelled: m and rad mixed, so from a start near the optimum it is ~off), or
// a change of the chi^2 below 1e-12 x the residual count after a trial step (an absolute
// threshold: for whitened residuals the chi^2 at the minimum is about the residual count,
// so this is the round-off level). TinySolver's damping grows x2, x4, x8, ... on
// successive rejections and shrinks by at most 1/3 on an acceptance; a fit that runs out
// of iterations says so (`converged` false) and keeps its best point.
//
// Usage (the residuals stacked term by term; J column-major, rows x K, or null):
//   const auto eval = [&](const Vec6d& d, double* r, double* J) {
//     state = pose_plus(start, d);
//     StackedRows<6> rows(n, r, J);
//     for (term : terms) rows.add(term.residual(state), term.J_tangent(state), J_tangent_step_pose(d));
//     return rows.complete();
//   };
//   const ChartSolution<6> s = solve_in_chart<6>(n, eval, {30, 1e-10});
//   state = pose_plus(start, s.step);
#pragma once

#include <algorithm>
#include <cmath>

#include <Eigen/Core>
#include <ceres/tiny_solver.h>

namespace opmloc {

struct LmOptions {
  int max_iterations = 20;
  double step_tolerance = 1e-9;  ///< relative to |d| (+ itself), in the tangent's units
};

template <int K>
struct ChartSolution {
  Eigen::Matrix<double, K, 1> step = Eigen::Matrix<double, K, 1>::Zero();  ///< d at the end
  double chi2 = 0;      ///< sum of the squared residuals there
  int iterations = 0;
  bool converged = false;  ///< stopped by a tolerance, not by max_iterations
  /// Every evaluation succeeded and the cost is finite; otherwise step is zero (the start).
  bool ok = true;
};

/// Writes the residuals of consecutive terms into TinySolver's buffers: r (rows) and,
/// when asked for, J (column-major rows x K).
template <int K>
class StackedRows {
 public:
  StackedRows(int rows, double* r, double* J) : rows_(rows), r_(r), J_(J) {}
  bool jacobian() const { return J_ != nullptr; }
  /// One term: q residuals and, when jacobian(), their q x K Jacobian in the chart:
  /// J_res_tangent (q x K, in the tangent at the state) times J_tangent_step (K x K).
  /// J_res_tangent is not read otherwise.
  template <class R, class JacT, class JacS>
  void add(const R& r, const JacT& J_res_tangent, const JacS& J_tangent_step) {
    const int q = static_cast<int>(r.size());
    if (offset_ + q > rows_) {
      overflow_ = true;
      return;
    }
    Eigen::Map<Eigen::VectorXd>(r_ + offset_, q) = r;
    if (J_)
      Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, K>>(J_, rows_, K).middleRows(offset_, q).noalias() =
          J_res_tangent * J_tangent_step;
    offset_ += q;
  }
  /// True when every row was written and none beyond (the terms matched the rows
  /// announced); rows left unwritten are set to zero.
  bool complete() {
    if (offset_ < rows_) {
      Eigen::Map<Eigen::VectorXd>(r_ + offset_, rows_ - offset_).setZero();
      if (J_)
        Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, K>>(J_, rows_, K).bottomRows(rows_ - offset_).setZero();
    }
    return !overflow_ && offset_ == rows_;
  }

 private:
  int rows_, offset_ = 0;
  double *r_, *J_;
  bool overflow_ = false;
};

namespace detail {
template <int K, class Eval>
struct ChartCost {
  enum { NUM_RESIDUALS = Eigen::Dynamic, NUM_PARAMETERS = K };
  using Scalar = double;
  Eval* eval;
  int rows;
  bool* failed;  // TinySolver does not look at the return value of its first evaluation
  int NumResiduals() const { return rows; }
  bool operator()(const double* x, double* r, double* J) const {
    const bool ok = (*eval)(Eigen::Map<const Eigen::Matrix<double, K, 1>>(x).eval(), r, J);
    if (!ok) *failed = true;
    return ok;
  }
};
}  // namespace detail

/// Minimises the sum of the `rows` squared residuals eval(d, r, J) writes, from d = 0.
/// eval returns false when it cannot evaluate (a programmer's error: the terms did not
/// match `rows`, which no step d changes); the solution is then not ok, as when the cost
/// is not finite.
template <int K, class Eval>
ChartSolution<K> solve_in_chart(int rows, Eval eval, const LmOptions& o) {
  ChartSolution<K> s;
  if (rows <= 0) return s;
  bool failed = false;
  detail::ChartCost<K, Eval> cost{&eval, rows, &failed};
  ceres::TinySolver<detail::ChartCost<K, Eval>> solver;
  solver.options.max_num_iterations = o.max_iterations + 1;  // it counts from 1
  solver.options.parameter_tolerance = o.step_tolerance;
  solver.options.function_tolerance = 1e-12 * rows;
  solver.options.gradient_tolerance = 1e-14;
  solver.Solve(cost, &s.step);
  s.iterations = solver.summary.iterations;
  s.converged = solver.summary.status != ceres::TinySolver<detail::ChartCost<K, Eval>>::HIT_MAX_ITERATIONS;
  s.chi2 = 2 * solver.summary.final_cost;
  s.ok = !failed && std::isfinite(s.chi2) && s.step.allFinite();
  if (!s.ok) s.step.setZero();
  return s;
}

}  // namespace opmloc
