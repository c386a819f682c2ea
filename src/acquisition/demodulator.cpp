#include "acquisition/demodulator.h"

#include <chrono>
#include <cmath>
#include <map>

#include <Eigen/Dense>

namespace opmloc {

namespace {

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

}  // namespace

double drive_regressor(const Drive& d, long n, double fs) { return drive_value(d, static_cast<double>(n), fs); }

Demodulator::Demodulator(const RecordingInfo& info, const std::vector<double>& samples,
                         const DemodOptions& opt, const Layout* layout)
    : info_(info), y_(samples), opt_(opt) {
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

std::vector<Measurement> Demodulator::interval(long a, long b, const std::vector<size_t>& targets,
                                               DemodReport* rep) const {
  std::vector<Measurement> out;
  const double fs = info_.sample_rate;
  const int C = static_cast<int>(info_.channels.size());
  const long N = b - a;
  if (N <= 0 || targets.empty()) return out;
  // Columns: the target sources' coils, other drives active in [a, b) (nuisance), the
  // drift polynomial and the line harmonics.
  std::vector<int> col0;  // first column of each target
  int cols = 0;
  for (size_t t : targets) {
    col0.push_back(cols);
    int m = 0;
    for (const auto& d : info_.schedule[t].drives) m = std::max(m, d.coil + 1);
    cols += m;
  }
  const int coils_total = cols;
  std::vector<const Drive*> others;
  for (size_t s = 0; s < info_.schedule.size(); ++s) {
    if (std::find(targets.begin(), targets.end(), s) != targets.end()) continue;
    const Span& o = info_.schedule[s];
    if (o.start < b && o.stop > a)
      for (const auto& d : o.drives)
        if (d.start < b && d.stop > a) others.push_back(&d);
  }
  const int base = coils_total + static_cast<int>(others.size());
  const int p = base + (opt_.poly_degree + 1) + 2 * opt_.harmonics;
  if (N <= p + 2) return out;
  // Work buffers reused across calls (the tracker demodulates thousands of windows of
  // the same size: no allocation, no page faults).
  thread_local Eigen::MatrixXd X, Y;
  X.setZero(N, p);
  for (long i = 0; i < N; ++i) {
    const long n = a + i;
    const double t = n / fs;
    for (size_t k = 0; k < targets.size(); ++k)
      for (const auto& d : info_.schedule[targets[k]].drives) X(i, col0[k] + d.coil) += drive_regressor(d, n, fs);
    for (size_t k = 0; k < others.size(); ++k) X(i, coils_total + k) = drive_regressor(*others[k], n, fs);
    const double x = N > 1 ? 2.0 * i / (N - 1) - 1.0 : 0.0;
    for (int k = 0; k <= opt_.poly_degree; ++k) X(i, base + k) = legendre(k, x);
    for (int h = 0; h < opt_.harmonics; ++h) {
      const double ph = 2.0 * 3.14159265358979323846 * line_ * (h + 1) * t;
      X(i, base + opt_.poly_degree + 1 + 2 * h) = std::cos(ph);
      X(i, base + opt_.poly_degree + 2 + 2 * h) = std::sin(ph);
    }
  }
  const Eigen::MatrixXd XtX = X.transpose() * X;
  Eigen::LDLT<Eigen::MatrixXd> full(XtX);
  const Eigen::MatrixXd XtXinv = full.solve(Eigen::MatrixXd::Identity(p, p));

  // Receiver channels of any target, gathered row by row; excluded samples set to 0 so
  // that one product X^T Y serves every channel (X_v^T y_v = X^T y with zeros there).
  std::vector<int> span_ch;
  std::map<int, int> col_of;
  for (size_t t : targets)
    for (const std::string& rid : info_.schedule[t].receivers) {
      auto it = chans_.find(rid);
      if (it == chans_.end()) continue;
      for (int c : it->second)
        if (!col_of.count(c)) {
          col_of[c] = static_cast<int>(span_ch.size());
          span_ch.push_back(c);
        }
    }
  const int K = static_cast<int>(span_ch.size());
  Y.resize(N, K);
  for (long i = 0; i < N; ++i) {
    const double* row = &y_[static_cast<size_t>(a + i) * C];
    for (int k = 0; k < K; ++k) Y(i, k) = row[span_ch[k]];
  }
  std::vector<std::vector<long>> excluded(K);
  for (int k = 0; k < K; ++k) {
    std::vector<char> bad_here;
    for (const auto& [b0, b1] : bad_[span_ch[k]])
      for (long t = std::max(b0, a); t < std::min(b1, b); ++t) {
        if (bad_here.empty()) bad_here.assign(N, 0);
        bad_here[t - a] = 1;
      }
    for (long i = 0; i < N; ++i)
      if (!std::isfinite(Y(i, k)) || (!bad_here.empty() && bad_here[i])) {
        excluded[k].push_back(i);
        Y(i, k) = 0.0;
      }
  }
  const Eigen::MatrixXd XtY = X.transpose() * Y;
  const Eigen::RowVectorXd yy = Y.colwise().squaredNorm();
  struct Fit { Eigen::VectorXd beta; Eigen::MatrixXd cinv; double s2 = 0; bool ok = false; };
  std::vector<Fit> fits(K);
  for (int k = 0; k < K; ++k) {
    const long nvalid = N - static_cast<long>(excluded[k].size());
    if (rep) rep->samples_excluded += N - nvalid;
    Fit& f = fits[k];
    if (nvalid < opt_.min_valid_fraction * N || nvalid <= p + 2) continue;
    if (excluded[k].empty()) {
      f.beta = full.solve(XtY.col(k));
      f.cinv = XtXinv;
    } else {
      Eigen::MatrixXd XtXv = XtX;
      for (long i : excluded[k]) XtXv.noalias() -= X.row(i).transpose() * X.row(i);
      Eigen::LDLT<Eigen::MatrixXd> part(XtXv);
      f.beta = part.solve(XtY.col(k));
      f.cinv = part.solve(Eigen::MatrixXd::Identity(p, p));
    }
    // RSS = y.y - beta.(X^T y) (costs at most ~5 of the 16 digits at these SNRs).
    f.s2 = (yy(k) - f.beta.dot(XtY.col(k))) / static_cast<double>(nvalid - p);
    f.ok = true;
  }

  for (size_t ti = 0; ti < targets.size(); ++ti) {
    const Span& sp = info_.schedule[targets[ti]];
    int coils = 0;
    for (const auto& d : sp.drives) coils = std::max(coils, d.coil + 1);
    for (size_t ri = 0; ri < sp.receivers.size(); ++ri) {
      const std::string& rid = sp.receivers[ri];
      auto it = chans_.find(rid);
      if (it == chans_.end()) continue;
      const std::vector<int>& rc = it->second;
      const int n = static_cast<int>(rc.size());
      Measurement meas;
      meas.source = sp.source;
      meas.receiver = rid;
      if (!span_source_.empty()) {
        meas.source_ref = span_source_[targets[ti]];
        meas.receiver_ref = span_receivers_[targets[ti]][ri];
      }
      meas.coupling.resize(n, coils);
      meas.covariance = Eigen::MatrixXd::Zero(n * coils, n * coils);
      bool ok = true;
      double max_corr = 0;
      for (int ax = 0; ax < n && ok; ++ax) {
        const Fit& f = fits[col_of.at(rc[ax])];
        if (!f.ok) { ok = false; break; }
        for (int j = 0; j < coils; ++j) {
          const int cj = col0[ti] + j;
          meas.coupling(ax, j) = f.beta(cj);
          for (int k = 0; k < coils; ++k) {
            const int ck = col0[ti] + k;
            meas.covariance(ax * coils + j, ax * coils + k) = f.s2 * f.cinv(cj, ck);
            if (j != k)
              max_corr = std::max(max_corr, std::abs(f.cinv(cj, ck)) / std::sqrt(f.cinv(cj, cj) * f.cinv(ck, ck)));
          }
        }
      }
      if (!ok) {
        if (rep) ++rep->pairs_dropped;
        continue;
      }
      meas.diagonal = max_corr < 0.05;
      if (meas.diagonal) meas.covariance = Eigen::MatrixXd(meas.covariance.diagonal().asDiagonal());
      out.push_back(std::move(meas));
      if (rep) ++rep->pairs;
    }
  }
  return out;
}

CouplingSet demodulate(const RecordingInfo& info, const std::vector<double>& y,
                       const DemodOptions& opt, DemodReport* report) {
  const auto t0 = std::chrono::steady_clock::now();
  const Demodulator demod(info, y, opt);
  CouplingSet out;
  DemodReport rep;
  const auto groups = simultaneous_spans(info);
  for (size_t g = 0; g < groups.size(); ++g) {
    if (opt.progress) opt.progress(static_cast<double>(g) / groups.size());
    const Span& s = info.schedule[groups[g].front()];
    for (auto& m : demod.interval(s.start, s.stop, groups[g], &rep)) out.measurements.push_back(std::move(m));
  }
  if (opt.progress) opt.progress(1.0);
  rep.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (report) *report = rep;
  return out;
}

}  // namespace opmloc
