// opmloc/physics/coupling_jacobian.h — the coupling and its Jacobians with respect to
// both poses and to the calibration of both ends, by the chain rule around the one
// templated field model:
//
//   C_ij = g_i A_i . B_j,   A_i = R_rcv a_i,   B_j = s_j R_src b_j(q),   q = R_src^T (p_rcv - p_src),
//
// b_j and its gradient G_j = db_j/dq come from coil_field_gradient (loops: the scalar
// expressions of loop_field differentiated in (rho, z) by a two-component dual number;
// dipoles: coil_field<Jet<double, 3>>); with left perturbations R -> Exp(d) R about the outer axes:
//   dC_ij/dp_rcv = g_i A_i^T R_src G_j R_src^T = -dC_ij/dp_src
//   dC_ij/dd_rcv = g_i (A_i x B_j)^T
//   dC_ij/dd_src = g_i A_i^T (R_src G_j R_src^T [p_rcv - p_src]x - [B_j]x)
// and for the calibration (left perturbations of an axis, in its own element's frame):
//   dC_ij/dg_i   = A_i . B_j
//   dC_ij/dr_i   = g_i (a_i x R_rcv^T B_j)^T          (axis i rotated: a_i -> Exp(r) a_i)
//   dC_ij/ds_j   = g_i A_i . R_src b_j
//   dC_ij/dt_j   = g_i A_i^T R_src s_j (G_j [q - c_j]x - [b_j]x)   (coil j rotated about its centre c_j)
// With a vapour cell (points u_k, weights w_k; u_k in the source frame) b_j and G_j are
// the cell averages and H_j = sum_k w_k G_j(q + u_k) [u_k]x adds, with H_out = s_j R_src H_j R_src^T,
//   dC_ij/dd_rcv -= g_i A_i^T H_out,   dC_ij/dd_src += g_i A_i^T H_out,   dC_ij/dt_j += g_i A_i^T R_src s_j H_j
// (the cell turns with its receiver).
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

/// Field b of coil `c` at the receiver cell centre q (source frame), averaged over the
/// receiver's cell (points rotated by R_src_rcv), its gradient G = db/dq and
/// H = sum_k w_k G_k [u_k]x (u_k the k-th cell point in the source frame; 0 for a point
/// cell), from coil_field_gradient.
/// Field b of coil `c` at p (source frame) and its gradient G = db/dp: the loops
/// analytically (loop_field_gradient), a dipole through the Jet<3> of coil_field.
/// kAnalyticLoopGradient false selects the Jet path for loops too (the reference of the
/// tests). The analytic path was once off because `localize` failed with it on 128-sensor
/// recordings with saturated pairs; the cause was not the gradient (equal to the Jet one to
/// 1e-12) but pair solves with singular information (pair_estimator.h, kPairSingularRcond)
/// whose round-off covariances either path could turn into NaN in the chaining.
inline constexpr bool kAnalyticLoopGradient = true;

inline void coil_field_gradient(const Coil& c, const Vec3d& p, FieldModel model, Vec3d* b, Mat3d* G) {
  if (!kAnalyticLoopGradient || model == FieldModel::kDipole || c.type == CoilType::kDipole) {
    using J3 = ceres::Jet<double, 3>;
    const Vec3<J3> xj(J3(p(0), 0), J3(p(1), 1), J3(p(2), 2));
    const Vec3<J3> bj = coil_field<J3>(c, xj, model);
    for (int r = 0; r < 3; ++r) {
      (*b)(r) = bj(r).a;
      G->row(r) = bj(r).v.transpose();
    }
    return;
  }
  const Vec3d d = p - c.offset;
  const double I = c.turns * c.current;
  if (c.type == CoilType::kLoop) {
    loop_field_gradient(c.radius, I, c.axis, d, b, G);
    return;
  }
  const Vec3d h = 0.5 * c.radius * c.axis;  // Helmholtz: two coaxial loops at +-radius/2
  Vec3d b2;
  Mat3d G2;
  loop_field_gradient(c.radius, I, c.axis, Vec3d(d - h), b, G);
  loop_field_gradient(c.radius, I, c.axis, Vec3d(d + h), &b2, &G2);
  *b += b2;
  *G += G2;
}

inline void cell_field_gradient(const Coil& c, const Vec3d& q, const Mat3d& R_src_rcv, const ReceiverAxes& rcv,
                                FieldModel model, Vec3d* b, Mat3d* G, Mat3d* H) {
  auto field = [&](const Vec3d& x, Vec3d* bx, Mat3d* Gx) { coil_field_gradient(c, x, model, bx, Gx); };
  if (!rcv.cell) {
    field(q, b, G);
    H->setZero();
    return;
  }
  const CellRule& rule = rcv.cell_rule(c, q, model);
  b->setZero();
  G->setZero();
  H->setZero();
  for (int k = 0; k < rule.size(); ++k) {
    const Vec3d u = R_src_rcv * rule.points[k];
    Vec3d bk;
    Mat3d Gk;
    field(Vec3d(q + u), &bk, &Gk);
    const double w = rule.weights[k];
    *b += w * bk;
    *G += w * Gk;
    *H += w * (Gk * hat(u));
  }
}

/// Value and derivatives. `calibration` false skips the calibration rows.
inline void coupling_with_jacobians(const EmitterCoils& src, const ReceiverAxes& rcv,
                                    const Pose& ps, const Pose& pr, FieldModel model,
                                    bool calibration, CouplingMatrix<double>* C,
                                    CouplingDerivatives* D) {
  const int n = rcv.n, m = src.m, q_rows = n * m;
  const Vec3d delta = pr.position - ps.position;
  const Vec3d q = ps.R.transpose() * delta;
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
  const Mat3d R_src_rcv = ps.R.transpose() * pr.R;
  for (int j = 0; j < m; ++j) {
    Vec3d b;
    Mat3d G, H;  // H = sum_k w_k G_k [u_k]x over the cell (0 for a point cell)
    cell_field_gradient(src.coil[j], q, R_src_rcv, rcv, model, &b, &G, &H);
    const double s = src.scale[j];
    const Vec3d Bunit = ps.R * b;
    const Vec3d B = s * Bunit;
    const Mat3d Gout = s * (ps.R * G * ps.R.transpose());
    const bool cell = static_cast<bool>(rcv.cell);
    const Mat3d Hout = cell ? Mat3d(s * (ps.R * H * ps.R.transpose())) : Mat3d::Zero();
    const Mat3d dB_dsrc_rot = cell ? Mat3d(Gout * Dx - hat(B) + Hout) : Mat3d(Gout * Dx - hat(B));
    Mat3d dB_dcoil_rot;
    if (calibration)
      dB_dcoil_rot = cell ? Mat3d(ps.R * (s * (G * hat(Vec3d(q - src.coil[j].offset)) + H - hat(b))))
                          : Mat3d(ps.R * (s * (G * hat(Vec3d(q - src.coil[j].offset)) - hat(b))));
    for (int i = 0; i < n; ++i) {
      const double g = rcv.gain[i];
      const int row = i * m + j;
      (*C)(i, j) = g * A[i].dot(B);
      const Eigen::RowVector3d dp = g * A[i].transpose() * Gout;
      D->rcv_pose.block<1, 3>(row, 0) = dp;
      D->rcv_pose.block<1, 3>(row, 3) = g * A[i].cross(B).transpose();
      if (cell) D->rcv_pose.block<1, 3>(row, 3) -= g * A[i].transpose() * Hout;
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
