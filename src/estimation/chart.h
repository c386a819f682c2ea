// opmloc/estimation/chart.h — the derivatives of the states' charts, for fits solved in
// the chart at their start (math/chart_solver.h): how the tangent at plus(x0, d), in which
// the edge models give their Jacobians, moves with the step d itself.
//
// Pose (pose_plus, left perturbation): plus(x0, d) = (p0 + d_p, Exp(d_w) R0); a step dd
// moves it by the tangent (dd_p, J_l(d_w) dd_w) at plus(x0, d), J_l the left Jacobian
// of SO(3). The same holds for the head's rigid motion turned about the constellation's
// centroid (tracking/head_tracker.cpp): the centroid moves with d_p.
//
// Direction (direction_exp): b = Exp(E(a) t) a; a step dt moves it by the tangent
// E(b)^T J_l(E(a) t) E(a) dt at b, in b's own tangent basis E(b).
#pragma once

#include <Eigen/Core>

#include "physics/rotation.h"
#include "physics/se3.h"

namespace opmloc {

/// d(tangent at pose_plus(x0, d)) / dd (6 x 6), for any x0.
Mat6d J_tangent_step_pose(const Vec6d& d);
/// d(tangent at direction_exp(a, t), in tangent_basis of it) / dt (2 x 2).
Eigen::Matrix2d J_tangent_step_direction(const Vec3d& a, const Eigen::Vector2d& t);
/// A coil's (position, axis tangent) step: blockdiag(I3, J_tangent_step_direction).
Eigen::Matrix<double, 5, 5> J_tangent_step_coil(const Vec3d& axis, const Eigen::Matrix<double, 5, 1>& d);

}  // namespace opmloc
