#include "acquisition/demodulator.h"
#include "acquisition/channel_health.h"
#include "acquisition/raw_input.h"
#include "acquisition/span_check.h"

#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <map>
#include <set>
#include <thread>

#include <Eigen/Dense>

#include "io/file_util.h"
#include "io/parallel.h"
#include "math/stage_timer.h"
#include "math/statistics.h"

namespace opmloc {

namespace {

constexpr double kTwoPi = 6.283185307179586;
// Sideband offsets (in units of 1 / window) where the noise's spectral shape is measured.
constexpr int kSidebands[4] = {-3, -2, 2, 3};
// Bounds of the noise-shape factor (a guard against a sideband landing on a line).
constexpr double kMinShape = 0.5, kMaxShape = 4.0;
// Correlations below this between the coils of one axis: the covariance is written diagonal.
constexpr double kDiagonalCorrelation = 0.05;
// T: the sigma of an entry with no reading (the couplings format's largest).
constexpr double kNoReadingSigma = 1e-2;

}  // namespace

double drive_regressor(const Drive& d, long n, double fs) { return drive_value(d, static_cast<double>(n), fs); }

void DemodOptions::validate() const {
  if (poly_degree < 0 || poly_degree > 12) throw InputError("poly_degree: expected 0 to 12");
  if (harmonics < 0 || harmonics > 40) throw InputError("harmonics: expected 0 to 40");
  if (!(line_frequency >= 0) || line_frequency > 1e4) throw InputError("line_frequency: expected 0 (automatic) to 10000 Hz");
  if (!(min_valid_fraction > 0) || min_valid_fraction > 1) throw InputError("min_valid_fraction: expected (0, 1]");
  if (!(settle_ms >= 0) || settle_ms > 1000) throw InputError("settle_ms: expected 0 (automatic) to 1000 ms");
  if (!(delay_prior > 0) || delay_prior > 1) throw InputError("delay_prior: expected (0, 1] s");
  if (!(settle_time_constants >= 0) || settle_time_constants > 50) throw InputError("settle_time_constants: expected 0 to 50");
  if (!(probe_settle_ms >= 0) || probe_settle_ms > 1000) throw InputError("probe_settle_ms: expected 0 to 1000 ms");
  if (probe_groups < 1) throw InputError("probe_groups: expected at least 1");
  if (!(max_carrier_inflation >= 1) || !std::isfinite(max_carrier_inflation))
    throw InputError("max_carrier_inflation: expected at least 1");
  if (!(max_carrier_inflation >= 1)) throw InputError("max_carrier_inflation: expected at least 1");
}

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
struct Demodulator::NoiseShape {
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
    return std::clamp(w * own + (1 - w) * model, kMinShape, kMaxShape);
  }
};

struct Demodulator::Design {
  long a = 0, b = 0;
  std::vector<long> rows;       // kept sample indices
  int p = 0;
  std::vector<int> col0, m;     // per target: first column, coils (I at col0 + j, Q at col0 + m + j)
  std::vector<std::vector<double>> freq;  // per target, per coil
  Eigen::MatrixXd X, XtX, XtXinv;
  Eigen::LDLT<Eigen::MatrixXd> ldlt;
  // Sidebands (identification pass): columns, their products with X, expectations.
  Eigen::MatrixXd Xs, XstX;
  Eigen::VectorXd expect;
  std::vector<double> side_target;  // per sideband column: the carrier it measures
  std::vector<double> side_freq;    // per sideband column: its own frequency (Hz)
  std::vector<const Drive*> others;  // drives of other spans active in [a, b): nuisance columns
  int others_col0 = 0, base = 0;     // first column of the others, of the drift polynomial
  bool ok = false;
};

Demodulator::Demodulator(const RecordingInfo& info, const std::vector<double>& samples, const DemodOptions& opt,
                         const Layout* layout)
    : info_(info), y_(samples), opt_(opt), noise_(std::make_unique<NoiseShape>()) {
  opt_.validate();
  if (layout) {
    for (const Span& s : info.schedule) {
      span_source_.push_back(layout->ref(s.source));
      std::vector<SensorIndex> r;
      for (const auto& id : s.receivers) {
        const auto ref = layout->find(id);
        r.push_back(ref && ref->is_sensor() ? ref->sensor() : SensorIndex());
      }
      span_receivers_.push_back(std::move(r));
    }
  }
  line_ = opt.line_frequency > 0 ? opt.line_frequency : info.line_frequency > 0 ? info.line_frequency : 50.0;
  const int C = static_cast<int>(info.channels.size());
  for (int c = 0; c < C; ++c) chans_[info.channels[c].sensor].push_back(c);
  bad_.resize(C);
  for (const auto& f : info.flags) bad_[f.channel].emplace_back(f.start, f.stop);
}

