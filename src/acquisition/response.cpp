#include "acquisition/response.h"
#include "physics/scalar.h"
#include "io/file_util.h"

#include <ceres/ceres.h>

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <set>

#include "math/statistics.h"

namespace opmloc {

namespace {

constexpr double kHalfTurn = kPi;
constexpr double kMinPhasePrecision = 100.0;  // phase std below 0.1 rad to count a frequency
constexpr double kMaxDelay = 0.02;            // s, the search range of the common delay
constexpr double kDelayStep = 2.5e-5;         // s, the fine grid step of the common delay
// chi^2 improvement that detects a low-pass (3 sigma; with nu >= 0 the null gives no
// improvement half the time, so a flat receiver is given a low-pass 0.13 % of the time).
// The costs are not symmetric: a low-pass invented on a flat receiver has a high cut-off
// and its uncertainty goes into the gain curvature the joint solve estimates; a low-pass
// missed near the top of the band biases that receiver's gains by 1 - |H| (10 % at f = fc / 2),
// which short programs (`opmloc plan`: one pair per carrier, 0.2 s windows) showed at 4 sigma.
constexpr double kLowpassDetection = 9.0;

// Angle difference modulo pi, into (-pi/2, pi/2] (the sign of a coupling is free).
template <class T>
T wrap_half(const T& d) {
  using std::floor;
  return d - T(kHalfTurn) * floor(d / kHalfTurn + 0.5);
}

struct Obs {
  int receiver;
  double f, phase, precision;
};

struct PhaseCost {
  double f, phase, sqrt_p;
  template <class T>
  bool operator()(const T* tau_c, const T* nu, const T* delta, T* r) const {
    using std::atan;
    const T lag = T(kTwoPi * f) * (tau_c[0] + delta[0]) + atan(T(f) * nu[0]);
    r[0] = T(sqrt_p) * wrap_half(lag - T(phase));
    return true;
  }
};

struct PriorCost {
  double inv_sigma;
  template <class T>
  bool operator()(const T* delta, T* r) const {
    r[0] = T(inv_sigma) * delta[0];
    return true;
  }
};

// The grid of cut-offs of the start (0: flat).
const double kFcGrid[] = {0,   2000, 1000, 700, 500, 400, 300, 250, 200, 170, 150, 130,
                          115, 100,  90,   80,  70,  60,  50,  40,  30,  25,  20};
constexpr int kFcCount = sizeof(kFcGrid) / sizeof(kFcGrid[0]);

// Per receiver, the best cut-off for a given common delay; `lp[k][o]` caches the low-pass
// phase atan(f nu_k) of observation o (it does not depend on the delay).
double best_nu(const std::vector<const Obs*>& obs, const std::vector<std::vector<double>>& lp, double tau,
               double* nu_out) {
  double bv = 1e300;
  for (int k = 0; k < kFcCount; ++k) {
    double s = 0;
    for (size_t o = 0; o < obs.size(); ++o) {
      const double d = wrap_half(kTwoPi * obs[o]->f * tau + lp[k][o] - obs[o]->phase);
      s += obs[o]->precision * d * d;
    }
    if (s < bv) {
      bv = s;
      *nu_out = kFcGrid[k] > 0 ? 1.0 / kFcGrid[k] : 0.0;
    }
  }
  return bv;
}

// Start: the profile over the common delay (every receiver's best cut-off at each grid
// delay), coarse then fine. At zero cut-off the delay and the low-pass are collinear (to
// first order both are a phase linear in f), so the start must come from the profile.
void initial_guess(const std::vector<Obs>& obs, int R, double* tau, std::vector<double>* nu) {
  std::vector<std::vector<const Obs*>> per(R);
  for (const Obs& o : obs) per[o.receiver].push_back(&o);
  std::vector<std::vector<std::vector<double>>> lp(R);
  for (int r = 0; r < R; ++r) {
    lp[r].assign(kFcCount, std::vector<double>(per[r].size()));
    for (int k = 0; k < kFcCount; ++k)
      for (size_t o = 0; o < per[r].size(); ++o)
        lp[r][k][o] = kFcGrid[k] > 0 ? std::atan(per[r][o]->f / kFcGrid[k]) : 0.0;
  }
  std::vector<double> n(R, 0.0);
  auto profile = [&](double t) {
    double s = 0;
    for (int r = 0; r < R; ++r) s += best_nu(per[r], lp[r], t, &n[r]);
    return s;
  };
  double best = 1e300, best_t = 0;
  for (double t = 0; t <= kMaxDelay; t += 10 * kDelayStep) {
    const double v = profile(t);
    if (v < best) {
      best = v;
      best_t = t;
    }
  }
  const double lo = std::max(0.0, best_t - 10 * kDelayStep), hi = best_t + 10 * kDelayStep;
  for (double t = lo; t <= hi; t += kDelayStep) {
    const double v = profile(t);
    if (v < best) {
      best = v;
      best_t = t;
    }
  }
  profile(best_t);
  *tau = best_t;
  *nu = n;
}

// Levenberg–Marquardt on every phase: tau_c, nu_r >= 0 (held at 0 where !lowpass[r]),
// delta_r under its prior.
void fit_phases(const std::vector<Obs>& obs, double delay_prior, bool one_frequency, const std::vector<bool>& lowpass,
                double* tau, std::vector<double>* nu, std::vector<double>* delta) {
  const int R = static_cast<int>(nu->size());
  ceres::Problem problem;
  problem.AddParameterBlock(tau, 1);
  for (int r = 0; r < R; ++r) {
    if (!lowpass[r]) (*nu)[r] = 0.0;
    problem.AddParameterBlock(&(*nu)[r], 1);
    problem.AddParameterBlock(&(*delta)[r], 1);
    problem.SetParameterLowerBound(&(*nu)[r], 0, 0.0);
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<PriorCost, 1, 1>(new PriorCost{1.0 / delay_prior}), nullptr,
                             &(*delta)[r]);
  }
  for (const Obs& o : obs)
    problem.AddResidualBlock(
        new ceres::AutoDiffCostFunction<PhaseCost, 1, 1, 1, 1>(new PhaseCost{o.f, o.phase, std::sqrt(o.precision)}),
        nullptr, tau, &(*nu)[o.receiver], &(*delta)[o.receiver]);
  for (int r = 0; r < R; ++r)
    if (!lowpass[r]) problem.SetParameterBlockConstant(&(*nu)[r]);
  if (one_frequency) problem.SetParameterBlockConstant(tau);  // the delay is per receiver then
  ceres::Solver::Options so;
  so.logging_type = ceres::SILENT;
  so.max_num_iterations = 200;
  so.function_tolerance = 1e-12;
  so.parameter_tolerance = 1e-12;
  so.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;  // an arrow: tau_c and per-receiver blocks
  ceres::Solver::Summary sum;
  ceres::Solve(so, &problem, &sum);
}

double receiver_chi2(const std::vector<Obs>& obs, int r, double tau, double nu, double delta, double delay_prior) {
  double chi = delta * delta / (delay_prior * delay_prior);
  for (const Obs& o : obs) {
    if (o.receiver != r) continue;
    const double d = wrap_half(kTwoPi * o.f * (tau + delta) + std::atan(o.f * nu) - o.phase);
    chi += o.precision * d * d;
  }
  return chi;
}

// chi^2 of one receiver with the low-pass held at nu and its delay re-fitted (tau_c
// held): the linear weighted least squares of delta under its prior.
double chi2_at_nu(const std::vector<Obs>& obs, int r, double tau, double nu, double delay_prior) {
  double a = 1.0 / (delay_prior * delay_prior), b = 0;
  for (const Obs& o : obs) {
    if (o.receiver != r) continue;
    const double d = wrap_half(kTwoPi * o.f * tau + std::atan(o.f * nu) - o.phase);
    a += o.precision * (kTwoPi * o.f) * (kTwoPi * o.f);
    b -= o.precision * (kTwoPi * o.f) * d;
  }
  return receiver_chi2(obs, r, tau, nu, b / a, delay_prior);
}

double chi2_without_lowpass(const std::vector<Obs>& obs, int r, double tau, double delay_prior) {
  return chi2_at_nu(obs, r, tau, 0.0, delay_prior);
}

// For a receiver whose low-pass was not detected: the largest 1 / fc its phases still
// allow, i.e. whose profile chi^2 (delay re-fitted) is within kLowpassDetection of the
// best over a geometric grid of cut-offs from 5 kHz down to kLowestBound Hz (then 1 /
// kLowestBound: nothing excluded). Not detecting a low-pass is not the same as excluding
// one: near the top of the band its phase is almost a delay, yet its gain at the highest
// carrier is 1 - |H| off (10-13 % at 90 Hz for 170-200 Hz cut-offs on 16 sensors, tdm).
double undetected_nu_bound(const std::vector<Obs>& all, int r, double tau, double delay_prior) {
  constexpr double kLowestBound = 10.0, kStep = 0.97;
  std::vector<Obs> obs;  // this receiver's alone: the profile visits ~180 cut-offs
  for (const Obs& o : all)
    if (o.receiver == r) obs.push_back(o);
  std::vector<std::pair<double, double>> profile{{0.0, chi2_at_nu(obs, r, tau, 0.0, delay_prior)}};
  for (double fc = 5000; fc >= kLowestBound; fc *= kStep)
    profile.emplace_back(1.0 / fc, chi2_at_nu(obs, r, tau, 1.0 / fc, delay_prior));
  double best = 1e300;
  for (const auto& [nu, chi] : profile) best = std::min(best, chi);
  double bound = 0;
  for (const auto& [nu, chi] : profile)
    if (chi <= best + kLowpassDetection) bound = nu;
  return bound;
}

// Covariance of (tau_c, nu_r, delta_r) from (J^T J)^-1, held parameters left out.
Eigen::MatrixXd phase_covariance(const std::vector<Obs>& obs, int R, const std::vector<double>& nu, double delay_prior,
                                 bool one_frequency, const std::vector<bool>& lowpass) {
  const int D = 1 + 2 * R;
  Eigen::MatrixXd F = Eigen::MatrixXd::Zero(D, D);
  for (const Obs& o : obs) {
    const int r = o.receiver;
    const double nv = nu[r];
    const double g[3] = {kTwoPi * o.f, o.f / (1 + o.f * o.f * nv * nv), kTwoPi * o.f};
    const int idx[3] = {0, 1 + 2 * r, 2 + 2 * r};
    for (int u = 0; u < 3; ++u)
      for (int v = 0; v < 3; ++v) F(idx[u], idx[v]) += o.precision * g[u] * g[v];
  }
  for (int r = 0; r < R; ++r) F(2 + 2 * r, 2 + 2 * r) += 1.0 / (delay_prior * delay_prior);
  std::vector<int> keep;
  if (!one_frequency) keep.push_back(0);
  for (int r = 0; r < R; ++r) {
    if (lowpass[r]) keep.push_back(1 + 2 * r);
    keep.push_back(2 + 2 * r);
  }
  Eigen::MatrixXd Cov = Eigen::MatrixXd::Zero(D, D);
  const Eigen::MatrixXd Fk = F(keep, keep);
  const Eigen::LDLT<Eigen::MatrixXd> ldlt(Fk);
  if (ldlt.info() == Eigen::Success) {
    const Eigen::MatrixXd inv = ldlt.solve(Eigen::MatrixXd::Identity(keep.size(), keep.size()));
    Cov(keep, keep) = inv;
  }
  return Cov;
}

}  // namespace

