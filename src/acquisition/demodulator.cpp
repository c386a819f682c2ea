#include "acquisition/demodulator.h"
#include "acquisition/demodulator_design.h"
#include "acquisition/noise_shape.h"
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
}  // namespace opmloc