Demodulator::~Demodulator() = default;

void Demodulator::set_response(const ResponseEstimate& r) { response_ = r; }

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

// The least-squares fit of one receiver channel. cinv: the channel's own (X^T X)^-1 when
// samples were excluded, else the design's.
struct Demodulator::ChannelFit {
  Eigen::VectorXd beta;
  Eigen::MatrixXd own;
  const Eigen::MatrixXd* cinv = nullptr;
  double s2 = 0;
  bool ok = false;
};

// Least squares of every receiver channel of the targets; excluded samples (flags, NaN,
// the settling after a flagged run) by rank-one downdates of X^T X.
std::vector<RawCoupling> Demodulator::fit(const Design& d, const std::vector<size_t>& targets, long settle,
                                          DemodReport* rep, NoiseShape* acc) const {
  if (!d.ok) return {};
  std::map<int, int> col_of;
  const std::vector<int> span_ch = target_channels(targets, &col_of);
  const std::vector<ChannelFit> fits = fit_channels(d, span_ch, settle, rep, acc);
  return assemble(d, targets, fits, col_of, rep);
}

// Every receiver channel of the targets, once; col_of: channel -> its column.
std::vector<int> Demodulator::target_channels(const std::vector<size_t>& targets, std::map<int, int>* col_of) const {
  std::vector<int> span_ch;
  for (size_t t : targets)
    for (const std::string& rid : info_.schedule[t].receivers) {
      auto it = chans_.find(rid);
      if (it == chans_.end()) continue;
      for (int c : it->second)
        if (!col_of->count(c)) {
          (*col_of)[c] = static_cast<int>(span_ch.size());
          span_ch.push_back(c);
        }
    }
  return span_ch;
}

// The samples of the channels on the design's rows; excluded ones (non-finite, flagged,
// settling after a flagged run) zeroed and listed per channel.
Demodulator::SampleMatrix Demodulator::channel_samples(const Design& d, const std::vector<int>& span_ch, long settle,
                                                       std::vector<std::vector<long>>* excluded) const {
  const int C = static_cast<int>(info_.channels.size()), K = static_cast<int>(span_ch.size());
  const long N = static_cast<long>(d.rows.size());
  SampleMatrix Y(N, K);  // row-major like the recording: the gather writes contiguously
  std::vector<char> nonfinite(K, 0);
  for (long i = 0; i < N; ++i) {
    const double* row = &y_[static_cast<size_t>(d.rows[i]) * C];
    for (int k = 0; k < K; ++k) {
      const double v = row[span_ch[k]];
      Y(i, k) = v;
      if (!std::isfinite(v)) nonfinite[k] = 1;
    }
  }
  excluded->assign(K, {});
  for (int k = 0; k < K; ++k) {
    if (!nonfinite[k] && bad_[span_ch[k]].empty()) continue;  // nothing to exclude
    std::vector<char> bad_here;
    for (const auto& [b0, b1] : bad_[span_ch[k]]) {
      const long lo = std::max(b0, d.a), hi = std::min(b1 + settle, d.b);
      for (long t = lo; t < hi; ++t) {
        if (bad_here.empty()) bad_here.assign(d.b - d.a, 0);
        bad_here[t - d.a] = 1;
      }
    }
    for (long i = 0; i < N; ++i)
      if (!std::isfinite(Y(i, k)) || (!bad_here.empty() && bad_here[d.rows[i] - d.a])) {
        (*excluded)[k].push_back(i);
        Y(i, k) = 0.0;
      }
  }
  return Y;
}

