// opmloc/physics/coupling_jacobian.h — the coupling and its Jacobians with respect to
// both poses and to the calibration of both ends, by the chain rule around the one
// templated field model:
//
//   C_ij = g_i A_i . B_j,   A_i = R_rcv a_i,   B_j = s_j R_src b_j(q),   q = R_src^T (p_rcv - p_src),
//
// b_j and its gradient G_j = db_j/dq come from coil_field<Jet<double, 3>> (the same code
// the value uses); with left perturbations R -> Exp(d) R about the outer axes:
//   dC_ij/dp_rcv = g_i A_i^T R_src G_j R_src^T = -dC_ij/dp_src
//   dC_ij/dd_rcv = g_i (A_i x B_j)^T
//   dC_ij/dd_src = g_i A_i^T (R_src G_j R_src^T [p_rcv - p_src]x - [B_j]x)
// and for the calibration (left perturbations of an axis, in its own element's frame):
//   dC_ij/dg_i   = A_i . B_j
//   dC_ij/dr_i   = g_i (a_i x R_rcv^T B_j)^T          (axis i rotated: a_i -> Exp(r) a_i)
//   dC_ij/ds_j   = g_i A_i . R_src b_j
//   dC_ij/dt_j   = g_i A_i^T R_src s_j (G_j [q - c_j]x - [b_j]x)   (coil j rotated about its centre c_j)
// This is ~10x cheaper than pushing a 12-component Jet through the whole coupling, and is
// checked against the Jet path (generic_coupling) in the tests.
#pragma once

#include <ceres/jet.h>

#include "physics/coupling.h"
#include "physics/rotation.h"

namespace opmloc {

/// Rows: the row-major entries (i m + j) of the n x m coupling; columns: (p, d) of a pose.
using CouplingJacobian = Eigen::Matrix<double, Eigen::Dynamic, 6, 0, 9, 6>;
using EntryColumn = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, 9, 1>;
using EntryRotation = Eigen::Matrix<double, Eigen::Dynamic, 3, 0, 9, 3>;

/// Derivatives of every entry (row i m + j). The calibration rows concern only the axis
/// i and the coil j of that entry.
struct CouplingDerivatives {
  CouplingJacobian src_pose, rcv_pose;
  EntryColumn gain;         ///< dC_ij / dg_i
  EntryRotation axis_rot;   ///< dC_ij / d(rotation of axis i), receiver frame
  EntryColumn scale;        ///< dC_ij / ds_j
  EntryRotation coil_rot;   ///< dC_ij / d(rotation of coil j about its centre), emitter frame
};

/// Value and derivatives. `calibration` false skips the calibration rows.
inline void coupling_with_jacobians(const EmitterCoils& src, const ReceiverAxes& rcv,
                                    const Pose& ps, const Pose& pr, FieldModel model,
                                    bool calibration, CouplingMatrix<double>* C,
                                    CouplingDerivatives* D) {
  using J3 = ceres::Jet<double, 3>;
  const int n = rcv.n, m = src.m, q_rows = n * m;
  const Vec3d delta = pr.position - ps.position;
  const Vec3d q = ps.R.transpose() * delta;
  const Vec3<J3> qj(J3(q(0), 0), J3(q(1), 1), J3(q(2), 2));
  C->resize(n, m);
  D->src_pose.resize(q_rows, 6);
  D->rcv_pose.resize(q_rows, 6);
  if (calibration) {
    D->gain.resize(q_rows);
    D->axis_rot.resize(q_rows, 3);
    D->scale.resize(q_rows);
    D->coil_rot.resize(q_rows, 3);
  }
  Vec3d A[3];
  for (int i = 0; i < n; ++i) A[i] = pr.R * rcv.axis[i];
  const Mat3d Dx = hat(delta);
  for (int j = 0; j < m; ++j) {
    const Vec3<J3> bj = coil_field<J3>(src.coil[j], qj, model);
    Vec3d b;
    Mat3d G;
    for (int r = 0; r < 3; ++r) {
      b(r) = bj(r).a;
      G.row(r) = bj(r).v.transpose();
    }
    const double s = src.scale[j];
    const Vec3d Bunit = ps.R * b;
    const Vec3d B = s * Bunit;
    const Mat3d Gout = s * (ps.R * G * ps.R.transpose());
    const Mat3d dB_dsrc_rot = Gout * Dx - hat(B);
    Mat3d dB_dcoil_rot;
    if (calibration) dB_dcoil_rot = ps.R * (s * (G * hat(Vec3d(q - src.coil[j].offset)) - hat(b)));
    for (int i = 0; i < n; ++i) {
      const double g = rcv.gain[i];
      const int row = i * m + j;
      (*C)(i, j) = g * A[i].dot(B);
      const Eigen::RowVector3d dp = g * A[i].transpose() * Gout;
      D->rcv_pose.block<1, 3>(row, 0) = dp;
      D->rcv_pose.block<1, 3>(row, 3) = g * A[i].cross(B).transpose();
      D->src_pose.block<1, 3>(row, 0) = -dp;
      D->src_pose.block<1, 3>(row, 3) = g * A[i].transpose() * dB_dsrc_rot;
      if (!calibration) continue;
      D->gain(row) = A[i].dot(B);
      D->axis_rot.row(row) = g * rcv.axis[i].cross(Vec3d(pr.R.transpose() * B)).transpose();
      D->scale(row) = g * A[i].dot(Bunit);
      D->coil_rot.row(row) = g * A[i].transpose() * dB_dcoil_rot;
    }
  }
}

/// Left Jacobian of SO(3): d Exp(w) = [J_l(w) dw]x Exp(w).
inline Mat3d so3_left_jacobian(const Vec3d& w) {
  const double t2 = w.squaredNorm();
  const Mat3d W = hat(w);
  if (t2 < 1e-10) return Mat3d::Identity() + 0.5 * W + W * W / 6.0;
  const double t = std::sqrt(t2);
  return Mat3d::Identity() + (1.0 - std::cos(t)) / t2 * W + (t - std::sin(t)) / (t2 * t) * (W * W);
}

}  // namespace opmloc
