// opmloc/physics/rotation.h — SO(3) exponential/logarithm, templated on the scalar.
//
// Convention (INTERFACES.md): a rotation R_outer_sensor has the sensor's x, y, z axes
// (expressed in the outer frame) as its columns. Small rotations and covariances are
// *left* perturbations about the outer frame's axes: R = Exp(w) * R0, w in rad.
#pragma once

#include <algorithm>
#include <cmath>

#include "physics/scalar.h"

namespace opmloc {

/// Skew-symmetric matrix [w]x such that [w]x v = w x v.
template <class T>
Mat3<T> hat(const Vec3<T>& w) {
  Mat3<T> W;
  W << T(0), -w(2), w(1), w(2), T(0), -w(0), -w(1), w(0), T(0);
  return W;
}

/// Rodrigues' formula. Exact to rounding for any |w|; uses a Taylor series below
/// |w| = 1e-4 so that Jets stay finite at w = 0.
template <class T>
Mat3<T> exp_so3(const Vec3<T>& w) {
  using std::cos;
  using std::sin;
  using std::sqrt;
  const T theta2 = w.squaredNorm();
  T a, b;  // R = I + a [w]x + b [w]x^2
  if (scalar_part(theta2) < 1e-8) {
    a = T(1.0) - theta2 / 6.0 + theta2 * theta2 / 120.0;
    b = T(0.5) - theta2 / 24.0 + theta2 * theta2 / 720.0;
  } else {
    const T theta = sqrt(theta2);
    a = sin(theta) / theta;
    b = (T(1.0) - cos(theta)) / theta2;
  }
  const Mat3<T> W = hat(w);
  return Mat3<T>::Identity() + a * W + b * (W * W);
}

/// Inverse of exp_so3 for rotations away from pi (|angle| < pi - 1e-6); double only.
inline Vec3d log_so3(const Mat3d& R) {
  const double c = std::clamp((R.trace() - 1.0) * 0.5, -1.0, 1.0);
  const double theta = std::acos(c);
  const Vec3d v(R(2, 1) - R(1, 2), R(0, 2) - R(2, 0), R(1, 0) - R(0, 1));
  if (theta < 1e-6) return 0.5 * v;
  if (theta > kPi - 1e-6) {
    // Near pi: take the axis from the symmetric part.
    const Mat3d B = 0.5 * (R + Mat3d::Identity());
    int i = 0;
    B.diagonal().maxCoeff(&i);
    Vec3d axis = B.col(i) / std::sqrt(std::max(B(i, i), 1e-300));
    if (axis.dot(v) < 0) axis = -axis;
    return theta * axis.normalized();
  }
  return theta / (2.0 * std::sin(theta)) * v;
}

/// Nearest rotation matrix (Frobenius) to M, with det = +1.
inline Mat3d project_to_so3(const Mat3d& M);

/// Angle (rad) of the rotation Ra^T Rb.
inline double rotation_angle(const Mat3d& Ra, const Mat3d& Rb) {
  const double c = std::clamp(((Ra.transpose() * Rb).trace() - 1.0) * 0.5, -1.0, 1.0);
  return std::acos(c);
}

}  // namespace opmloc

#include <Eigen/SVD>
namespace opmloc {
inline Mat3d project_to_so3(const Mat3d& M) {
  Eigen::JacobiSVD<Mat3d> svd(M, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Mat3d D = Mat3d::Identity();
  if ((svd.matrixU() * svd.matrixV().transpose()).determinant() < 0) D(2, 2) = -1.0;
  return svd.matrixU() * D * svd.matrixV().transpose();
}

/// project_to_so3 for a matrix within round-off of a rotation (a product of rotations,
/// as in the filters' every step): one Newton step of the polar decomposition,
/// (M + M^-T) / 2, which squares the departure from orthonormality (1e-15 -> below
/// round-off) for ~60 flops instead of an SVD; any other matrix goes to the SVD.
inline Mat3d project_near_rotation(const Mat3d& M) {
  if (!((M.transpose() * M - Mat3d::Identity()).cwiseAbs().maxCoeff() < 1e-10)) return project_to_so3(M);
  Mat3d cof;  // cofactors: M^-T = cof / det M
  cof.col(0) = M.col(1).cross(M.col(2));
  cof.col(1) = M.col(2).cross(M.col(0));
  cof.col(2) = M.col(0).cross(M.col(1));
  const double det = M.col(0).dot(cof.col(0));
  if (!(det > 0)) return project_to_so3(M);
  return 0.5 * (M + cof / det);
}
}  // namespace opmloc