double ReceiverResponse::lag(double f) const { return kTwoPi * f * delay + std::atan(f * nu); }
double ReceiverResponse::gain(double f) const { return 1.0 / std::sqrt(1.0 + f * f * nu * nu); }
double ReceiverResponse::log_gain_var(double f) const {
  const double d = f * f * gain_curvature_std();
  return d * d;
}

double ResponseEstimate::settle_time(double time_constants) const {
  double d = 0, nu = 0;
  for (const auto& [id, r] : receivers) {
    d = std::max(d, r.delay + 3 * r.delay_std);
    nu = std::max(nu, r.nu + 3 * r.nu_std);
  }
  return d + time_constants * nu / kTwoPi;  // time constant 1 / (2 pi fc)
}

std::map<std::string, ReceiverEstimate> ResponseEstimate::estimates() const {
  std::map<std::string, ReceiverEstimate> out;
  for (const auto& [id, r] : receivers) {
    ReceiverEstimate& e = out[id];
    e.delay = r.delay;
    e.delay_std = r.delay_std;
    e.frequencies = r.frequencies;
    e.identified = r.identified;
    e.phase_chi2 = r.chi2;
    e.fits = r.fits;
    e.bandwidth = r.nu > 0 ? 1.0 / r.nu : 0.0;  // 0: no low-pass detected
    e.bandwidth_std = r.nu > 0 ? r.nu_std / (r.nu * r.nu) : 0.0;
    e.common_delay = common_delay;
    e.gain_curvature_std = r.gain_curvature_std();
    if (r.nu_bound > 0) {  // no low-pass detected, yet none with a higher cut-off excluded
      e.bandwidth_bound = 1.0 / r.nu_bound;
      e.gain_curvature_bound = r.gain_curvature_bound();
    }
  }
  return out;
}

