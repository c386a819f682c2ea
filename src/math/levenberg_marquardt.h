// opmloc/math/levenberg_marquardt.h — a small dense Levenberg–Marquardt loop on K unknowns
// that live on a manifold: the caller forms the normal equations at the current state and
// applies (or undoes) a tangent step, so poses (SE(3)), directions (S^2) and plain vectors
// share one loop. Used for one-sensor and one-coil fits (diagnosis/consistency.cpp,
// tracking/head_tracker.cpp), where ceres::TinySolver does not fit: it has no manifolds.
//
// Step: d = -(J^T J + lambda diag(J^T J))^-1 J^T r; accepted when the cost falls (lambda
// / 10, at least 1e-9), else undone (lambda x 10, giving up beyond 1e8). Stops after
// `max_iterations` or an accepted step whose largest component is below `step_tolerance`.
//
// Usage:
//   struct N { Mat6d JtJ; Vec6d Jtr; double cost; };
//   const N n = levenberg_marquardt<N>(
//       [&](bool jacobians) { return normal_equations(x, jacobians); },   // cost always
//       [&](const Vec6d& d) { old = x; x = pose_plus(x, d); }, [&] { x = old; }, {30, 1e-10});
#pragma once

#include <algorithm>

#include <Eigen/Cholesky>
#include <Eigen/Core>

namespace opmloc {

struct LmOptions {
  int max_iterations = 20;
  double step_tolerance = 1e-9;  ///< in the tangent's units
};

/// N: the normal equations (members JtJ, Jtr, cost). normal(jacobians) evaluates them at
/// the current state (JtJ and Jtr only when `jacobians`), step(d) applies the tangent step
/// d, undo() restores the state before it. Returns the normal equations at the end.
template <class N, class NormalFn, class StepFn, class UndoFn>
N levenberg_marquardt(NormalFn normal, StepFn step, UndoFn undo, const LmOptions& o) {
  N n = normal(true);
  double lambda = 1e-6;
  for (int it = 0; it < o.max_iterations; ++it) {
    auto A = n.JtJ;
    A.diagonal() *= 1.0 + lambda;
    const auto d = (-A.ldlt().solve(n.Jtr)).eval();
    if (!d.allFinite()) break;
    step(d);
    const N trial = normal(false);
    if (trial.cost < n.cost) {
      n = normal(true);
      lambda = std::max(1e-9, lambda / 10);
      if (d.cwiseAbs().maxCoeff() < o.step_tolerance) break;
    } else {
      undo();
      lambda *= 10;
      if (lambda > 1e8) break;
    }
  }
  return n;
}

}  // namespace opmloc
