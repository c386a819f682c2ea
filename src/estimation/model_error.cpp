#include "estimation/model_error.h"

#include <algorithm>
#include <cmath>

#include "math/dense.h"
#include "math/statistics.h"

namespace opmloc {

Consistency test_consistency(const NetworkProblem& P, const NetworkState& x, int dof, int max_worst) {
  Consistency c;
  c.dof = dof;
  c.testable = !P.graph().unit_weights() && dof > 0;
  const Layout& L = P.layout();
  std::vector<double> chi(L.num_sensors(), 0.0);
  std::vector<int> cnt(L.num_sensors(), 0);
  EdgeLinearization lin;
  for (const Edge& e : P.graph().edges()) {
    if (!P.uses(e)) continue;
    linearize_edge(L, x, e, P.options().model, EdgeJacobians::kNone, &lin);
    const double r2 = P.options().loss.chi2(lin.residual.squaredNorm(), e.residuals());  // w s: chi2()
    c.chi2 += r2;
    chi[e.receiver.value] += r2;
    cnt[e.receiver.value] += e.residuals();
    if (e.source.is_sensor()) {
      chi[e.source.index] += r2;
      cnt[e.source.index] += e.residuals();
    }
  }
  if (!c.testable) return c;
  c.quantile = chi2_quantile(kMismatchProbability, dof);
  c.mismatch = c.chi2 > c.quantile;
  std::vector<std::pair<SensorIndex, double>> all;
  for (int i = 0; i < L.num_sensors(); ++i)
    if (cnt[i] > 0) all.emplace_back(SensorIndex(i), chi[i] / cnt[i]);
  std::sort(all.begin(), all.end(), [](const auto& a, const auto& b) { return a.second > b.second; });
  for (int k = 0; k < std::min<int>(max_worst, static_cast<int>(all.size())); ++k) c.worst.push_back(all[k]);
  return c;
}

Eigen::MatrixXd calibration_error_covariance(const NetworkProblem& P, const NetworkState& x,
                                             const Eigen::MatrixXd& S_xx) {
  const int D = P.index().dimension();
  ProblemOptions po = P.options();
  po.calibration = CalibrationLevel::kFull;
  const NetworkProblem Pc(P.layout(), P.graph(), po);
  const ParameterIndex& ic = Pc.index();
  // Map the uncalibrated components into the calibrated index (poses and head coils).
  std::vector<int> x_idx(D, -1);
  const Layout& L = P.layout();
  for (int i = 0; i < L.num_sensors(); ++i) {
    const int a = P.index().pose(SensorIndex(i)), b = ic.pose(SensorIndex(i));
    if (a >= 0 && b >= 0)
      for (int k = 0; k < 6; ++k) x_idx[a + k] = b + k;
  }
  for (int h = 0; h < L.num_head_coils(); ++h) {
    const int a = P.index().head(HeadCoilIndex(h)), b = ic.head(HeadCoilIndex(h));
    if (a >= 0 && b >= 0)
      for (int k = 0; k < 5; ++k) x_idx[a + k] = b + k;
  }
  for (int k = 0; k < P.index().num_chain(); ++k)
    if (P.index().chain(k) >= 0 && ic.chain(k) >= 0) x_idx[P.index().chain(k)] = ic.chain(k);
  for (int i = 0; i < L.num_sensors(); ++i) {
    const int a = P.index().receiver_curvature(SensorIndex(i)), b = ic.receiver_curvature(SensorIndex(i));
    if (a >= 0 && b >= 0) x_idx[a] = b;
  }
  std::vector<int> c_idx;
  std::vector<double> c_var;
  for (int i = 0; i < L.num_sensors(); ++i) {
    const auto& comp = ic.calib_components(SensorIndex(i));
    for (size_t k = 0; k < comp.size(); ++k)
      if (comp[k] >= 0) {
        c_idx.push_back(comp[k]);
        const double s = Pc.prior_sigma(SensorIndex(i), static_cast<int>(k));
        c_var.push_back(s * s);
      }
  }
  if (c_idx.empty() || std::find(x_idx.begin(), x_idx.end(), -1) != x_idx.end())
    return Eigen::MatrixXd::Zero(D, D);
  const Eigen::MatrixXd F = Pc.information(x);
  Eigen::MatrixXd Fxc = F(x_idx, c_idx);  // the prior adds nothing off-diagonal
  // B = S_xx Fxc (D x C, the sensitivity of x to c); B diag(c_var) B^T as G G^T with
  // G = B diag(c_std): two BLAS calls (0.9 s of `localize` on 128 sensors as Eigen products).
  for (size_t k = 0; k < c_var.size(); ++k) Fxc.col(static_cast<Eigen::Index>(k)) *= std::sqrt(c_var[k]);
  return blas_gram(blas_product(S_xx, Fxc));
}

}  // namespace opmloc
