// opmloc/estimation/network_information.cpp — chi^2 and the Fisher information of a
// NetworkProblem at a state: every used edge linearised once (edge_model.h) into the
// blocks of the parameter table, plus the priors' information.
#include "estimation/network_problem.h"

#include <array>

#include "math/stage_timer.h"

namespace opmloc {

double NetworkProblem::chi2(const NetworkState& x, int* residuals) const {
  double c = 0;
  int r = 0;
  EdgeLinearization lin;
  for (const Edge& e : G_.edges()) {
    if (!uses(e)) continue;
    linearize_edge(L_, x, e, opt_.model, EdgeJacobians::kNone, &lin);
    c += opt_.loss.chi2(lin.residual.squaredNorm(), e.residuals());
    r += e.residuals();
  }
  if (residuals) *residuals = r;
  return c;
}

namespace {

// F(idx, idx) += w M, by the contiguous runs of idx (an edge's blocks: a few runs of up
// to ~20 components) so that each pair of runs is one vectorised block update instead
// of scattered scalar ones (the scatter was most of information() on 128 sensors).
void add_by_runs(const std::vector<int>& idx, const Eigen::MatrixXd& M, double w, Eigen::MatrixXd* F,
                 std::vector<std::array<int, 3>>* runs) {
  runs->clear();  // (position in idx, global index, length)
  for (int k = 0; k < static_cast<int>(idx.size()); ++k)
    if (!runs->empty() && runs->back()[1] + runs->back()[2] == idx[k]) ++runs->back()[2];
    else runs->push_back({k, idx[k], 1});
  for (const auto& a : *runs)
    for (const auto& b : *runs) F->block(a[1], b[1], a[2], b[2]) += w * M.block(a[0], b[0], a[2], b[2]);
}

}  // namespace

Eigen::MatrixXd NetworkProblem::information(const NetworkState& x) const {
  StageTimer t("problem: information");
  const ParameterIndex& ix = index_;
  Eigen::MatrixXd F = Eigen::MatrixXd::Zero(ix.dimension(), ix.dimension());
  const bool calib = opt_.calibration != CalibrationLevel::kNone || estimates_chain();
  EdgeLinearization lin;
  std::vector<int> idx;
  std::vector<std::pair<const BlockJacobian*, int>> cols;  // (block, column) per global index
  std::vector<std::array<int, 3>> runs;
  Eigen::MatrixXd J, M;
  for (const Edge& e : G_.edges()) {
    if (!uses(e)) continue;
    linearize_edge(L_, x, e, opt_.model, calib ? EdgeJacobians::kAll : EdgeJacobians::kPoses, &lin);
    idx.clear();
    cols.clear();
    auto add_block = [&](const BlockJacobian& B, int offset) {
      if (offset < 0) return;
      for (int c = 0; c < B.cols(); ++c) {
        idx.push_back(offset + c);
        cols.emplace_back(&B, c);
      }
    };
    auto add_components = [&](const BlockJacobian& B, const std::vector<int>& map) {
      for (int c = 0; c < static_cast<int>(map.size()) && c < B.cols(); ++c)
        if (map[c] >= 0) {
          idx.push_back(map[c]);
          cols.emplace_back(&B, c);
        }
    };
    if (e.source.is_sensor()) add_block(lin.J_src_geom, ix.pose(e.source.sensor()));
    if (e.source.is_head_coil()) add_block(lin.J_src_geom, ix.head(e.source.head_coil()));
    add_block(lin.J_rcv_pose, ix.pose(e.receiver));
    if (calib) {
      if (e.source.is_sensor()) add_components(lin.J_src_calib, ix.calib_components(e.source.sensor()));
      if (e.source.is_head_coil() && ix.head_moment(e.source.head_coil()) >= 0)
        add_block(lin.J_src_calib, ix.head_moment(e.source.head_coil()));
      add_components(lin.J_rcv_calib, ix.calib_components(e.receiver));
      if (ix.chain(0) >= 0) {
        idx.push_back(ix.chain(0));
        cols.emplace_back(&lin.J_chain, 0);
      }
      if (ix.receiver_curvature(e.receiver) >= 0) {
        idx.push_back(ix.receiver_curvature(e.receiver));
        cols.emplace_back(&lin.J_rcv_curvature, 0);
      }
    }
    if (idx.empty()) continue;
    J.resize(e.residuals(), static_cast<int>(idx.size()));
    for (size_t c = 0; c < idx.size(); ++c) J.col(c) = cols[c].first->col(cols[c].second);
    M.resize(J.cols(), J.cols());
    M.noalias() = J.transpose() * J;
    const double w = opt_.loss.robust() ? opt_.loss.weight(lin.residual.squaredNorm(), e.residuals()) : 1.0;
    add_by_runs(idx, M, w, &F, &runs);
  }
  add_prior_information(x, &F);
  return F;
}

// The priors' information: every block's (the table's prior column), and the distances.
void NetworkProblem::add_prior_information(const NetworkState& x, Eigen::MatrixXd* Fp) const {
  Eigen::MatrixXd& F = *Fp;
  F.diagonal() += prior_information();
  for (const DistancePrior& d : opt_.distances) {
    const Vec3d u = (x.pose[d.a.value].position - x.pose[d.b.value].position).normalized() / d.sigma;
    const int oa = index_.pose(d.a), ob = index_.pose(d.b);
    if (oa >= 0) F.block<3, 3>(oa, oa) += u * u.transpose();
    if (ob >= 0) F.block<3, 3>(ob, ob) += u * u.transpose();
    if (oa >= 0 && ob >= 0) {
      F.block<3, 3>(oa, ob) -= u * u.transpose();
      F.block<3, 3>(ob, oa) -= u * u.transpose();
    }
  }
}

Eigen::VectorXd NetworkProblem::prior_information() const {
  Eigen::VectorXd p = Eigen::VectorXd::Zero(index_.dimension());
  for (const ParameterBlock& b : index_.blocks())
    for (size_t k = 0; k < b.components.size(); ++k)
      if (b.components[k] >= 0 && b.prior[k] > 0) p(b.components[k]) = 1.0 / (b.prior[k] * b.prior[k]);
  return p;
}

}  // namespace opmloc
