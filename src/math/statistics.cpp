#include "math/statistics.h"

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <random>

namespace opmloc {

namespace {

// Regularized lower and upper incomplete gamma functions P(a, x), Q(a, x).
double gamma_p_series(double a, double x) {
  double sum = 1.0 / a, term = sum;
  for (int n = 1; n < 1000; ++n) {
    term *= x / (a + n);
    sum += term;
    if (std::abs(term) < std::abs(sum) * 1e-16) break;
  }
  return sum * std::exp(-x + a * std::log(x) - std::lgamma(a));
}

double gamma_q_fraction(double a, double x) {
  const double tiny = 1e-300;
  double b = x + 1.0 - a, c = 1.0 / tiny, d = 1.0 / b, h = d;
  for (int i = 1; i < 1000; ++i) {
    const double an = -i * (i - a);
    b += 2.0;
    d = an * d + b;
    if (std::abs(d) < tiny) d = tiny;
    c = b + an / c;
    if (std::abs(c) < tiny) c = tiny;
    d = 1.0 / d;
    const double del = d * c;
    h *= del;
    if (std::abs(del - 1.0) < 1e-16) break;
  }
  return std::exp(-x + a * std::log(x) - std::lgamma(a)) * h;
}

}  // namespace

double chi2_sf(double x, double k) {
  if (!(x > 0)) return 1.0;
  const double a = 0.5 * k, y = 0.5 * x;
  if (y < a + 1.0) return 1.0 - gamma_p_series(a, y);
  return gamma_q_fraction(a, y);
}

double normal_quantile(double p) {
  const double a[] = {-3.969683028665376e+01, 2.209460984245205e+02, -2.759285104469687e+02,
                      1.383577518672690e+02, -3.066479806614716e+01, 2.506628277459239e+00};
  const double b[] = {-5.447609879822406e+01, 1.615858368580409e+02, -1.556989798598866e+02,
                      6.680131188771972e+01, -1.328068155288572e+01};
  const double c[] = {-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e+00,
                      -2.549732539343734e+00, 4.374664141464968e+00, 2.938163982698783e+00};
  const double d[] = {7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e+00,
                      3.754408661907416e+00};
  if (p <= 0) return -std::numeric_limits<double>::infinity();
  if (p >= 1) return std::numeric_limits<double>::infinity();
  if (p < 0.02425) {
    const double q = std::sqrt(-2 * std::log(p));
    return (((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) /
           ((((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1);
  }
  if (p > 0.97575) {
    const double q = std::sqrt(-2 * std::log(1 - p));
    return -(((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) /
           ((((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1);
  }
  const double q = p - 0.5, r = q * q;
  return (((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5]) * q /
         (((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + 1);
}

double chi2_quantile(double p, int k) {
  if (p >= 1.0) return std::numeric_limits<double>::infinity();
  if (!(p > 0.0) || k <= 0) return 0.0;
  // Wilson–Hilferty start, then Newton on log Q (upper tail: p close to 1 stays accurate).
  const double h = 2.0 / (9.0 * k), z = normal_quantile(p);
  double x = k * std::pow(std::max(1e-3, 1 - h + z * std::sqrt(h)), 3);
  const double target = 1.0 - p;  // upper tail
  for (int it = 0; it < 60; ++it) {
    const double q = chi2_sf(x, k);
    // density of chi^2(k) at x
    const double a = 0.5 * k;
    const double f = std::exp((a - 1) * std::log(0.5 * x) - 0.5 * x - std::lgamma(a)) * 0.5;
    if (!(f > 0) || !(q > 0)) break;
    // Newton on log(q): d log q / dx = -f / q.
    double step = (std::log(q) - std::log(target)) * q / f;
    if (x + step <= 0) step = -0.5 * x;
    x += step;
    if (std::abs(step) < 1e-12 * x) break;
  }
  return x;
}

double legendre(int k, double x) {
  double p0 = 1, p1 = x;
  if (k == 0) return p0;
  for (int n = 1; n < k; ++n) {
    const double p2 = ((2 * n + 1) * x * p1 - n * p0) / (n + 1);
    p0 = p1;
    p1 = p2;
  }
  return p1;
}

WeightedChiSquare::WeightedChiSquare(std::vector<double> w, int draws, std::uint64_t seed) {
  for (double x : w)
    if (!std::isfinite(x)) {  // no distribution: every quantile and probability NaN
      draws_.assign(1, std::numeric_limits<double>::quiet_NaN());
      mean_ = std::numeric_limits<double>::quiet_NaN();
      return;
    }
  for (double& x : w) x = std::max(0.0, x);
  std::sort(w.begin(), w.end(), std::greater<double>());
  const size_t exact = std::min<size_t>(32, w.size());
  double tail = 0, tail2 = 0;
  for (size_t i = exact; i < w.size(); ++i) {
    tail += w[i];
    tail2 += w[i] * w[i];
  }
  for (double x : w) mean_ += x;
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> z;
  // Tail: c chi^2(nu), c = sum w^2 / sum w, nu = (sum w)^2 / sum w^2: a Gamma(nu / 2, 2 c).
  std::gamma_distribution<double> rest(tail2 > 0 ? 0.5 * tail * tail / tail2 : 1.0, tail2 > 0 ? 2.0 * tail2 / tail : 1.0);
  draws_.resize(std::max(1, draws));
  for (double& q : draws_) {
    q = tail2 > 0 ? rest(rng) : 0.0;
    for (size_t i = 0; i < exact; ++i) {
      const double v = z(rng);
      q += w[i] * v * v;
    }
  }
  std::sort(draws_.begin(), draws_.end());
}

double WeightedChiSquare::quantile(double p) const {
  const double at = std::clamp(p, 0.0, 1.0) * static_cast<double>(draws_.size() - 1);
  const size_t k = static_cast<size_t>(at);
  if (k + 1 >= draws_.size()) return draws_.back();
  return draws_[k] + (at - static_cast<double>(k)) * (draws_[k + 1] - draws_[k]);
}

double WeightedChiSquare::cdf(double q) const {
  if (std::isnan(draws_.front())) return std::numeric_limits<double>::quiet_NaN();
  return static_cast<double>(std::upper_bound(draws_.begin(), draws_.end(), q) - draws_.begin()) /
         static_cast<double>(draws_.size());
}

}  // namespace opmloc