std::vector<Demodulator::ChannelFit> Demodulator::fit_channels(const Design& d, const std::vector<int>& span_ch,
                                                               long settle, DemodReport* rep, NoiseShape* acc) const {
  const long N = static_cast<long>(d.rows.size());
  const int K = static_cast<int>(span_ch.size());
  std::vector<std::vector<long>> excluded;
  const SampleMatrix Y = channel_samples(d, span_ch, settle, &excluded);
  const Eigen::MatrixXd XtY = d.X.transpose() * Y;
  const Eigen::RowVectorXd yy = Y.colwise().squaredNorm();
  Eigen::MatrixXd XsY;
  if (acc && d.Xs.cols() > 0) XsY = d.Xs.transpose() * Y;
  std::vector<ChannelFit> fits(K);
  for (int k = 0; k < K; ++k) {
    const long nvalid = N - static_cast<long>(excluded[k].size());
    if (rep) rep->samples_excluded += N - nvalid;
    ChannelFit& f = fits[k];
    if (nvalid < opt_.min_valid_fraction * N || nvalid <= d.p + 2) continue;
    if (excluded[k].empty()) {
      f.beta = d.ldlt.solve(XtY.col(k));
      f.cinv = &d.XtXinv;
    } else {
      Eigen::MatrixXd XtXv = d.XtX;
      for (long i : excluded[k]) XtXv.noalias() -= d.X.row(i).transpose() * d.X.row(i);
      Eigen::LDLT<Eigen::MatrixXd> part(XtXv);
      f.beta = part.solve(XtY.col(k));
      f.own = part.solve(Eigen::MatrixXd::Identity(d.p, d.p));
      f.cinv = &f.own;
    }
    // RSS = y.y - beta.(X^T y) (costs at most ~5 of the 16 digits at these SNRs).
    f.s2 = (yy(k) - f.beta.dot(XtY.col(k))) / static_cast<double>(nvalid - d.p);
    f.ok = f.beta.allFinite() && std::isfinite(f.s2) && f.s2 > 0;
    if (acc && f.ok && excluded[k].empty() && XsY.cols() > 0) {
      const Eigen::VectorXd proj = XsY.col(k) - d.XstX * f.beta;
      for (int q = 0; q < proj.size(); ++q)
        acc->add(d.side_target[q], d.side_freq[q], proj(q) * proj(q), f.s2 * d.expect(q));
    }
  }
  return fits;
}

// One raw coupling per (target, receiver) whose every axis was fitted.
std::vector<RawCoupling> Demodulator::assemble(const Design& d, const std::vector<size_t>& targets,
                                               const std::vector<ChannelFit>& fits, const std::map<int, int>& col_of,
                                               DemodReport* rep) const {
  std::vector<RawCoupling> out;
  for (size_t ti = 0; ti < targets.size(); ++ti) {
    const Span& sp = info_.schedule[targets[ti]];
    const int m = d.m[ti];
    std::vector<int> idx;
    for (int j = 0; j < 2 * m; ++j) idx.push_back(d.col0[ti] + j);
    for (size_t ri = 0; ri < sp.receivers.size(); ++ri) {
      auto it = chans_.find(sp.receivers[ri]);
      if (it == chans_.end()) continue;
      const std::vector<int>& rc = it->second;
      RawCoupling r;
      r.span = targets[ti];
      r.source = sp.source;
      r.receiver = sp.receivers[ri];
      if (!span_source_.empty()) {
        r.source_ref = span_source_[targets[ti]];
        r.receiver_ref = span_receivers_[targets[ti]][ri];
      }
      r.n = static_cast<int>(rc.size());
      r.m = m;
      r.frequency = d.freq[ti];
      r.I.resize(r.n, m);
      r.Q.resize(r.n, m);
      for (int ax = 0; ax < r.n; ++ax) {
        const ChannelFit& f = fits[col_of.at(rc[ax])];
        if (!f.ok) {  // this axis only: no reading, the sensor's other axes kept
          r.no_reading.push_back(ax);
          r.I.row(ax).setZero();
          r.Q.row(ax).setZero();
          r.cov.push_back(Eigen::MatrixXd::Identity(2 * m, 2 * m));
          continue;
        }
        for (int j = 0; j < m; ++j) {
          r.I(ax, j) = f.beta(d.col0[ti] + j);
          r.Q(ax, j) = f.beta(d.col0[ti] + m + j);
        }
        r.cov.push_back(f.s2 * (*f.cinv)(idx, idx));
      }
      if (static_cast<int>(r.no_reading.size()) == r.n) {
        if (rep) ++rep->pairs_dropped;
        continue;
      }
      out.push_back(std::move(r));
    }
  }
  return out;
}

