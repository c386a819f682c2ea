// opmloc/acquisition/noise_shape.h — the noise's spectral shape at the carriers, relative
// to a span's broadband residual variance, measured by the demodulator's identification
// pass on sidebands clear of every regressor (acquisition/demodulator.h).
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <map>
#include <vector>

#include <Eigen/Dense>

namespace opmloc {

// Bounds of the noise-shape factor (a guard against a sideband landing on a line).
constexpr double kMinNoiseShape = 0.5, kMaxNoiseShape = 4.0;

// The noise's spectral shape at each carrier: (x_s^T e)^2 summed over sidebands against its
// white-noise expectation s^2 x_s^T (I - H) x_s.
// The noise's spectral shape relative to the residuals' broadband variance s^2, from the
// residual's projections on sidebands clear of every regressor. Per carrier: the ratio of
// its own sidebands' power to its expectation; pooled over every sideband: white plus 1/f,
// alpha + beta / f, fitted to the ratios. A carrier's factor leans on its own ratio as far
// as that is measured (kOwnTerms terms: a ratio of N terms has a relative std of
// sqrt(2 / N)) and on the pooled fit otherwise. Dense carrier grids (`opmloc plan`) leave
// most carriers no clear sideband of their own: with only their own ratio they kept a
// factor of 1, and 1/f noise (2 Hz corner) left chi2/dof at 1.03-1.05.
struct NoiseShape {
  struct Own {
    double proj2 = 0, expect = 0;
    long terms = 0;
  };
  std::map<double, Own> sums;
  // Unweighted least squares of each term's ratio on (1, 1 / f_sideband).
  Eigen::Matrix2d AtA = Eigen::Matrix2d::Zero();
  Eigen::Vector2d Atb = Eigen::Vector2d::Zero();
  Eigen::Vector2d pooled = Eigen::Vector2d(1.0, 0.0);
  double lo_ = HUGE_VAL, hi_ = 0;  // Hz, the probes' range
  // With `record`, the terms are kept in order (a span fitted on another thread) and
  // added later by replay(), in span order: the sums do not depend on the threads.
  bool record = false;
  std::vector<std::array<double, 4>> terms;  // (carrier, sideband, projection^2, expectation)
  void add(double f, double side, double proj2, double expect) {
    if (record) {
      terms.push_back({f, side, proj2, expect});
      return;
    }
    if (f > 0) {  // a carrier's own sideband (0: a probe of the band)
      auto& s = sums[f];
      s.proj2 += proj2;
      s.expect += expect;
      ++s.terms;
    }
    if (!(expect > 0) || !(side > 0)) return;
    lo_ = std::min(lo_, side);
    hi_ = std::max(hi_, side);
    const Eigen::Vector2d a(1.0, 1.0 / side);
    AtA += a * a.transpose();
    Atb += a * (proj2 / expect);
  }
  void replay(const NoiseShape& o) {
    for (const auto& t : o.terms) add(t[0], t[1], t[2], t[3]);
  }
  // The pooled fit: white plus 1/f where the probes spread over 1 / f (their largest 1 / f
  // at least 1.5 x their smallest), white alone otherwise. `lo_`, `hi_`: the probes'
  // frequency range; the model is not extrapolated beyond it (a carrier outside takes the
  // model at the nearest end).
  void finish() {
    constexpr double kMinPooledTerms = 100, kMinSpread = 1.5;
    pooled = Eigen::Vector2d(1.0, 0.0);
    if (AtA(0, 0) < kMinPooledTerms) return;
    if (hi_ >= kMinSpread * lo_)
      pooled = AtA.ldlt().solve(Atb);
    else
      pooled = Eigen::Vector2d(Atb(0) / AtA(0, 0), 0.0);
  }
  double factor(double f) const {
    constexpr double kOwnTerms = 2000;
    const double at = std::clamp(f, lo_, std::max(lo_, hi_));
    const double model = f > 0 && hi_ > 0 ? pooled(0) + pooled(1) / at : 1.0;
    const auto it = sums.find(f);
    const bool has_own = it != sums.end() && it->second.expect > 0;
    const double own = has_own ? it->second.proj2 / it->second.expect : model;
    const double w = has_own ? it->second.terms / (it->second.terms + kOwnTerms) : 0.0;
    return std::clamp(w * own + (1 - w) * model, kMinNoiseShape, kMaxNoiseShape);
  }
};

}  // namespace opmloc
