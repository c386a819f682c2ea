#include "estimation/edge_model.h"

#include "physics/coupling_jacobian.h"

#include <array>

namespace opmloc {

namespace {

// d(rotation of the axis)/d(tilt parameters): J_l(E t) E, t = c[k], c[k + 1] (null: 0).
Eigen::Matrix<double, 3, 2> tilt_map(const Vec3d& a0, const double* c, int k) {
  const Eigen::Matrix<double, 3, 2> E = tangent_basis(a0);
  if (!c) return E;
  const Vec3d w = E * Eigen::Vector2d(c[k], c[k + 1]);
  return so3_left_jacobian(w) * E;
}

using EntryBlock = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, 9, 18>;

void receiver_calibration(const Element& rcv, const Edge& e, const EdgeEnds& ends,
                          const CouplingDerivatives& D, EdgeLinearization* out) {
  const CalibrationLayout cr(rcv.model.n(), rcv.model.m());
  EntryBlock J = EntryBlock::Zero(e.entries(), cr.size());
  for (int i = 0; i < e.n; ++i) {
    const Eigen::Matrix<double, 3, 2> T = tilt_map(rcv.model.measure_axes[i], ends.rcv_calib, cr.axis_tilt(i));
    for (int j = 0; j < e.m; ++j) {
      const int row = i * e.m + j;
      J(row, cr.gain(i)) = rcv.gains[i] * D.gain(row);
      J.block<1, 2>(row, cr.axis_tilt(i)) = D.axis_rot.row(row) * T;
    }
  }
  out->J_rcv_calib.noalias() = e.noise.whitener().lazyProduct(J);
}

void source_calibration(const Element& src, const Edge& e, const EdgeEnds& ends,
                        const CouplingDerivatives& D, EdgeLinearization* out) {
  if (e.source.is_fixed()) {
    out->J_src_calib.resize(e.residuals(), 0);
    return;
  }
  if (e.source.is_head_coil()) {
    out->J_src_calib.noalias() = e.noise.whitener() * (D.scale * (ends.chain[0] * ends.rcv_chain[0]));
    return;
  }
  const CalibrationLayout cs(src.model.n(), src.model.m());
  EntryBlock J = EntryBlock::Zero(e.entries(), cs.size());
  for (int j = 0; j < e.m; ++j) {
    const Eigen::Matrix<double, 3, 2> T = tilt_map(src.model.coils[j].axis, ends.src_calib, cs.coil_tilt(j));
    for (int i = 0; i < e.n; ++i) {
      const int row = i * e.m + j;
      J(row, cs.moment(j)) = D.scale(row) * ends.chain[j] * ends.rcv_chain[j];
      J.block<1, 2>(row, cs.coil_tilt(j)) = D.coil_rot.row(row) * T;
    }
  }
  out->J_src_calib.noalias() = e.noise.whitener().lazyProduct(J);
}

}  // namespace

template <class Rhs>
void whitened_product(const SmallMatrix& W, const Rhs& D, BlockJacobian* out) {
  const int r = static_cast<int>(W.rows()), q = static_cast<int>(W.cols()), c = static_cast<int>(D.cols());
  out->resize(r, c);
  for (int i = 0; i < r; ++i) {
    int lo = 0, hi = q;
    while (lo < q && W(i, lo) == 0.0) ++lo;
    while (hi > lo && W(i, hi - 1) == 0.0) --hi;
    for (int j = 0; j < c; ++j) {
      double acc = 0.0;
      for (int k = lo; k < hi; ++k) acc += W(i, k) * D(k, j);
      (*out)(i, j) = acc;
    }
  }
}
template void whitened_product(const SmallMatrix&, const SmallMatrix&, BlockJacobian*);

namespace {

void geometry_columns(const Edge& e, const EdgeEnds& ends, const CouplingDerivatives& D,
                      EdgeLinearization* out) {
  const SmallMatrix& W = e.noise.whitener();
  whitened_product(W, D.rcv_pose, &out->J_rcv_pose);
  if (e.source.is_sensor()) {
    out->src_geom_size = 6;
    whitened_product(W, D.src_pose, &out->J_src_geom);
  } else if (e.source.is_head_coil()) {
    out->src_geom_size = 5;
    Eigen::Matrix<double, Eigen::Dynamic, 5, 0, 9, 5> G(e.entries(), 5);
    G.leftCols<3>() = D.src_pose.leftCols<3>();
    G.rightCols<2>() = D.coil_rot * tangent_basis(ends.coils.coil[0].axis);
    out->J_src_geom.noalias() = W.lazyProduct(G);
  } else {
    out->src_geom_size = 0;
    out->J_src_geom.resize(e.residuals(), 0);
  }
}

}  // namespace

void apply_chain(const Edge& e, const double* curvature, const double* rcv_curvature, EdgeEnds* ends) {
  for (int j = 0; j < e.m; ++j) {
    const double f2 = e.frequency[j] * e.frequency[j];
    ends->chain[j] = curvature ? 1.0 + curvature[0] * f2 : 1.0;
    ends->rcv_chain[j] = rcv_curvature ? 1.0 + rcv_curvature[0] * f2 : 1.0;
    ends->coils.scale[j] *= ends->chain[j] * ends->rcv_chain[j];
  }
}

EdgeEnds edge_ends(const Layout& L, const NetworkState& x, const Edge& e) {
  EdgeEnds ends;
  ends.src = emitter_pose(L, x, e.source);
  ends.rcv = x.pose[e.receiver.value];
  ends.coils = emitter_view(L, x, e.source);
  ends.axes = receiver_view(L, x, e.receiver);
  if (e.source.is_sensor()) ends.src_calib = x.calib[e.source.index].data();
  ends.rcv_calib = x.calib[e.receiver.value].data();
  apply_chain(e, x.chain.size() > 0 ? x.chain.data() : nullptr,
              x.receiver_curvature.size() > 0 ? &x.receiver_curvature[e.receiver.value] : nullptr, &ends);
  return ends;
}

SmallVector predict_edge(const Layout& L, const NetworkState& x, const Edge& e, FieldModel model) {
  const EdgeEnds ends = edge_ends(L, x, e);
  const CouplingMatrix<double> C = coupling<double>(ends.coils, ends.axes, ends.src.position, ends.src.R,
                                                    ends.rcv.position, ends.rcv.R, model);
  SmallVector h(e.entries());
  for (int i = 0; i < e.n; ++i)
    for (int j = 0; j < e.m; ++j) h(i * e.m + j) = C(i, j);
  return h;
}

void linearize_edge(const Layout& L, const Edge& e, const EdgeEnds& ends, FieldModel model,
                    EdgeJacobians which, EdgeLinearization* out) {
  const int q = e.entries();
  out->residual.resize(e.residuals());
  out->predicted.resize(q);
  CouplingMatrix<double> C;
  CouplingDerivatives D;
  const bool calib = which == EdgeJacobians::kAll;
  if (which == EdgeJacobians::kNone) {  // value only (trial steps of the solvers): 5x cheaper
    C = coupling<double>(ends.coils, ends.axes, ends.src.position, ends.src.R, ends.rcv.position, ends.rcv.R, model);
  } else {
    coupling_with_jacobians(ends.coils, ends.axes, ends.src, ends.rcv, model,
                            calib || e.source.is_head_coil(), &C, &D);
  }
  for (int i = 0; i < e.n; ++i)
    for (int j = 0; j < e.m; ++j) out->predicted(i * e.m + j) = C(i, j) + e.offset(i * e.m + j);
  e.noise.whiten(SmallVector(out->predicted - e.measured), &out->residual);
  if (which == EdgeJacobians::kNone) return;
  geometry_columns(e, ends, D, out);
  if (!calib) return;
  // d/d curvature = sum_j f_j^2 d/d chain_j, d/d chain_j = d/d scale_j * scale_j / chain_j.
  SmallVector Jc = SmallVector::Zero(q), Jr = SmallVector::Zero(q);
  for (int i = 0; i < e.n; ++i)
    for (int j = 0; j < e.m; ++j) {
      const double base = D.scale(i * e.m + j) * ends.coils.scale[j] * e.frequency[j] * e.frequency[j];
      Jc(i * e.m + j) = base / ends.chain[j];
      Jr(i * e.m + j) = base / ends.rcv_chain[j];
    }
  out->J_chain.noalias() = e.noise.whitener().lazyProduct(Jc);
  out->J_rcv_curvature.noalias() = e.noise.whitener().lazyProduct(Jr);
  receiver_calibration(L.sensor(e.receiver), e, ends, D, out);
  source_calibration(L.element(e.source), e, ends, D, out);
}

void linearize_edge(const Layout& L, const NetworkState& x, const Edge& e, FieldModel model,
                    EdgeJacobians which, EdgeLinearization* out) {
  linearize_edge(L, e, edge_ends(L, x, e), model, which, out);
}

}  // namespace opmloc
