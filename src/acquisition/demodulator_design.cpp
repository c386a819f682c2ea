// The demodulator's design of a span: which samples are kept (the settling after every
// switch left out), its columns (the targets' coils, other drives, drift polynomial, line
// harmonics) and the identification pass's sideband and band probes.
#include "acquisition/demodulator_design.h"

#include <algorithm>
#include <cmath>
#include <set>

#include <Eigen/Dense>

#include "acquisition/noise_shape.h"
#include "math/statistics.h"

namespace opmloc {

namespace {

// Sideband offsets (in units of 1 / window) where the noise's spectral shape is measured.
constexpr int kSidebands[4] = {-3, -2, 2, 3};

}  // namespace

long Demodulator::settle_samples() const {
  const double fs = info_.sample_rate;
  double s = 0;
  if (opt_.settle_ms > 0) s = opt_.settle_ms * 1e-3 * fs;
  else if (response_.estimated) s = std::ceil(response_.settle_time(opt_.settle_time_constants) * fs) + 1;
  else if (!opt_.no_response) s = opt_.probe_settle_ms * 1e-3 * fs;
  // Never more than a quarter of the shortest span (a settling that long means the
  // response estimate is wrong, and the span would be lost).
  long shortest = info_.samples;
  for (const Span& sp : info_.schedule) shortest = std::min(shortest, sp.stop - sp.start);
  if (!std::isfinite(s)) s = 0;
  return std::clamp<long>(std::lround(s), 0, shortest / 4);
}

// The columns: target coils (I and Q), other drives active in [a, b) (I and Q), the drift
// polynomial and the line harmonics; the rows: [a, b) without the settling after switches.
Demodulator::Design Demodulator::design(long a, long b, const std::vector<size_t>& targets, long settle,
                                        bool sidebands) const {
  Design d;
  d.a = a;
  d.b = b;
  std::vector<long> edges;
  design_columns(&d, targets, settle, &edges);
  // Rows: without [e, e + settle) for every switch e.
  std::vector<char> keep(b - a, 1);
  for (long e : edges)
    for (long n = std::max(a, e); n < std::min(b, e + settle); ++n) keep[n - a] = 0;
  for (long n = a; n < b; ++n)
    if (keep[n - a]) d.rows.push_back(n);
  if (static_cast<long>(d.rows.size()) <= d.p + 2) return d;
  fill_design(&d, targets);
  d.XtX = d.X.transpose() * d.X;
  d.ldlt.compute(d.XtX);
  if (d.ldlt.info() != Eigen::Success) return d;
  d.XtXinv = d.ldlt.solve(Eigen::MatrixXd::Identity(d.p, d.p));
  d.ok = d.XtXinv.allFinite();
  if (sidebands && d.ok) add_sidebands(&d);
  return d;
}

// Columns of the targets' coils and of the other drives overlapping [a, b); every switch
// of a drive near [a, b) (start, stop, code chips) into `edges`.
void Demodulator::design_columns(Design* d, const std::vector<size_t>& targets, long settle,
                                 std::vector<long>* edges) const {
  auto add_edges = [&](const Drive& dr) {
    edges->push_back(dr.start);
    edges->push_back(dr.stop);
    if (!dr.code.empty() && dr.chip > 0)
      for (long e = dr.start + dr.chip; e < dr.stop; e += dr.chip) edges->push_back(e);
  };
  int cols = 0;
  for (size_t t : targets) {
    int m = 0;
    for (const auto& dr : info_.schedule[t].drives) m = std::max(m, dr.coil + 1);
    std::vector<double> f(m, 0.0);
    for (const auto& dr : info_.schedule[t].drives) {
      f[dr.coil] = dr.frequency;
      add_edges(dr);
    }
    d->col0.push_back(cols);
    d->m.push_back(m);
    d->freq.push_back(f);
    cols += 2 * m;
  }
  for (size_t s = 0; s < info_.schedule.size(); ++s) {
    if (std::find(targets.begin(), targets.end(), s) != targets.end()) continue;
    const Span& o = info_.schedule[s];
    if (!(o.start < d->b + settle && o.stop > d->a - settle)) continue;
    for (const auto& dr : o.drives) {
      if (dr.start < d->b && dr.stop > d->a) d->others.push_back(&dr);
      if (dr.start < d->b + settle && dr.stop > d->a - settle) add_edges(dr);
    }
  }
  d->others_col0 = cols;
  d->base = cols + 2 * static_cast<int>(d->others.size());
  d->p = d->base + (opt_.poly_degree + 1) + 2 * opt_.harmonics;
}

void Demodulator::fill_design(Design* d, const std::vector<size_t>& targets) const {
  const double fs = info_.sample_rate;
  const long N = static_cast<long>(d->rows.size()), a = d->a, b = d->b;
  const int base = d->base, cols = d->others_col0;
  d->X.setZero(N, d->p);
  for (long i = 0; i < N; ++i) {
    const long n = d->rows[i];
    const double t = n / fs;
    for (size_t k = 0; k < targets.size(); ++k)
      for (const auto& dr : info_.schedule[targets[k]].drives) {
        d->X(i, d->col0[k] + dr.coil) += drive_value(dr, static_cast<double>(n), fs);
        d->X(i, d->col0[k] + d->m[k] + dr.coil) += drive_quadrature(dr, static_cast<double>(n), fs);
      }
    for (size_t k = 0; k < d->others.size(); ++k) {
      d->X(i, cols + 2 * k) = drive_value(*d->others[k], static_cast<double>(n), fs);
      d->X(i, cols + 2 * k + 1) = drive_quadrature(*d->others[k], static_cast<double>(n), fs);
    }
    const double x = b - a > 1 ? 2.0 * (n - a) / (b - a - 1) - 1.0 : 0.0;
    for (int k = 0; k <= opt_.poly_degree; ++k) d->X(i, base + k) = legendre(k, x);
    for (int h = 0; h < opt_.harmonics; ++h) {
      const double ph = kTwoPi * line_ * (h + 1) * t;
      d->X(i, base + opt_.poly_degree + 1 + 2 * h) = std::cos(ph);
      d->X(i, base + opt_.poly_degree + 2 + 2 * h) = std::sin(ph);
    }
  }
}

// Sidebands of every target carrier, clear of every regressor frequency: what the
// residual's spectrum is near each carrier (the identification pass's noise shape).
// Probes of the noise's shape for the pooled fit alone (carrier 0): every bin of the
// window from 3 bins up to 1.5 x the highest carrier (at most 0.4 fs) clear of every
// regressor, of every line multiple and of the sidebands already taken. Dense carrier
// grids leave few sidebands of their own (3 frequencies on the demo's plan).
void Demodulator::add_band_probes(Design& d, const std::set<double>& taken, double df, std::vector<double>* sf) const {
  double fmax = 0;
  for (const auto& fv : d.freq)
    for (double f : fv) fmax = std::max(fmax, f);
  const double hi = std::min(1.5 * fmax, 0.4 * info_.sample_rate);
  for (double s = 3 * df; s <= hi; s += df) {
    bool clear = std::abs(s - line_ * std::round(s / line_)) > 1.5 * df;
    for (double t : taken) clear = clear && std::abs(s - t) > 1.5 * df;
    for (double t : *sf) clear = clear && std::abs(s - t) > 0.5 * df;
    if (!clear) continue;
    sf->push_back(s);
    for (int k = 0; k < 2; ++k) {
      d.side_target.push_back(0.0);
      d.side_freq.push_back(s);
    }
  }
}

void Demodulator::add_sidebands(Design* d) const {
  const double fs = info_.sample_rate;
  const long N = static_cast<long>(d->rows.size());
  std::set<double> taken;
  for (const auto& f : d->freq) taken.insert(f.begin(), f.end());
  for (const Drive* o : d->others) taken.insert(o->frequency);
  for (int h = 0; h < opt_.harmonics; ++h) taken.insert(line_ * (h + 1));
  const double df = fs / static_cast<double>(d->b - d->a);
  std::vector<double> sf;
  for (const auto& fv : d->freq)
    for (double f : fv)
      for (int k : kSidebands) {
        const double s = f + k * df;
        bool clear = s > 2 * df;
        for (double t : taken) clear = clear && std::abs(s - t) > 1.5 * df;
        if (!clear) continue;
        sf.push_back(s);
        d->side_target.push_back(f);
        d->side_target.push_back(f);
        d->side_freq.push_back(s);
        d->side_freq.push_back(s);
      }
  add_band_probes(*d, taken, df, &sf);
  d->Xs.resize(N, 2 * sf.size());
  for (long i = 0; i < N; ++i)
    for (size_t k = 0; k < sf.size(); ++k) {
      const double ph = kTwoPi * sf[k] * d->rows[i] / fs;
      d->Xs(i, 2 * k) = std::sin(ph);
      d->Xs(i, 2 * k + 1) = std::cos(ph);
    }
  d->XstX = d->Xs.transpose() * d->X;
  const Eigen::MatrixXd G = d->XstX * d->XtXinv;
  d->expect = d->Xs.colwise().squaredNorm().transpose() - (G.array() * d->XstX.array()).rowwise().sum().matrix();
}

// How much the other columns (drift polynomial, line terms, other drives) cost the
// targets' carrier amplitudes: the largest variance inflation factor of a target column,
// (X^T X)^-1_jj (X^T X)_jj; 1: orthogonal to everything else.
double Demodulator::carrier_inflation(const Design& d) {
  double worst = 1;
  for (int j = 0; j < d.others_col0; ++j)
    if (d.XtX(j, j) > 0) worst = std::max(worst, d.XtXinv(j, j) * d.XtX(j, j));
  return worst;
}

}  // namespace opmloc