namespace {

// The phase observations of every receiver strong enough to tell (per receiver: its id
// and number of frequencies).
struct PhaseData {
  std::vector<std::string> ids;
  std::vector<Obs> obs;
  std::vector<int> nfreq;
  std::set<double> all_f;
};

PhaseData phase_data(const std::map<std::string, std::map<double, PhaseSums>>& data) {
  PhaseData d;
  for (const auto& [id, per_f] : data) {
    const int r = static_cast<int>(d.ids.size());
    d.ids.push_back(id);
    int nf = 0;
    for (const auto& [f, s] : per_f) {
      if (s.power < kMinPhasePrecision || !(f > 0)) continue;
      d.obs.push_back({r, f, 0.5 * std::atan2(s.sxy, s.sxx), s.power});
      d.all_f.insert(f);
      ++nf;
    }
    d.nfreq.push_back(nf);
  }
  return d;
}

// One receiver's estimate from the fitted parameters and their covariance C.
ReceiverResponse receiver_response(const PhaseData& d, int r, double tau, const std::vector<double>& nu,
                                   const std::vector<double>& delta, bool lowpass, bool one_frequency,
                                   const Eigen::MatrixXd& C, double delay_prior, double fs) {
  ReceiverResponse rr;
  const int nf = d.nfreq[r];
  // A digital (bilinear) realisation of the low-pass looks like the analog one plus
  // pi fc / (6 fs^2) of delay: part of the delay's uncertainty.
  const double realisation = lowpass && nu[r] > 2.0 / fs ? kHalfTurn / (6.0 * nu[r] * fs * fs) : 0.0;
  rr.delay = tau + delta[r];
  rr.delay_std = std::sqrt(std::max(0.0, C(0, 0) + C(2 + 2 * r, 2 + 2 * r) + 2 * C(0, 2 + 2 * r)) +
                           realisation * realisation);
  rr.nu = lowpass ? nu[r] : 0.0;
  rr.nu_std = lowpass ? std::sqrt(std::max(0.0, C(1 + 2 * r, 1 + 2 * r))) : 0.0;
  rr.frequencies = nf;
  rr.chi2 = receiver_chi2(d.obs, r, tau, rr.nu, delta[r], delay_prior);
  rr.identified = nf == 0                        ? "none"
                  : (one_frequency || nf < 2) ? "delay (one frequency)"
                  : lowpass                   ? "bandwidth+delay"
                                              : "delay (no low-pass detected)";
  const int dof = std::max(1, nf - (lowpass ? 2 : 1));
  rr.fits = nf < 3 || rr.chi2 <= chi2_quantile(0.999, dof);
  return rr;
}

// Receivers whose phases neither show nor exclude a low-pass that would cost more than
// kUndetectedWarning of gain at the highest carrier: said once, with the worst case.
void warn_undetected(const PhaseData& d, ResponseEstimate* out) {
  constexpr double kUndetectedWarning = 0.02;
  const double fmax = d.all_f.empty() ? 0.0 : *d.all_f.rbegin();
  const auto loss_at_bound = [fmax](const ReceiverResponse& rr) {  // 1 - |H(fmax)| of the bounding low-pass
    ReceiverResponse bounding;
    bounding.nu = rr.nu_bound;
    return 1.0 - bounding.gain(fmax);
  };
  int count = 0;
  const ReceiverResponse* worst = nullptr;
  std::string worst_id;
  for (const auto& [id, rr] : out->receivers) {
    if (rr.nu_bound <= 0 || loss_at_bound(rr) < kUndetectedWarning) continue;
    ++count;
    if (!worst || rr.nu_bound > worst->nu_bound) {
      worst = &rr;
      worst_id = id;
    }
  }
  if (count == 0) return;
  const double loss = loss_at_bound(*worst);
  out->warnings.push_back(strformat(
      "%d receiver(s) with no low-pass detected whose phases do not exclude one (%s: cut-offs down to %.0f Hz, up to "
      "%.0f %% of gain at %.0f Hz); each one's gain curvature is left to the joint solve "
      "(receivers.<id>.bandwidth_bound_hz, gain_curvature_bound); drives spread wider over the band would identify them",
      count, worst_id.c_str(), 1.0 / worst->nu_bound, 100 * loss, fmax));
}

void summarise(const PhaseData& d, bool one_frequency, int detected, int bad, ResponseEstimate* out) {
  if (one_frequency) {
    out->summary = strformat("one drive frequency: bandwidth and delay cannot be separated; the phase is "
                             "corrected as a delay (up to %.3g ms), amplitudes are not corrected",
                             1e3 * out->settle_time(0));
    out->warnings.push_back(out->summary);
  } else {
    std::vector<double> stds;
    for (const auto& [id, rr] : out->receivers) stds.push_back(rr.delay_std);
    std::nth_element(stds.begin(), stds.begin() + stds.size() / 2, stds.end());
    const double delay_ms = std::abs(out->common_delay) < 5e-7 ? 0.0 : 1e3 * out->common_delay;  // never "-0.000"
    out->summary = strformat("delay %.3f ms (median std per receiver %.2g ms), low-pass detected on %d of %zu "
                             "receivers, %zu drive frequencies",
                             delay_ms, 1e3 * stds[stds.size() / 2], detected, d.ids.size(), d.all_f.size());
  }
  warn_undetected(d, out);
  if (bad > 0) {
    std::string names;
    int listed = 0;
    for (const auto& [id, rr] : out->receivers)
      if (!rr.fits && listed++ < 8) names += (names.empty() ? "" : ", ") + id + strformat(" (chi2 %.3g)", rr.chi2);
    out->warnings.push_back(strformat("%d receiver(s) whose phases do not fit a low-pass plus delay: %s%s "
                                      "(receivers.<id>.fits false in the couplings)",
                                      bad, names.c_str(), bad > 8 ? ", ..." : ""));
  }
}

}  // namespace

