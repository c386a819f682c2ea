// opmloc/math/statistics.h — the distributions the tests of consistency use: the
// chi-square survival function and quantile, and the normal quantile.
//
// chi2_sf(x, k) = Q(k/2, x/2), the regularized upper incomplete gamma function, by its
// series (x < a + 1) or its continued fraction (Lentz), to ~1e-14 relative;
// chi2_quantile(p, k) inverts it by Newton steps from the Wilson–Hilferty start, accurate
// to 1e-10 relative for p up to 1 - 1e-15. Tested against tabulated values.
#pragma once

#include <cstdint>
#include <vector>

namespace opmloc {

/// P(X > x) for X ~ chi^2(k).
double chi2_sf(double x, double k);
/// x such that P(X <= x) = p for X ~ chi^2(k); +inf for p >= 1.
double chi2_quantile(double p, int k);
/// Standard normal quantile (Acklam's rational approximation, relative error < 1.2e-9).
double normal_quantile(double p);
/// The distribution of Q = sum_i w_i z_i^2 (z_i independent N(0, 1), w_i >= 0), a
/// weighted sum of chi^2(1): e.g. one acquisition's squared RMS error, whose weights are
/// the eigenvalues of the error covariance over the number of sensors. The 32 largest
/// weights are drawn exactly, the rest as one scaled chi^2 of the same mean and variance
/// (Satterthwaite; exact for equal weights); the quantiles and the CDF come from `draws`
/// seeded draws, so they are deterministic and good to ~1 / sqrt(draws) in probability
/// (std::normal_distribution's draws differ between standard libraries: other platforms
/// give other, equally good, figures). A non-finite weight makes every answer NaN.
class WeightedChiSquare {
 public:
  explicit WeightedChiSquare(std::vector<double> weights, int draws = 100000, std::uint64_t seed = 1);
  double mean() const { return mean_; }     ///< sum_i w_i (exact)
  double quantile(double p) const;          ///< p in [0, 1]
  double cdf(double q) const;               ///< P(Q <= q)

 private:
  std::vector<double> draws_;  // ascending
  double mean_ = 0;
};

/// Legendre polynomial P_k(x) (three-term recurrence), x in [-1, 1]: the demodulator's
/// and the cleaner's slow nuisance terms.
double legendre(int k, double x);

}  // namespace opmloc
