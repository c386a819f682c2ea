#include "acquisition/clean.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <mutex>
#include <set>

#include <Eigen/Dense>

#include "io/file_util.h"
#include "io/parallel.h"
#include "math/stage_timer.h"
#include "math/statistics.h"

namespace opmloc {

namespace {

// A channel's fit in a window needs this fraction of a drive column's energy on its
// valid samples (else the drive is not seen there: the emitter's own channels).
constexpr double kMinColumnEnergy = 0.25;
// Relative ridge on the normal equations (a guard against collinear columns).
constexpr double kRidge = 1e-12;

void add_edges(const Drive& d, std::vector<long>* e) {
  e->push_back(d.start);
  e->push_back(d.stop);
  if (!d.code.empty() && d.chip > 0)
    for (long k = d.start + d.chip; k < d.stop; k += d.chip) e->push_back(k);
}

struct Window {
  long a = 0, b = 0;
  int env = 1;                       // amplitude envelope terms per drive (Legendre 0..env-1)
  std::vector<const Drive*> drives;  // active somewhere in [a, b)
  std::vector<long> edges;           // switches of any drive near [a, b)
};

// [a, b) pieces of the emission timeline: cut at every drive start and stop, long ones
// sliced into pieces of at least `slice` (shorter ones would make the drives' envelopes
// overlap in frequency), pieces shorter than min_window merged into an adjacent one.
std::vector<std::pair<long, long>> window_bounds(const RecordingInfo& info, const CleanOptions& o) {
  const long N = info.samples;
  std::set<long> cuts{0, N};
  for (const Span& s : info.schedule)
    for (const Drive& d : s.drives) {
      cuts.insert(std::clamp(d.start, 0L, N));
      cuts.insert(std::clamp(d.stop, 0L, N));
    }
  auto active = [&](long a, long b) {
    for (const Span& s : info.schedule)
      for (const Drive& d : s.drives)
        if (d.start < b && d.stop > a) return true;
    return false;
  };
  const long slice = std::max(1L, std::lround(o.slice * info.sample_rate));
  const long min_w = std::lround(o.min_window * info.sample_rate);
  std::vector<std::pair<long, long>> w;
  for (auto it = cuts.begin(); std::next(it) != cuts.end(); ++it) {
    const long a = *it, b = *std::next(it);
    if (b <= a || !active(a, b)) continue;
    const long k = std::max(1L, (b - a) / slice);  // pieces of [slice, 2 slice)
    for (long i = 0; i < k; ++i) w.emplace_back(a + (b - a) * i / k, a + (b - a) * (i + 1) / k);
  }
  for (size_t i = 0; i < w.size() && w.size() > 1;) {
    if (w[i].second - w[i].first >= min_w) {
      ++i;
      continue;
    }
    if (i > 0 && w[i - 1].second == w[i].first) {
      w[i - 1].second = w[i].second;
      w.erase(w.begin() + static_cast<long>(i));
    } else if (i + 1 < w.size() && w[i].second == w[i + 1].first) {
      w[i + 1].first = w[i].first;
      w.erase(w.begin() + static_cast<long>(i));
    } else {
      ++i;
    }
  }
  return w;
}

std::vector<Window> make_windows(const RecordingInfo& info, const CleanOptions& o, long settle) {
  std::vector<Window> out;
  for (const auto& [a, b] : window_bounds(info, o)) {
    Window w;
    w.a = a;
    w.b = b;
    for (const Span& s : info.schedule)
      for (const Drive& d : s.drives) {
        if (d.start < b && d.stop > a) w.drives.push_back(&d);
        // A drive cut by the window (a long emission in slices): the sources may move,
        // its amplitude is a polynomial envelope over the window.
        if (d.start < b && d.stop > a && (d.start < a || d.stop > b)) w.env = o.envelope_degree + 1;
        if (d.start < b + settle && d.stop > a - settle) add_edges(d, &w.edges);
      }
    out.push_back(std::move(w));
  }
  return out;
}

// The window's shared design: drive columns (I, Q per drive), then the nuisance.
struct Design {
  long a = 0, b = 0;
  int nd = 0, p = 0;
  Eigen::MatrixXd X;       // rows [a, b); excluded rows (settling) are zero
  std::vector<char> keep;  // per row
  long kept = 0;
  Eigen::MatrixXd G, Ginv;
  Eigen::LDLT<Eigen::MatrixXd> ldlt;
  bool ok = false;
};

// Nuisance frequencies of a window: line harmonics clear of the carriers, and multiples
// of 1 / T below the lowest carrier (the slow signals, the brain band).
std::vector<double> nuisance_frequencies(const Window& w, const CleanOptions& o, double line, double fs) {
  const double T = (w.b - w.a) / fs, df = 1.0 / T;
  double fmin = fs / 2;
  for (const Drive* d : w.drives) fmin = std::min(fmin, d->frequency);
  std::vector<double> f;
  auto clear = [&](double v) {
    if (v >= 0.45 * fs) return false;
    for (const Drive* d : w.drives)
      if (std::abs(v - d->frequency) < 1.5 * df) return false;
    for (double u : f)
      if (std::abs(v - u) < df) return false;
    return true;
  };
  for (int h = 1; h <= o.harmonics; ++h)
    if (clear(h * line)) f.push_back(h * line);
  if (o.slow_sinusoids)
    for (int k = 1, n = 0; k * df < fmin - 2 * df && n < o.max_slow_sinusoids; ++k)
      if (clear(k * df)) {
        f.push_back(k * df);
        ++n;
      }
  return f;
}

Design make_design(const Window& w, const RecordingInfo& info, const CleanOptions& o, double line, long settle) {
  Design d;
  d.a = w.a;
  d.b = w.b;
  const long N = w.b - w.a;
  const double fs = info.sample_rate;
  d.keep.assign(N, 1);
  for (long e : w.edges)
    for (long n = std::max(w.a, e); n < std::min(w.b, e + settle); ++n) d.keep[n - w.a] = 0;
  d.kept = std::count(d.keep.begin(), d.keep.end(), 1);
  const std::vector<double> nf = nuisance_frequencies(w, o, line, fs);
  d.nd = static_cast<int>(w.drives.size()) * w.env;  // drive columns (I, Q) pairs
  const int base = 2 * d.nd;
  d.p = base + o.poly_degree + 1 + 2 * static_cast<int>(nf.size());
  if (d.kept <= d.p + 2) return d;
  d.X.setZero(N, d.p);
  for (long i = 0; i < N; ++i) {
    if (!d.keep[i]) continue;
    const double n = static_cast<double>(w.a + i), t = n / fs;
    const double x = N > 1 ? 2.0 * i / (N - 1) - 1.0 : 0.0;
    for (size_t j = 0; j < w.drives.size(); ++j) {
      const double r = drive_value(*w.drives[j], n, fs), q = drive_quadrature(*w.drives[j], n, fs);
      for (int k = 0; k < w.env; ++k) {
        const double e = legendre(k, x);
        d.X(i, 2 * (j * w.env + k)) = r * e;
        d.X(i, 2 * (j * w.env + k) + 1) = q * e;
      }
    }
    for (int k = 0; k <= o.poly_degree; ++k) d.X(i, base + k) = legendre(k, x);
    for (size_t k = 0; k < nf.size(); ++k) {
      d.X(i, base + o.poly_degree + 1 + 2 * k) = std::cos(kTwoPi * nf[k] * t);
      d.X(i, base + o.poly_degree + 2 + 2 * k) = std::sin(kTwoPi * nf[k] * t);
    }
  }
  d.G = d.X.transpose() * d.X;
  d.G.diagonal().array() += kRidge * d.G.diagonal().maxCoeff();
  d.ldlt.compute(d.G);
  if (d.ldlt.info() != Eigen::Success) return d;
  d.Ginv = d.ldlt.solve(Eigen::MatrixXd::Identity(d.p, d.p));
  d.ok = d.Ginv.allFinite();
  return d;
}

// Per channel: runs of flagged samples, the settling after each included.
std::vector<std::vector<std::pair<long, long>>> bad_runs(const RecordingInfo& info, long settle) {
  std::vector<std::vector<std::pair<long, long>>> bad(info.channels.size());
  for (const SampleFlag& f : info.flags) bad[f.channel].emplace_back(f.start, f.stop + settle);
  return bad;
}

struct WindowFit {
  Eigen::MatrixXd coef;   // (2 nd) x C: I of drive j at 2j, Q at 2j + 1
  Eigen::MatrixXd sigma;  // nd x C: std of I and Q of drive j
  std::vector<char> ok;  // per channel
};

using Phases = std::map<std::string, std::map<double, PhaseSums>>;

struct FitContext {
  const RecordingInfo& info;
  const std::vector<double>& y;
  const std::vector<std::vector<std::pair<long, long>>>& bad;
};

// The window's samples (rows [a, b), every channel); excluded samples zeroed and listed
// per channel (non-finite, flagged), the settling rows zeroed.
Eigen::MatrixXd window_samples(const Design& d, const FitContext& cx, std::vector<std::vector<long>>* excl) {
  const int C = static_cast<int>(cx.info.channels.size());
  const long N = d.b - d.a;
  Eigen::MatrixXd Y(N, C);
  excl->assign(C, {});
  for (long i = 0; i < N; ++i) {
    const double* row = &cx.y[static_cast<size_t>(d.a + i) * C];
    for (int c = 0; c < C; ++c) Y(i, c) = d.keep[i] ? row[c] : 0.0;
  }
  for (int c = 0; c < C; ++c) {
    for (const auto& [b0, b1] : cx.bad[c])
      for (long n = std::max(b0, d.a); n < std::min(b1, d.b); ++n) Y(n - d.a, c) = std::nan("");
    for (long i = 0; i < N; ++i)
      if (!std::isfinite(Y(i, c))) {
        Y(i, c) = 0.0;
        if (d.keep[i]) (*excl)[c].push_back(i);
      }
  }
  return Y;
}

// One fit's phase observation of a drive (the response's data), kept per window so that
// the sums are made in window order whatever the number of threads.
struct PhaseObs {
  const std::string* sensor;
  double frequency, I, Q, weight;
};
struct FitCounts {
  long fits = 0, skipped = 0;
};

// Least squares of every channel on the window's design; excluded samples by rank-one
// downdates. The fits' phase observations into `phases`.
WindowFit fit_window(const Design& d, const Window& w, const FitContext& cx, const CleanOptions& o,
                     std::vector<PhaseObs>* phases, FitCounts* rep) {
  const int C = static_cast<int>(cx.info.channels.size());
  WindowFit out;
  out.coef = Eigen::MatrixXd::Zero(2 * d.nd, C);
  out.sigma = Eigen::MatrixXd::Zero(w.drives.size(), C);
  out.ok.assign(C, 0);
  if (!d.ok) {
    rep->skipped += C;
    return out;
  }
  std::vector<std::vector<long>> excl;
  const Eigen::MatrixXd Y = window_samples(d, cx, &excl);
  const Eigen::MatrixXd XtY = d.X.transpose() * Y;
  const Eigen::RowVectorXd yy = Y.colwise().squaredNorm();
  for (int c = 0; c < C; ++c) {
    const long nvalid = d.kept - static_cast<long>(excl[c].size());
    if (nvalid < o.demod.min_valid_fraction * d.kept || nvalid <= d.p + 2) {
      ++rep->skipped;
      continue;
    }
    Eigen::VectorXd beta;
    Eigen::MatrixXd own;
    const Eigen::MatrixXd* cinv = &d.Ginv;
    if (excl[c].empty()) {
      beta = d.ldlt.solve(XtY.col(c));
    } else {
      Eigen::MatrixXd Gc = d.G;
      for (long i : excl[c]) Gc.noalias() -= d.X.row(i).transpose() * d.X.row(i);
      bool seen = true;
      for (int j = 0; j < 2 * d.nd; ++j) seen = seen && Gc(j, j) >= kMinColumnEnergy * d.G(j, j);
      if (!seen) {
        ++rep->skipped;
        continue;
      }
      Eigen::LDLT<Eigen::MatrixXd> part(Gc);
      beta = part.solve(XtY.col(c));
      own = part.solve(Eigen::MatrixXd::Identity(d.p, d.p));
      cinv = &own;
    }
    const double s2 = (yy(c) - beta.dot(XtY.col(c))) / static_cast<double>(nvalid - d.p);
    if (!beta.allFinite() || !std::isfinite(s2)) {
      ++rep->skipped;
      continue;
    }
    out.coef.col(c) = beta.head(2 * d.nd);
    out.ok[c] = 1;
    ++rep->fits;
    const std::string& sensor = cx.info.channels[c].sensor;
    for (size_t j = 0; j < w.drives.size(); ++j) {
      const int i0 = 2 * static_cast<int>(j) * w.env;  // the envelope's mean
      const double v = s2 * 0.5 * ((*cinv)(i0, i0) + (*cinv)(i0 + 1, i0 + 1));
      out.sigma(j, c) = std::sqrt(std::max(0.0, v));
      if (v > 0) phases->push_back({&sensor, w.drives[j]->frequency, beta(i0), beta(i0 + 1), 1.0 / v});
    }
  }
  return out;
}

}  // namespace

std::complex<double> realised_gain(double f, double delay, double nu, double fs) {
  const double w = kTwoPi * f / fs;
  const std::complex<double> z1 = std::polar(1.0, -w);  // z^-1
  std::complex<double> H = 1.0;
  if (nu > 0 && 1.0 / nu < 0.5 * fs) {
    const double k = 1.0 / std::tan(kTwoPi / 2 / nu / fs);
    H = (1.0 + z1) / ((1.0 + k) + (1.0 - k) * z1);
  }
  return H * std::polar(1.0, -kTwoPi * f * delay);
}

namespace {

// One sensor's response as the cleaner realises it.
struct Realised {
  double delay = 0, nu = 0;
  double k = 0;  // bilinear coefficient, 0: flat
};

Realised realised_of(const ResponseEstimate& r, const std::string& sensor, double fs) {
  Realised out;
  const auto it = r.receivers.find(sensor);
  if (it != r.receivers.end()) {
    out.delay = it->second.delay;
    out.nu = it->second.nu;
  } else if (r.estimated) {
    out.delay = r.common_delay;
    std::vector<double> nus;
    for (const auto& [id, rr] : r.receivers) nus.push_back(rr.nu);
    if (!nus.empty()) {
      std::nth_element(nus.begin(), nus.begin() + nus.size() / 2, nus.end());
      out.nu = nus[nus.size() / 2];
    }
  }
  if (!std::isfinite(out.delay) || out.delay < 0) out.delay = 0;
  if (!std::isfinite(out.nu) || out.nu < 0) out.nu = 0;
  if (out.nu > 0 && 1.0 / out.nu < 0.5 * fs) out.k = 1.0 / std::tan(kTwoPi / 2 / out.nu / fs);
  return out;
}

struct Subtraction {
  const RecordingInfo& info;
  const std::vector<Window>& windows;
  const std::vector<WindowFit>& fits;
  const ResponseEstimate& response;
  // Per channel: sorted runs of samples flagged blind or dead, left as they are (as is
  // any non-finite sample).
  std::vector<std::vector<std::pair<long, long>>> untouched;
  double quadrature_sigmas = 0;
};

// The source-side amplitudes (a, b) of every drive of every window for channel c:
// (a - i b) G(f) = I - i Q. The component in quadrature with the response (b) is noise
// when the response is right: it is kept only where it is significant (a response error
// on a strong coupling), which halves the noise the subtraction adds elsewhere.
std::vector<std::vector<std::pair<double, double>>> source_amplitudes(const Subtraction& s, int c, const Realised& R) {
  std::vector<std::vector<std::pair<double, double>>> ab(s.windows.size());
  for (size_t w = 0; w < s.windows.size(); ++w) {
    const auto& drives = s.windows[w].drives;
    const int E = s.windows[w].env;
    ab[w].assign(drives.size() * E, {0.0, 0.0});
    if (!s.fits[w].ok[c]) continue;
    for (size_t j = 0; j < drives.size(); ++j) {
      const std::complex<double> G = realised_gain(drives[j]->frequency, R.delay, R.nu, s.info.sample_rate);
      bool quadrature = false;
      for (int k = 0; k < E; ++k) {
        const size_t i = j * E + k;
        const std::complex<double> z = std::complex<double>(s.fits[w].coef(2 * i, c), -s.fits[w].coef(2 * i + 1, c)) / G;
        if (k == 0) quadrature = std::abs(z.imag()) * std::abs(G) > s.quadrature_sigmas * s.fits[w].sigma(j, c);
        ab[w][i] = {z.real(), quadrature ? -z.imag() : 0.0};
      }
    }
  }
  return ab;
}

// The amplitudes rotated by the delay's phase at each carrier, so that the delayed drive
// is a combination of the carrier at the sample itself: with delta = 2 pi f shift / fs,
// a r(n - shift) + b q(n - shift) = a' r(n) + b' q(n) away from the switches.
void rotate_by_delay(std::vector<std::vector<std::pair<double, double>>>* ab, const std::vector<Window>& W,
                     double shift, double fs) {
  for (size_t w = 0; w < W.size(); ++w)
    for (size_t i = 0; i < W[w].drives.size() * W[w].env; ++i) {
      const double delta = kTwoPi * W[w].drives[i / W[w].env]->frequency * shift / fs;
      auto& [a, b] = (*ab)[w][i];
      const double a2 = a * std::cos(delta) - b * std::sin(delta), b2 = a * std::sin(delta) + b * std::cos(delta);
      a = a2;
      b = b2;
    }
}

double code_at(const Drive& d, double n) {
  if (d.code.empty()) return 1.0;
  const long k = static_cast<long>(std::floor((n - d.start) / d.chip));
  return d.code[std::clamp<long>(k, 0, static_cast<long>(d.code.size()) - 1)];
}

// Per sensor: its channels, its realised response, the emission time it sees.
struct SensorPlan {
  std::vector<int> chans;
  Realised R;
  double shift = 0;  // samples
  long next = 0;     // the next sample to subtract from
  std::vector<std::vector<double>> ab;  // [window]: (a, b) per (drive, envelope term, channel), flat
  double x1[3] = {0, 0, 0}, y1[3] = {0, 0, 0};  // the low-pass's state per channel
  size_t run[3] = {0, 0, 0};                     // the next untouched run per channel
};

struct Removed {
  double sum2 = 0;
  long count = 0;
};

// The carriers (in phase, quadrature; amplitude / nominal current) of a window's drives at
// samples [n0, n1), computed once for every plan of a thread.
struct Carriers {
  long n0 = 0, len = 0;
  std::vector<double> r, q;  // [drive * len + (n - n0)]
};
void window_carriers(const Window& W, long n0, long n1, double fs, Carriers* c) {
  c->n0 = n0;
  c->len = std::max(0L, n1 - n0);
  c->r.resize(W.drives.size() * c->len);
  c->q.resize(W.drives.size() * c->len);
  for (size_t j = 0; j < W.drives.size(); ++j) {
    const Drive& d = *W.drives[j];
    const double scale = d.amplitude / d.nominal_current;
    for (long i = 0; i < c->len; ++i) {
      const double ph = kTwoPi * d.frequency * ((n0 + i) / fs) + d.phase;
      c->r[j * c->len + i] = scale * std::sin(ph);
      c->q[j * c->len + i] = -scale * std::cos(ph);
    }
  }
}

// The drives of window W at one sample as plan P's channels see them before the
// response (u[k]); te = n - shift, the emission time the sensor sees. `all_on`: every
// drive is on over the whole window (no test per drive).
void drives_at(const Window& W, const Carriers& cw, const double* ab, size_t K, long n, double te, bool all_on,
               double* u) {
  const long i = n - cw.n0;
  for (size_t j = 0; j < W.drives.size(); ++j) {
    const Drive& d = *W.drives[j];
    if (!all_on && (te < d.start || te >= d.stop)) continue;
    const double r0 = cw.r[j * cw.len + i], q0 = cw.q[j * cw.len + i];
    const double* a = ab + 2 * K * (j * W.env);
    if (W.env == 1 && d.code.empty()) {
      for (size_t k = 0; k < K; ++k) u[k] += a[2 * k] * r0 + a[2 * k + 1] * q0;
      continue;
    }
    const double code = code_at(d, te);
    const double x = W.env > 1 && W.b - W.a > 1 ? 2.0 * (te - W.a) / (W.b - W.a - 1) - 1.0 : 0.0;
    for (int e = 0; e < W.env; ++e, a += 2 * K) {
      const double env = code * (e == 0 ? 1.0 : legendre(e, x)), r = env * r0, q = env * q0;
      for (size_t k = 0; k < K; ++k) u[k] += a[2 * k] * r + a[2 * k + 1] * q;
    }
  }
}

// Plan P's samples [P->next, hi) in window w: the drives rebuilt (emission times before
// the window: none, only the response's tail), low-passed, subtracted where the sample
// is neither non-finite nor in an untouched run.
void plan_samples(const Subtraction& s, size_t w, const Carriers& cw, long hi, SensorPlan* P, std::vector<double>* y,
                  Removed* out) {
  const Window& W = s.windows[w];
  const size_t C = s.info.channels.size(), K = P->chans.size();  // K: at most 3 (measure axes)
  const double* ab = P->ab[w].data();
  const double kk = P->R.k, inv = 1.0 / (1.0 + kk), c1 = 1.0 - kk;
  const bool all_on = std::all_of(W.drives.begin(), W.drives.end(),
                                  [&](const Drive* d) { return d->start <= W.a && d->stop >= W.b; });
  // The filter state and the sums in locals: stores through P and out would alias y.
  double x1[3] = {P->x1[0], P->x1[1], P->x1[2]}, y1[3] = {P->y1[0], P->y1[1], P->y1[2]};
  double sum2 = 0;
  long count = 0;
  for (long n = P->next; n < hi; ++n) {
    const double te = n - P->shift;
    double u[3] = {0.0, 0.0, 0.0};
    if (te >= W.a && te < W.b) drives_at(W, cw, ab, K, n, te, all_on, u);
    double* row = &(*y)[static_cast<size_t>(n) * C];
    for (size_t k = 0; k < K; ++k) {
      const int c = P->chans[k];
      double v = u[k];
      if (kk > 0) {
        v = (u[k] + x1[k] - c1 * y1[k]) * inv;
        x1[k] = u[k];
        y1[k] = v;
      }
      if (v == 0.0 || !std::isfinite(row[c])) continue;
      const auto& runs = s.untouched[c];
      while (P->run[k] < runs.size() && runs[P->run[k]].second <= n) ++P->run[k];
      if (P->run[k] < runs.size() && runs[P->run[k]].first <= n) continue;
      row[c] -= v;
      sum2 += v * v;
      ++count;
    }
  }
  for (int k = 0; k < 3; ++k) {
    P->x1[k] = x1[k];
    P->y1[k] = y1[k];
  }
  out->sum2 += sum2;
  out->count += count;
  P->next = std::max(P->next, hi);
}

// The plans [p0, p1) over the whole recording, window by window (the window's rows stay
// in cache while every plan of the range goes through them); sensors are disjoint, so
// ranges of plans run on separate threads.
void subtract_plans(const Subtraction& s, SensorPlan* p0, SensorPlan* p1, std::vector<double>* y, Removed* removed) {
  const long N = s.info.samples;
  double smin = 0, smax = 0;
  for (SensorPlan* P = p0; P != p1; ++P) {
    smin = std::min(smin, P->shift);
    smax = std::max(smax, P->shift);
  }
  Carriers cw;
  for (size_t w = 0; w < s.windows.size(); ++w) {
    const Window& W = s.windows[w];
    const long n0 = std::clamp<long>(static_cast<long>(std::floor(W.a + smin)) - 1, 0, N);
    const long n1 = std::clamp<long>(static_cast<long>(std::ceil(W.b + smax)) + 1, n0, N);
    window_carriers(W, n0, n1, s.info.sample_rate, &cw);
    for (SensorPlan* P = p0; P != p1; ++P) {
      const bool last = w + 1 == s.windows.size();
      const long hi = last ? N : std::clamp<long>(static_cast<long>(std::ceil(W.b + P->shift)), 0, N);
      plan_samples(s, w, cw, hi, P, y, &removed[P - p0]);
    }
  }
}

// Every sensor's drives, as rebuilt at the source from the fitted (I, Q) and its
// amplitudes, delayed and low-passed through its sensor's realised response; sensors
// split in contiguous ranges over the threads. The removed power is summed per sensor,
// then in sensor order (the same whatever the number of threads).
void subtract_all(const Subtraction& s, std::vector<SensorPlan>* plans, std::vector<double>* y, double* removed2,
                  long* count, int jobs) {
  const size_t T = std::max<size_t>(1, std::min<size_t>(static_cast<size_t>(resolve_jobs(jobs)), plans->size()));
  std::vector<Removed> per(plans->size());
  parallel_for(T, static_cast<int>(T), [&](size_t t) {
    const size_t a = plans->size() * t / T, b = plans->size() * (t + 1) / T;
    subtract_plans(s, plans->data() + a, plans->data() + b, y, per.data() + a);
  });
  for (const Removed& r : per) {
    *removed2 += r.sum2;
    *count += r.count;
  }
}

SensorPlan sensor_plan(const Subtraction& s, const std::string& id, const std::vector<int>& chans) {
  if (chans.size() > 3) throw InputError("channels: sensor " + id + " has more than 3 channels");
  const double fs = s.info.sample_rate;
  SensorPlan P;
  P.chans = chans;
  P.R = realised_of(s.response, id, fs);
  P.shift = P.R.delay * fs;
  const size_t K = chans.size();
  P.ab.resize(s.windows.size());
  for (size_t w = 0; w < s.windows.size(); ++w) P.ab[w].assign(2 * K * s.windows[w].drives.size() * s.windows[w].env, 0.0);
  for (size_t k = 0; k < K; ++k) {
    auto ab = source_amplitudes(s, chans[k], P.R);
    rotate_by_delay(&ab, s.windows, P.shift, fs);
    for (size_t w = 0; w < s.windows.size(); ++w)
      for (size_t i = 0; i < ab[w].size(); ++i) {
        P.ab[w][2 * (K * i + k)] = ab[w][i].first;
        P.ab[w][2 * (K * i + k) + 1] = ab[w][i].second;
      }
  }
  return P;
}

// One plan per sensor, in the map's order, built on every core.
std::vector<SensorPlan> sensor_plans(const Subtraction& s, const std::map<std::string, std::vector<int>>& by_sensor,
                                     int jobs) {
  std::vector<const std::pair<const std::string, std::vector<int>>*> items;
  for (const auto& e : by_sensor) items.push_back(&e);
  std::vector<SensorPlan> plans(items.size());
  parallel_for(items.size(), jobs, [&](size_t i) { plans[i] = sensor_plan(s, items[i]->first, items[i]->second); });
  return plans;
}

}  // namespace

void CleanOptions::validate() const {
  demod.validate();
  if (poly_degree < 0 || poly_degree > 12) throw InputError("poly_degree: expected 0 to 12");
  if (harmonics < 0 || harmonics > 40) throw InputError("harmonics: expected 0 to 40");
  if (!(line_frequency >= 0) || line_frequency > 1e4) throw InputError("line_frequency: expected 0 (automatic) to 10000 Hz");
  if (max_slow_sinusoids < 0 || max_slow_sinusoids > 200) throw InputError("max_slow_sinusoids: expected 0 to 200");
  if (envelope_degree < 0 || envelope_degree > 6) throw InputError("envelope_degree: expected 0 to 6");
  if (!(slice > 0) || slice > 3600) throw InputError("slice: expected (0, 3600] s");
  if (!(min_window >= 0) || min_window > 10) throw InputError("min_window: expected 0 to 10 s");
  if (!(quadrature_sigmas >= 0) || quadrature_sigmas > 100) throw InputError("quadrature_sigmas: expected 0 to 100");
  if (!(annotate_settle_s >= 0) || annotate_settle_s > 10) throw InputError("annotate_settle_s: expected 0 to 10 s");
}

namespace {

std::map<std::string, std::vector<int>> channels_by_sensor(const RecordingInfo& info) {
  std::map<std::string, std::vector<int>> m;
  for (size_t c = 0; c < info.channels.size(); ++c) m[info.channels[c].sensor].push_back(static_cast<int>(c));
  return m;
}

// Runs of flagged samples of one kind set per channel, merged across gaps shorter than `gap`.
std::vector<std::pair<long, long>> merged_runs(const RecordingInfo& info, int c, long gap) {
  std::vector<std::pair<long, long>> r;
  for (const SampleFlag& f : info.flags)
    if (f.channel == c && (f.kind == SampleFlagKind::kNonlinear || f.kind == SampleFlagKind::kSaturated)) r.emplace_back(f.start, f.stop);
  std::sort(r.begin(), r.end());
  std::vector<std::pair<long, long>> out;
  for (const auto& x : r) {
    if (!out.empty() && x.first <= out.back().second + gap) out.back().second = std::max(out.back().second, x.second);
    else out.push_back(x);
  }
  return out;
}

// The emitters' own channels over their spans; channels beyond the linear range outside
// them; channels a window could not fit.
std::vector<CleanAnnotation> make_annotations(const RecordingInfo& info, const std::vector<Window>& windows,
                                              const std::vector<WindowFit>& fits, long settle) {
  const auto by_sensor = channels_by_sensor(info);
  const long N = info.samples;
  std::vector<CleanAnnotation> out;
  std::vector<std::vector<std::pair<long, long>>> own(info.channels.size());
  for (const Span& s : info.schedule) {
    const auto it = by_sensor.find(s.source);
    if (it == by_sensor.end()) continue;
    const long a = std::clamp(s.start, 0L, N), b = std::clamp(s.stop + settle, 0L, N);
    out.push_back({a, b, "BAD_opmloc_emitter", it->second});
    for (int c : it->second) own[c].emplace_back(a, b);
  }
  auto inside_own = [&](int c, long a, long b) {
    for (const auto& [oa, ob] : own[c])
      if (a >= oa && b <= ob) return true;
    return false;
  };
  for (size_t c = 0; c < info.channels.size(); ++c)
    for (const auto& [a, b] : merged_runs(info, static_cast<int>(c), std::lround(0.05 * info.sample_rate)))
      if (!inside_own(static_cast<int>(c), a, b)) out.push_back({a, std::min(N, b), "BAD_opmloc_nonlinear", {static_cast<int>(c)}});
  for (size_t w = 0; w < windows.size(); ++w) {
    CleanAnnotation an{windows[w].a, std::min(N, windows[w].b + settle), "BAD_opmloc_unfitted", {}};
    for (size_t c = 0; c < info.channels.size(); ++c)
      if (!fits[w].ok[c] && !inside_own(static_cast<int>(c), windows[w].a, windows[w].b))
        an.channels.push_back(static_cast<int>(c));
    if (!an.channels.empty()) out.push_back(std::move(an));
  }
  std::sort(out.begin(), out.end(), [](const CleanAnnotation& x, const CleanAnnotation& y) { return x.start < y.start; });
  return out;
}

// Samples left as they are: flagged blind or dead, or not finite.
std::vector<std::vector<std::pair<long, long>>> untouched_runs(const RecordingInfo& info) {
  std::vector<std::vector<std::pair<long, long>>> runs(info.channels.size());
  for (const SampleFlag& f : info.flags)
    if (f.kind == SampleFlagKind::kBlind || f.kind == SampleFlagKind::kDead) runs[f.channel].emplace_back(f.start, f.stop);
  for (auto& r : runs) r = merged_intervals(std::move(r));
  return runs;
}

// The fits of every window (and the response's phase data), windows on both cores.
std::vector<WindowFit> fit_windows(const RecordingInfo& info, const std::vector<double>& y, const std::vector<Window>& W,
                                   const CleanOptions& o, long settle, Phases* phases, CleanReport* rep) {
  const double line = o.line_frequency > 0 ? o.line_frequency : info.line_frequency > 0 ? info.line_frequency : 50.0;
  const auto bad = bad_runs(info, settle);
  const FitContext cx{info, y, bad};
  std::vector<WindowFit> fits(W.size());
  std::vector<std::vector<PhaseObs>> obs(W.size());
  std::vector<FitCounts> counts(W.size());
  std::mutex progress_mutex;
  size_t done = 0;
  parallel_for(W.size(), o.demod.jobs, [&](size_t w) {
    const Design d = make_design(W[w], info, o, line, settle);
    fits[w] = fit_window(d, W[w], cx, o, &obs[w], &counts[w]);
    if (!o.progress) return;
    std::lock_guard<std::mutex> lock(progress_mutex);
    o.progress(0.1 + 0.6 * static_cast<double>(++done) / static_cast<double>(W.size()));
  });
  for (size_t w = 0; w < W.size(); ++w) {
    for (const PhaseObs& p : obs[w]) (*phases)[*p.sensor][p.frequency].add(p.I, p.Q, p.weight);
    rep->channel_fits += counts[w].fits;
    rep->channel_fits_skipped += counts[w].skipped;
  }
  return fits;
}

// Drive amplitudes standing above the noise (|I + jQ| > 5 sigma), of all the fitted
// ones: where a schedule matches its recording, its near receivers read the drives at
// hundreds of sigma; where it does not (another program, another time 0), nearly none do.
std::pair<long, long> significant_fits(const std::vector<WindowFit>& fits) {
  long above = 0, all = 0;
  for (const WindowFit& f : fits)
    for (int c = 0; c < static_cast<int>(f.ok.size()); ++c) {
      if (!f.ok[c]) continue;
      for (int j = 0; j < f.sigma.rows(); ++j) {
        const double s = std::max(f.sigma(j, c), 1e-300);
        above += std::hypot(f.coef(2 * j, c), f.coef(2 * j + 1, c)) > 5 * s;
        ++all;
      }
    }
  return {above, all};
}

// A schedule that does not match its recording, from the response's phases
// (schedule_mismatch) or from the amplitudes: nearly none above the noise.
std::string mismatch_warning(const ResponseEstimate& resp, long above, long all) {
  std::string why = schedule_mismatch(resp);
  if (why.empty() && all > 0 && above < 0.05 * static_cast<double>(all))
    why = strformat("only %ld of %ld drive amplitudes stand above 5 sigma", above, all);
  return why.empty() ? why : schedule_mismatch_warning(why);
}

}  // namespace

CleanReport clean_recording(const RecordingInfo& info, std::vector<double>* samples, const CleanOptions& o) {
  o.validate();
  const auto t0 = std::chrono::steady_clock::now();
  if (samples->size() != static_cast<size_t>(info.samples) * info.channels.size())
    throw InputError("samples: expected " + std::to_string(info.samples) + " x " + std::to_string(info.channels.size()) +
                     " values");
  StageTimer total("clean: total");
  CleanReport rep;
  if (o.progress) o.progress(0.0);
  StageTimer t_ctor("clean: demodulator set-up");
  Demodulator demod(info, *samples, o.demod);
  t_ctor.stop();
  DemodReport dr;
  {
    StageTimer t("clean: response probe (demodulator)");
    demod.identify(&dr);
  }
  const long settle = demod.settle_samples();
  const std::vector<Window> windows = make_windows(info, o, settle);
  Phases phases;
  const std::vector<WindowFit> fits = [&] {
    StageTimer t("clean: window fits");
    return fit_windows(info, *samples, windows, o, settle, &phases, &rep);
  }();
  // The demodulator's identification pass (demodulate's own, on its probe slices) is the
  // response; the window fits' phases only where it found none. The fits' phases are
  // biased on short spans (0.1 s: carriers a fraction of a bin from the line harmonics and
  // the drift terms), where they gave a delay of -0.13 to -0.27 ms and low-passes on receivers that
  // have none, and so a warning that the schedule did not match a recording it did.
  ResponseEstimate resp = o.demod.no_response ? ResponseEstimate{} : demod.response();
  if (!resp.estimated && !o.demod.no_response) resp = estimate_response(phases, o.demod.delay_prior, info.sample_rate);
  StageTimer t_mask("clean: untouched runs");
  Subtraction sub{info, windows, fits, resp, untouched_runs(info), o.quadrature_sigmas};
  t_mask.stop();
  double removed2 = 0;
  long count = 0;
  if (o.progress) o.progress(0.7);
  if (!windows.empty()) {
    StageTimer t_plans("clean: sensor plans");
    std::vector<SensorPlan> plans = sensor_plans(sub, channels_by_sensor(info), o.demod.jobs);
    t_plans.stop();
    StageTimer t("clean: subtraction");
    subtract_all(sub, &plans, samples, &removed2, &count, o.demod.jobs);
  }
  const double settle_annot = o.annotate_settle_s > 0 ? o.annotate_settle_s : resp.settle_time(o.demod.settle_time_constants);
  const long settle_a = std::max(settle, static_cast<long>(std::ceil(settle_annot * info.sample_rate)) + 1);
  rep.annotations = make_annotations(info, windows, fits, settle_a);
  rep.windows = static_cast<int>(windows.size());
  rep.settle_s = settle / info.sample_rate;
  rep.removed_rms = count > 0 ? std::sqrt(removed2 / count) : 0.0;
  rep.response = resp.summary;
  rep.warnings = resp.warnings;
  const auto [above, all] = significant_fits(fits);
  rep.significant_fits = above;
  rep.drive_fits = all;
  if (const std::string w = mismatch_warning(resp, above, all); !w.empty()) rep.warnings.insert(rep.warnings.begin(), w);
  rep.response_estimate = std::move(resp);
  if (o.progress) o.progress(1.0);
  rep.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return rep;
}

}  // namespace opmloc