ResponseEstimate estimate_response(const std::map<std::string, std::map<double, PhaseSums>>& data,
                                   double delay_prior, double fs) {
  ResponseEstimate out;
  const PhaseData d = phase_data(data);
  const int R = static_cast<int>(d.ids.size());
  if (d.obs.empty()) {
    out.summary = "not identifiable (no drive strong enough)";
    return out;
  }
  const bool one_frequency = d.all_f.size() < 2;
  double tau = 0;
  std::vector<double> nu, delta(R, 0.0);
  initial_guess(d.obs, R, &tau, &nu);
  std::vector<bool> lowpass(R, !one_frequency);
  for (int r = 0; r < R; ++r)
    if (d.nfreq[r] < 2) lowpass[r] = false;
  const std::vector<bool> tested = lowpass;
  fit_phases(d.obs, delay_prior, one_frequency, lowpass, &tau, &nu, &delta);
  // A low-pass is kept where it is detected: the chi^2 without it (delay re-fitted) must be
  // worse by kLowpassDetection; otherwise the receiver is taken as flat (at zero cut-off the
  // low-pass is indistinguishable from a delay, and its amplitude effect is second order).
  bool changed = false;
  for (int r = 0; r < R; ++r) {
    if (!lowpass[r]) continue;
    const double with = receiver_chi2(d.obs, r, tau, nu[r], delta[r], delay_prior);
    if (chi2_without_lowpass(d.obs, r, tau, delay_prior) - with < kLowpassDetection) {
      lowpass[r] = false;
      changed = true;
    }
  }
  if (changed) fit_phases(d.obs, delay_prior, one_frequency, lowpass, &tau, &nu, &delta);
  const Eigen::MatrixXd C = phase_covariance(d.obs, R, nu, delay_prior, one_frequency, lowpass);
  out.estimated = true;
  out.common_delay = tau;
  out.common_delay_std = std::sqrt(std::max(0.0, C(0, 0)));
  int bad = 0, detected = 0;
  for (int r = 0; r < R; ++r) {
    ReceiverResponse rr = receiver_response(d, r, tau, nu, delta, lowpass[r], one_frequency, C, delay_prior, fs);
    if (tested[r] && !lowpass[r]) rr.nu_bound = undetected_nu_bound(d.obs, r, tau, delay_prior);
    detected += lowpass[r];
    bad += !rr.fits;
    out.receivers[d.ids[r]] = rr;
  }
  summarise(d, one_frequency, detected, bad, &out);
  return out;
}

std::string schedule_mismatch(const ResponseEstimate& resp) {
  int misfit = 0, seen = 0;
  std::vector<double> delays;
  for (const auto& [id, r] : resp.receivers) {
    if (r.frequencies < 2) continue;
    ++seen;
    misfit += !r.fits;
    delays.push_back(std::abs(r.delay));
  }
  if (seen < 4) return {};
  if (2 * misfit > seen) return strformat("the phases of %d of %d receivers fit no low-pass plus delay", misfit, seen);
  std::nth_element(delays.begin(), delays.begin() + delays.size() / 2, delays.end());
  const double median = delays[delays.size() / 2];
  if (median > kImplausibleDelay)
    return strformat("the receivers' phases say a delay of %.1f ms, where acquisition chains delay by a few ms: time 0 "
                     "is off by about that much",
                     median * 1e3);
  return {};
}

std::string schedule_mismatch_warning(const std::string& why) {
  return "the schedule does not seem to match this recording (" + why +
         "): what was fitted is not the drives; check that this is the program that played and that time 0 (trigger "
         "or t0) is right";
}

}  // namespace opmloc
