#include "estimation/chart.h"

#include "estimation/network_state.h"
#include "physics/coupling_jacobian.h"

namespace opmloc {

Mat6d J_tangent_step_pose(const Vec6d& d) {
  Mat6d D = Mat6d::Identity();
  D.bottomRightCorner<3, 3>() = so3_left_jacobian(Vec3d(d.tail<3>()));
  return D;
}

Eigen::Matrix2d J_tangent_step_direction(const Vec3d& a, const Eigen::Vector2d& t) {
  const Eigen::Matrix<double, 3, 2> E = tangent_basis(a);
  const Vec3d w = E * t;
  return tangent_basis(direction_exp(a, t)).transpose() * so3_left_jacobian(w) * E;
}

Eigen::Matrix<double, 5, 5> J_tangent_step_coil(const Vec3d& axis, const Eigen::Matrix<double, 5, 1>& d) {
  Eigen::Matrix<double, 5, 5> D = Eigen::Matrix<double, 5, 5>::Identity();
  D.bottomRightCorner<2, 2>() = J_tangent_step_direction(axis, d.tail<2>());
  return D;
}

}  // namespace opmloc
