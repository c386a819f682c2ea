#include "physics/closed_loop.h"

namespace opmloc {

namespace {
ReceiverAxes unit_gains(ReceiverAxes a) {
  a.gain = {1.0, 1.0, 1.0};
  return a;
}
}  // namespace

Eigen::MatrixXd self_coupling(const EmitterCoils& coils, const ReceiverAxes& axes, FieldModel model) {
  const CouplingMatrix<double> S = coupling<double>(coils, unit_gains(axes), Vec3d::Zero(), Mat3d::Identity(),
                                                    Vec3d::Zero(), Mat3d::Identity(), model);
  return Eigen::MatrixXd(S);
}

ClosedLoopNetwork::ClosedLoopNetwork(const std::vector<EmitterCoils>& coils, const std::vector<ReceiverAxes>& axes,
                                     const std::vector<Pose>& poses, const std::vector<bool>& closed,
                                     FieldModel model) {
  const int N = static_cast<int>(poses.size());
  for (int i = 0; i < N; ++i) {
    offset_.push_back(total_);
    n_.push_back(axes[i].n);
    total_ += axes[i].n;
    any_closed_ = any_closed_ || closed[i];
  }
  M_ = Eigen::MatrixXd::Zero(total_, total_);
  if (!any_closed_) return;
  // The self coupling of a point dipole is singular: closed loop needs finite coils (the
  // layout parser enforces it), and the model of the feedback is always the exact field.
  for (int k = 0; k < N; ++k) {
    if (!closed[k] || coils[k].m == 0 || n_[k] == 0) continue;
    const Eigen::MatrixXd S = self_coupling(coils[k], axes[k], FieldModel::kExact);
    const Eigen::MatrixXd P = S.completeOrthogonalDecomposition().pseudoInverse();  // m_k x n_k
    for (int i = 0; i < N; ++i) {
      if (i == k || n_[i] == 0) continue;
      const CouplingMatrix<double> W = coupling<double>(coils[k], unit_gains(axes[i]), poses[k].position, poses[k].R,
                                                        poses[i].position, poses[i].R, model);
      M_.block(offset_[i], offset_[k], n_[i], n_[k]) = W * P;
    }
  }
}

Eigen::MatrixXd ClosedLoopNetwork::solve(const Eigen::MatrixXd& b, int excluded) const {
  Eigen::MatrixXd z = Eigen::MatrixXd::Zero(total_, b.cols());
  std::vector<int> idx;
  for (int i = 0; i < static_cast<int>(offset_.size()); ++i)
    if (i != excluded)
      for (int r = 0; r < n_[i]; ++r) idx.push_back(offset_[i] + r);
  if (!any_closed_) {
    z(idx, Eigen::all) = b(idx, Eigen::all);
    return z;
  }
  Eigen::MatrixXd A = M_(idx, idx);
  A.diagonal().array() += 1.0;
  const Eigen::MatrixXd zi = A.partialPivLu().solve(Eigen::MatrixXd(b(idx, Eigen::all)));
  z(idx, Eigen::all) = zi;
  return z;
}

std::vector<Eigen::MatrixXd> closed_loop_readings(const ClosedLoopNetwork& net, const EmitterCoils& emitter,
                                                  const Pose& pe, int excluded, const std::vector<ReceiverAxes>& axes,
                                                  const std::vector<Pose>& poses, FieldModel model) {
  const int N = static_cast<int>(poses.size());
  Eigen::MatrixXd b = Eigen::MatrixXd::Zero(net.total_rows(), emitter.m);
  for (int i = 0; i < N; ++i) {
    if (i == excluded || axes[i].n == 0) continue;
    b.middleRows(net.offset(i), net.rows(i)) =
        coupling<double>(emitter, unit_gains(axes[i]), pe.position, pe.R, poses[i].position, poses[i].R, model);
  }
  const Eigen::MatrixXd z = net.solve(b, excluded);
  std::vector<Eigen::MatrixXd> out(N);
  for (int i = 0; i < N; ++i) {
    if (i == excluded || axes[i].n == 0) continue;
    out[i] = z.middleRows(net.offset(i), net.rows(i));
    for (int a = 0; a < axes[i].n; ++a) out[i].row(a) *= axes[i].gain[a];
  }
  return out;
}

}  // namespace opmloc
