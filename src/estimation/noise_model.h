// opmloc/estimation/noise_model.h — the noise of one measured coupling as the estimators
// use it: a square-root information matrix W (W^T W = Sigma^-1) that whitens the residual
// of the entries that are used.
//
// W comes from a Cholesky factor of Sigma (Sigma = L L^T, W = L^-1, lower triangular),
// never from an explicit inverse; a diagonal Sigma gives a diagonal W. Entries can be
// masked (a dead measure axis or an undriven coil): they are marginalised out, i.e. the
// whitener acts on the remaining entries only, and the residual has fewer rows.
// Without a covariance every entry has unit weight (the solvers then scale by chi^2).
#pragma once

#include <vector>

#include <Eigen/Core>

namespace opmloc {

/// Up to 9 entries (3 x 3 couplings).
using SmallMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, 9, 9>;
using SmallVector = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, 9, 1>;

class NoiseModel {
 public:
  NoiseModel() = default;
  /// From a covariance of the q entries (empty: unit weights). `used` (empty: all)
  /// selects the entries that enter the residual.
  static NoiseModel from_covariance(const Eigen::MatrixXd& covariance, int entries,
                                    const std::vector<bool>& used = {});

  int entries() const { return entries_; }       ///< q: entries of the coupling
  int residuals() const { return static_cast<int>(W_.rows()); }  ///< whitened rows
  bool diagonal() const { return diagonal_; }
  bool unit_weights() const { return unit_; }
  /// W (residuals x entries): the whitened residual is W (h - c).
  const SmallMatrix& whitener() const { return W_; }

  /// r = W e for an entry vector e (entries()).
  template <class Vec, class Out>
  void whiten(const Vec& e, Out* r) const {
    const int R = residuals();
    if (diagonal_) {
      for (int a = 0; a < R; ++a) (*r)(a) = W_(a, col_[a]) * e(col_[a]);
      return;
    }
    for (int a = 0; a < R; ++a) {
      double s = 0.0;
      for (int b = 0; b < entries_; ++b) s += W_(a, b) * e(b);
      (*r)(a) = s;
    }
  }

 private:
  int entries_ = 0;
  bool diagonal_ = true, unit_ = true;
  SmallMatrix W_;
  std::vector<int> col_;  // diagonal: the entry of each residual row
};

}  // namespace opmloc
