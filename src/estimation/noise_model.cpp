#include "estimation/noise_model.h"

#include <Eigen/Cholesky>

namespace opmloc {

NoiseModel NoiseModel::from_covariance(const Eigen::MatrixXd& cov, int q,
                                       const std::vector<bool>& used) {
  NoiseModel nm;
  nm.entries_ = q;
  std::vector<int> keep;
  for (int k = 0; k < q; ++k)
    if (used.empty() || used[k]) keep.push_back(k);
  const int r = static_cast<int>(keep.size());
  nm.W_ = SmallMatrix::Zero(r, q);
  nm.col_ = keep;
  nm.unit_ = cov.size() == 0;
  nm.diagonal_ = nm.unit_ || cov.isDiagonal(0.0);
  if (nm.diagonal_) {
    for (int a = 0; a < r; ++a) nm.W_(a, keep[a]) = nm.unit_ ? 1.0 : 1.0 / std::sqrt(cov(keep[a], keep[a]));
    return nm;
  }
  // Marginal covariance of the kept entries, Sigma = L L^T, W = L^-1 (lower triangular).
  SmallMatrix S(r, r);
  for (int a = 0; a < r; ++a)
    for (int b = 0; b < r; ++b) S(a, b) = cov(keep[a], keep[b]);
  const Eigen::LLT<SmallMatrix> llt(S);
  const SmallMatrix Winv = llt.matrixL().solve(SmallMatrix::Identity(r, r));
  for (int a = 0; a < r; ++a)
    for (int b = 0; b < r; ++b) nm.W_(a, keep[b]) = Winv(a, b);
  return nm;
}

}  // namespace opmloc
