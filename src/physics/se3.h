// opmloc/physics/se3.h — rigid transforms of the outer frame, and how they move poses and
// pose covariances.
//
// A transform T = (R, t) maps points p -> R p + t and poses (p, R_p) -> (R p + t, R R_p).
// Pose perturbations in this project are (dp, dth) with p + dp and Exp(dth) R_p, both about
// the *outer* frame's axes (INTERFACES.md). Under T they become (R dp, R dth): the
// adjoint of T in this convention is blockdiag(R, R), and a 6x6 covariance moves as
// Ad Sigma Ad^T. The gauge basis of a global infinitesimal rigid motion (dt, dtheta) of
// the outer frame acting on a pose at p is dp = dt + dtheta x p, dth = dtheta.
#pragma once

#include <Eigen/Core>

#include "physics/rotation.h"
#include "physics/sensor_model.h"

namespace opmloc {

using Mat6d = Eigen::Matrix<double, 6, 6>;
using Vec6d = Eigen::Matrix<double, 6, 1>;

struct SE3 {
  Mat3d R = Mat3d::Identity();
  Vec3d t = Vec3d::Zero();

  static SE3 from_pose(const Pose& p) { return SE3{p.R, p.position}; }
  Vec3d apply(const Vec3d& p) const { return R * p + t; }
  Vec3d rotate(const Vec3d& v) const { return R * v; }
  Pose apply(const Pose& q) const { return Pose{apply(q.position), R * q.R}; }
  SE3 inverse() const { return {R.transpose(), -(R.transpose() * t)}; }
  SE3 compose(const SE3& o) const { return {R * o.R, R * o.t + t}; }

  /// The map of pose perturbations (dp, dth) under this transform: blockdiag(R, R).
  Mat6d adjoint() const {
    Mat6d A = Mat6d::Zero();
    A.block<3, 3>(0, 0) = R;
    A.block<3, 3>(3, 3) = R;
    return A;
  }
  Mat6d transform_covariance(const Mat6d& C) const {
    const Mat6d A = adjoint();
    return A * C * A.transpose();
  }
};

/// Historical name of SE3 in this code base (the patent's "change of frame").
using RigidTransform = SE3;

/// Gauge basis: d(pose perturbation) of a pose at p under a global rigid motion (dt,
/// dtheta) of the outer frame. Columns: dt (3), dtheta (3).
inline Mat6d rigid_motion_basis(const Vec3d& p) {
  Mat6d G = Mat6d::Identity();
  G.block<3, 3>(0, 3) = -hat(p);
  return G;
}

/// Left-perturbation Plus on a pose: (p + dp, Exp(dth) R), rotation re-projected on SO(3).
inline Pose pose_plus(const Pose& x, const Vec6d& d) {
  return Pose{x.position + d.head<3>(), project_to_so3(exp_so3(Vec3d(d.tail<3>())) * x.R)};
}

/// pose_plus for small steps from a rotation (the filters'): the rotation re-projected by
/// project_near_rotation (the same to round-off, without an SVD).
inline Pose pose_plus_near(const Pose& x, const Vec6d& d) {
  return Pose{x.position + d.head<3>(), project_near_rotation(exp_so3(Vec3d(d.tail<3>())) * x.R)};
}

/// Its inverse: the perturbation taking b to a (a (-) b).
inline Vec6d pose_minus(const Pose& a, const Pose& b) {
  Vec6d d;
  d.head<3>() = a.position - b.position;
  d.tail<3>() = log_so3(a.R * b.R.transpose());
  return d;
}

}  // namespace opmloc