std::vector<RawCoupling> Demodulator::raw_interval(long a, long b, const std::vector<size_t>& targets, long settle,
                                                   DemodReport* rep) const {
  if (b - a <= 0 || targets.empty()) return {};
  const Design d = design(a, b, targets, settle, false);
  if (d.ok && rep) rep->carrier_inflation = std::max(rep->carrier_inflation, carrier_inflation(d));
  return fit(d, targets, settle, rep, nullptr);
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

Measurement Demodulator::correct(const RawCoupling& r) const {
  Measurement meas;
  meas.source = r.source;
  meas.receiver = r.receiver;
  meas.source_ref = r.source_ref;
  meas.receiver_ref = r.receiver_ref;
  const int n = r.n, m = r.m;
  meas.coupling.resize(n, m);
  meas.quadrature = r.Q;
  meas.frequency = r.frequency;
  meas.covariance = Eigen::MatrixXd::Zero(n * m, n * m);
  const auto it = response_.receivers.find(r.receiver);
  const bool have = response_.estimated && it != response_.receivers.end() && !opt_.no_response;
  double max_corr = 0;
  for (int ax = 0; ax < n; ++ax) {
    Eigen::MatrixXd L = Eigen::MatrixXd::Zero(2 * m, m);  // c = L^T (I, Q)
    Eigen::VectorXd c(m);
    for (int j = 0; j < m; ++j) {
      const double f = r.frequency[j];
      const double th = have ? it->second.lag(f) : 0.0, g = have ? it->second.gain(f) : 1.0;
      const double shape = std::sqrt(noise_->factor(f));
      L(j, j) = shape * std::cos(th) / g;
      L(m + j, j) = shape * std::sin(th) / g;
      c(j) = (r.I(ax, j) * std::cos(th) + r.Q(ax, j) * std::sin(th)) / g;
      meas.coupling(ax, j) = c(j);
    }
    Eigen::MatrixXd S = L.transpose() * r.cov[ax] * L;
    for (int j = 0; j < m && have; ++j) S(j, j) += c(j) * c(j) * it->second.log_gain_var(r.frequency[j]);
    meas.covariance.block(ax * m, ax * m, m, m) = S;
    for (int j = 0; j < m; ++j)
      for (int k = 0; k < m; ++k)
        if (j != k) max_corr = std::max(max_corr, std::abs(S(j, k)) / std::sqrt(S(j, j) * S(k, k)));
  }
  meas.diagonal = max_corr < kDiagonalCorrelation;
  if (meas.diagonal) meas.covariance = Eigen::MatrixXd(meas.covariance.diagonal().asDiagonal());
  for (int ax : r.no_reading) {  // the couplings format's "no reading": 0, sigma 0.01 T
    meas.coupling.row(ax).setZero();
    meas.quadrature.row(ax).setZero();
    meas.covariance.block(ax * m, 0, m, n * m).setZero();
    meas.covariance.block(0, ax * m, n * m, m).setZero();
    meas.covariance.block(ax * m, ax * m, m, m) = Eigen::MatrixXd::Identity(m, m) * (kNoReadingSigma * kNoReadingSigma);
  }
  return meas;
}

void Demodulator::add_phases(const RawCoupling& r, std::map<std::string, std::map<double, PhaseSums>>* phases) {
  auto& per = (*phases)[r.receiver];
  for (int ax = 0; ax < r.n; ++ax)
    for (int j = 0; j < r.m; ++j) {
      if (std::find(r.no_reading.begin(), r.no_reading.end(), ax) != r.no_reading.end()) break;
      const double v = 0.5 * (r.cov[ax](j, j) + r.cov[ax](r.m + j, r.m + j));
      if (v > 0) per[r.frequency[j]].add(r.I(ax, j), r.Q(ax, j), 1.0 / v);
    }
}

std::vector<Measurement> Demodulator::interval(long a, long b, const std::vector<size_t>& targets, DemodReport* rep,
                                               std::map<std::string, std::map<double, PhaseSums>>* phases) const {
  std::vector<Measurement> out;
  for (const RawCoupling& r : raw_interval(a, b, targets, settle_samples(), rep)) {
    Measurement m = correct(r);
    // A fit that came out non-finite (a degenerate design, e.g. spans that overlap in a
    // way no schedule means) is dropped, never passed on.
    if (!m.coupling.allFinite() || !m.covariance.allFinite() || !m.quadrature.allFinite()) {
      if (rep) ++rep->pairs_dropped;
      continue;
    }
    if (phases) add_phases(r, phases);
    out.push_back(std::move(m));
    if (rep) ++rep->pairs;
  }
  return out;
}

namespace {

// The groups the identification pass fits: every step-th (at most `count`), then each
// group that drives a carrier none of those drives, so that every carrier's noise shape
// and phase is measured. (A plain stride aliases with the protocols' alternation: on 64
// sensors a step of 2 kept only the {18, 42, 78} Hz spans, the other carriers kept a
// shape factor of 1, and 1/f noise then left chi2/dof at 1.024-1.026 instead of 1.01.)
std::vector<size_t> probe_groups(const RecordingInfo& info, const std::vector<std::vector<size_t>>& groups, int count) {
  const size_t step = std::max<size_t>(1, groups.size() / static_cast<size_t>(count));
  std::vector<bool> take(groups.size(), false);
  std::set<double> covered;
  const auto carriers = [&](size_t g) {
    std::set<double> f;
    for (size_t k : groups[g])
      for (const Drive& d : info.schedule[k].drives)
        if (d.frequency > 0) f.insert(d.frequency);
    return f;
  };
  for (size_t g = 0; g < groups.size(); g += step) {
    take[g] = true;
    for (double f : carriers(g)) covered.insert(f);
  }
  for (size_t g = 0; g < groups.size(); ++g) {
    if (take[g]) continue;
    for (double f : carriers(g))
      if (covered.insert(f).second) take[g] = true;
  }
  std::vector<size_t> out;
  for (size_t g = 0; g < groups.size(); ++g)
    if (take[g]) out.push_back(g);
  return out;
}

}  // namespace

void Demodulator::identify(DemodReport* rep) {
  const auto groups = simultaneous_spans(info_);
  const double fs = info_.sample_rate;
  const long settle = std::lround(opt_.probe_settle_ms * 1e-3 * fs);
  // The probe slices (spans, or a few one-second slices of a long emission), fitted on
  // every core; their phases and noise terms are then summed in slice order.
  struct Slice {
    size_t group;
    long a, b;
  };
  std::vector<Slice> slices;
  for (size_t g : probe_groups(info_, groups, opt_.probe_groups)) {
    const Span& s = info_.schedule[groups[g].front()];
    // Long continuous emissions: a few slices of one second.
    const long len = s.stop - s.start, slice = std::lround(fs);
    const long pieces = len > 2 * slice ? std::min<long>(4, len / slice) : 1;
    for (long k = 0; k < pieces; ++k) {
      const long a = pieces == 1 ? s.start : s.start + k * (len / pieces);
      slices.push_back({g, a, pieces == 1 ? s.stop : a + std::lround(fs)});
    }
  }
  std::vector<std::vector<RawCoupling>> raws(slices.size());
  std::vector<NoiseShape> terms(slices.size());
  parallel_for(slices.size(), opt_.jobs, [&](size_t i) {
    const Slice& sl = slices[i];
    terms[i].record = true;
    raws[i] = fit(design(sl.a, sl.b, groups[sl.group], settle, true), groups[sl.group], settle, nullptr, &terms[i]);
  });
  std::map<std::string, std::map<double, PhaseSums>> phases;
  NoiseShape acc;
  for (size_t i = 0; i < slices.size(); ++i) {
    acc.replay(terms[i]);
    for (const RawCoupling& r : raws[i]) add_phases(r, &phases);
  }
  acc.finish();
  *noise_ = acc;
  if (!opt_.no_response) response_ = estimate_response(phases, opt_.delay_prior, info_.sample_rate);
  if (rep) {
    rep->response = response_.summary;
    rep->warnings.insert(rep->warnings.end(), response_.warnings.begin(), response_.warnings.end());
  }
}

namespace {

// Samples of [a, b) not covered by the sorted, disjoint intervals `iv`.
long uncovered(long a, long b, const std::vector<std::pair<long, long>>& iv) {
  long n = b - a;
  for (const auto& [s, e] : iv) n -= std::max(0L, std::min(b, e) - std::max(a, s));
  return n;
}

}  // namespace

void note_driven_exclusions(const RecordingInfo& info, DemodReport* rep) {
  const FlagSummary sum = summarize_flags(info);
  if (sum.driven.empty()) return;
  long n = 0;
  std::string names;
  for (const auto& [c, k] : sum.driven) {
    n += k;
    if (names.size() < 80) names += (names.empty() ? "" : ", ") + info.channels[c].sensor + "/" + std::to_string(info.channels[c].axis);
  }
  rep->warnings.push_back(strformat("%ld samples of %zu channel(s) beyond the linear range while a source drove "
                                    "(expected close to an emitter), left out: %s%s",
                                    n, sum.driven.size(), names.c_str(), names.size() >= 80 ? ", ..." : ""));
}

FlagSummary summarize_flags(const RecordingInfo& info) {
  // Per channel: its blind spans (a source's own channels while it emits: at the rail on
  // real hardware, and never evidence about the channel) and the driven spans.
  std::vector<std::vector<std::pair<long, long>>> blind(info.channels.size());
  std::vector<std::pair<long, long>> driven;
  for (const SampleFlag& f : info.flags)
    if (f.kind == SampleFlagKind::kBlind) blind[f.channel].push_back({f.start, f.stop});
  for (const Span& s : info.schedule) driven.push_back({s.start, s.stop});
  for (auto& b : blind) b = merged_intervals(std::move(b));
  driven = merged_intervals(std::move(driven));
  FlagSummary out;
  for (const SampleFlag& f : info.flags) {
    if (f.kind != SampleFlagKind::kSaturated && f.kind != SampleFlagKind::kNonlinear) continue;
    // Only the samples outside the channel's blind spans count; of those, the ones while
    // another source drives are expected near an emitter (left out, not a fault).
    std::vector<std::pair<long, long>> seen;
    long a = f.start;
    for (const auto& [s, e] : blind[f.channel]) {
      if (e <= a || s >= f.stop) continue;
      if (s > a) seen.push_back({a, s});
      a = std::max(a, e);
    }
    if (a < f.stop) seen.push_back({a, f.stop});
    for (const auto& [s, e] : seen) {
      const long idle = uncovered(s, e, driven);
      out.driven[f.channel] += (e - s) - idle;
      if (idle > 0) out.undriven[{f.channel, to_string(f.kind)}] += idle;
    }
  }
  return out;
}

std::vector<Diagnostic> flag_diagnostics(const RecordingInfo& info) {
  const FlagSummary sum = summarize_flags(info);
  std::vector<Diagnostic> out;
  for (const auto& [key, n] : sum.undriven) {
    const RecChannel& ch = info.channels[key.first];
    const double fraction = static_cast<double>(n) / std::max<long>(1, info.samples);
    Diagnostic d;
    d.kind = fault_kind_from_string(key.second);
    if (d.kind == FaultKind::kOther) d.other_kind = key.second;
    d.sensors = {ch.sensor};
    d.axis = ch.axis;
    d.statistic = static_cast<double>(n);
    d.repaired = true;
    d.evidence = std::to_string(n) + " samples (" + format_number(100 * fraction, "%.2g") + " %) " +
                 (d.kind == FaultKind::kSaturated ? "clipped" : "beyond the linear range") +
                 " while no drive was on, left out of the demodulation";
    out.push_back(std::move(d));
  }
  return out;
}

namespace {

// The health check's options: the linear range from the layout, else the simulation's.
ChannelHealthOptions health_options(const RecordingInfo& info, const Layout* L) {
  ChannelHealthOptions o;
  if (L && !L->sensors().empty() && L->sensors().front().model.linear_range)
    o.linear_range = *L->sensors().front().model.linear_range;
  else if (info.simulation.is_object() && info.simulation.contains("linear_range") &&
           info.simulation["linear_range"].is_number())
    o.linear_range = info.simulation["linear_range"].get<double>();
  else if (L)
    o.linear_range = kDefaultLinearRange;  // what the vendor reader assumed
  return o;
}

// The health check's diagnostics, then the flags' for the channels it did not name.
std::vector<Diagnostic> health_diagnostics(const ChannelHealth& h, const std::vector<Diagnostic>& flags) {
  std::vector<Diagnostic> out = h.diagnostics;
  auto named = [&](const Diagnostic& d) {
    for (const Diagnostic& e : h.diagnostics)
      if (e.sensors == d.sensors && e.axis == d.axis) return true;
    return false;
  };
  for (const Diagnostic& d : flags)
    if (!named(d)) out.push_back(d);
  return out;
}

}  // namespace

namespace {

// Spans too short for their carriers: refused (InputError saying why), or with
// allow_short_spans a warning.
void refuse_short_spans(const std::string& why, const DemodOptions& opt, DemodReport* rep) {
  if (!opt.allow_short_spans)
    throw InputError("spans too short for their carriers (allow_short_spans demodulates them anyway): " + why);
  rep->warnings.push_back("spans too short for their carriers, couplings unreliable: " + why);
}

}  // namespace

CouplingSet demodulate(const RecordingInfo& recorded, const std::vector<double>& y, const DemodOptions& opt,
                       DemodReport* report, const Layout* layout) {
  const auto t0 = std::chrono::steady_clock::now();
  DemodReport rep;
  // Spans holding too little of their carriers give couplings with mm errors whose
  // sigmas do not say so (issue 21): refused, unless asked for (then a warning); once
  // the settling is known, also spans whose carriers the drift terms absorb.
  if (const std::string why = short_drive(recorded); !why.empty()) refuse_short_spans(why, opt, &rep);
  const ChannelHealth health = check_channel_health(recorded, y, layout, health_options(recorded, layout));
  RecordingInfo info = recorded;  // with what the health check left out
  info.flags.insert(info.flags.end(), health.exclude.begin(), health.exclude.end());
  Demodulator demod(info, y, opt);
  {
    StageTimer timer("demod: identification pass");
    demod.identify(&rep);
  }
  StageTimer timer_all("demod: every span");
  const long settle = demod.settle_samples();
  // Every span with the settling of the first response; then the response refitted on
  // every span's phases, and every coupling corrected with it.
  // The spans on every core (each writes its own slot); the phases and the report's
  // counts then summed in span order, as one thread would.
  const auto groups = simultaneous_spans(info);
  std::vector<std::vector<RawCoupling>> per_group(groups.size());
  std::vector<DemodReport> per_rep(groups.size());
  std::atomic<size_t> done{0};
  const auto main_thread = std::this_thread::get_id();
  parallel_for(groups.size(), opt.jobs, [&](size_t g) {
    const Span& s = info.schedule[groups[g].front()];
    per_group[g] = demod.raw_interval(s.start, s.stop, groups[g], settle, &per_rep[g]);
    const size_t n = ++done;
    if (opt.progress && std::this_thread::get_id() == main_thread) opt.progress(static_cast<double>(n) / groups.size());
  });
  std::vector<RawCoupling> raws;
  std::map<std::string, std::map<double, PhaseSums>> phases;
  for (size_t g = 0; g < groups.size(); ++g) {
    rep.pairs_dropped += per_rep[g].pairs_dropped;
    rep.samples_excluded += per_rep[g].samples_excluded;
    rep.carrier_inflation = std::max(rep.carrier_inflation, per_rep[g].carrier_inflation);
    for (RawCoupling& r : per_group[g]) {
      Demodulator::add_phases(r, &phases);
      raws.push_back(std::move(r));
    }
  }
  if (rep.carrier_inflation > opt.max_carrier_inflation)
    refuse_short_spans(strformat("a carrier amplitude's variance is inflated %.3g-fold by the drift polynomial, line "
                                 "terms and other drives of its span (at most %.3g accepted): the spans hold too few "
                                 "carrier cycles once settled (%.1f ms) to tell the carriers from the drift; lengthen "
                                 "the spans (duration_per_source) or raise the carriers",
                                 rep.carrier_inflation, opt.max_carrier_inflation, settle * 1e3 / info.sample_rate),
                       opt, &rep);
  if (!opt.no_response) {
    // The final estimate supersedes the identification pass's: its warnings replace those.
    for (const std::string& w : demod.response().warnings)
      rep.warnings.erase(std::remove(rep.warnings.begin(), rep.warnings.end(), w), rep.warnings.end());
    demod.set_response(estimate_response(phases, opt.delay_prior, info.sample_rate));
    rep.response = demod.response().summary;
    rep.warnings.insert(rep.warnings.end(), demod.response().warnings.begin(), demod.response().warnings.end());
  }
  CouplingSet out;
  out.measurements.resize(raws.size());
  parallel_for(raws.size(), opt.jobs, [&](size_t i) { out.measurements[i] = demod.correct(raws[i]); });
  rep.pairs = static_cast<int>(out.measurements.size());
  rep.settle_s = settle / info.sample_rate;
  if (demod.response().estimated) out.receivers = demod.response().estimates();
  out.diagnostics = health_diagnostics(health, flag_diagnostics(recorded));
  rep.warnings.insert(rep.warnings.end(), health.warnings.begin(), health.warnings.end());
  note_driven_exclusions(recorded, &rep);
  if (opt.progress) opt.progress(1.0);
  rep.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (report) *report = rep;
  return out;
}

}  // namespace opmloc
