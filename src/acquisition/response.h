// opmloc/acquisition/response.h — what the acquisition chain does to a drive between the
// coil and the recorded sample, and how it is identified from the recording itself.
//
// Model: each receiver r sees a drive at frequency f through a first-order low-pass of
// cut-off fc_r and a delay tau_r = tau_c + delta_r (tau_c common to the chain):
//   H_r(f) = exp(-i 2 pi f tau_r) / (1 + i f / fc_r),
//   lag    theta_r(f) = 2 pi f tau_r + atan(f / fc_r),   |H_r(f)| = (1 + (f / fc_r)^2)^-1/2.
// A demodulated drive is the complex amplitude Z = I + i Q (I in phase with the drive, Q
// 90 degrees behind) = c |H_r(f)| exp(i theta_r(f)), c the real coupling. The phase of Z
// is known up to pi (c has either sign): per receiver and frequency the doubled-angle
// mean of the Z's is the maximum-likelihood phase, with precision sum |Z|^2 / sigma^2.
// The parameters (tau_c; per receiver nu_r = 1 / fc_r >= 0 and delta_r with a prior of
// std delay_prior) are the weighted least-squares fit of those phases (a grid over tau_c,
// then Levenberg–Marquardt); the curvature of the phase over frequency is what separates
// a low-pass from a delay, so receivers need drives on several frequencies spread over
// the band. One frequency: the phase is taken as a delay (amplitudes uncorrected) and the
// estimate says so. A receiver whose phases do not fit (chi^2 beyond its 99.9 % quantile)
// is flagged.
//
// The correction of one coupling entry: c = Re(Z exp(-i theta)) / |H|, its variance from
// the regression's covariance of (I, Q) plus c^2 var(ln |H|) from the fit's uncertainty.
#pragma once

#include <map>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "io/coupling_set.h"

namespace opmloc {

/// Phase data of one receiver at one frequency (the sufficient statistics).
struct PhaseSums {
  double sxx = 0, sxy = 0, power = 0;  ///< sum w (I^2 - Q^2), sum w 2 I Q, sum w (I^2 + Q^2)
  int count = 0;
  void add(double I, double Q, double w) {
    sxx += w * (I * I - Q * Q);
    sxy += w * 2 * I * Q;
    power += w * (I * I + Q * Q);
    ++count;
  }
};

struct ReceiverResponse {
  double delay = 0, delay_std = 0;  ///< s, tau_c + delta_r
  double nu = 0, nu_std = 0;        ///< s, 1 / fc (0: flat)
  /// s: where no low-pass was detected (nu = 0) on several frequencies, the largest 1 / fc
  /// the phases still allow (their profile chi^2 within the detection threshold); 0 else.
  double nu_bound = 0;
  double chi2 = 0;
  int frequencies = 0;              ///< distinct drive frequencies seen
  bool fits = true;                 ///< phases consistent with the model
  std::string identified = "none";  ///< "bandwidth+delay", "delay (one frequency)", "none"
  double lag(double f) const;       ///< rad
  double gain(double f) const;      ///< |H(f)|
  /// Std of the gain's curvature (Hz^-2): the gain at f is uncertain by f^2 times it, the
  /// same error at every coupling the receiver saw (nu sigma_nu, the first order of
  /// ln |H| in nu), included in the couplings' variances. The joint solver estimates it
  /// (network_problem.h).
  double gain_curvature_std() const { return nu * nu_std; }
  /// Without a detected low-pass (Hz^-2): nu_bound^2 / 2, the gain curvature -f^2 nu^2 / 2
  /// of the strongest low-pass the phases do not exclude. A low-pass near the top of the
  /// band has the phase of a delay but not its gain: the joint solver estimates each such
  /// receiver's curvature under this prior std. Not in the couplings' variances (a common
  /// error of the receiver, not noise of each coupling); 0 with a detected low-pass.
  double gain_curvature_bound() const { return 0.5 * nu_bound * nu_bound; }
  double log_gain_var(double f) const;  ///< var(ln |H(f)|) = (f^2 gain_curvature_std)^2
};

struct ResponseEstimate {
  bool estimated = false;
  double common_delay = 0, common_delay_std = 0;  ///< s
  std::map<std::string, ReceiverResponse> receivers;  ///< by receiver (sensor) id
  std::string summary = "not estimated";
  std::vector<std::string> warnings;
  /// What the couplings hold of each receiver (their "receivers" key).
  std::map<std::string, ReceiverEstimate> estimates() const;
  /// The longest settling after a switch of the drives: the largest delay plus
  /// `time_constants` time constants of the slowest low-pass (s).
  double settle_time(double time_constants) const;
};

/// Fits the model to the phase sums: per receiver id, per frequency (Hz). The delays'
/// standard deviations include how a digital realisation of the low-pass (bilinear, at
/// `sample_rate`) departs from the analog model: pi fc / (6 fs^2) of apparent delay.
ResponseEstimate estimate_response(const std::map<std::string, std::map<double, PhaseSums>>& data,
                                   double delay_prior, double sample_rate);

/// Why the schedule does not seem to be the one that played, from the phases of the
/// receivers it was estimated from (empty: nothing says so). Another program or another
/// time 0 leaves the schedule's carriers only leakage of the real drives: then most
/// receivers' phases fit no low-pass plus delay, or fit one with a median delay no
/// acquisition chain has (beyond kImplausibleDelay: time 0 off by about that much).
std::string schedule_mismatch(const ResponseEstimate& response);
inline constexpr double kImplausibleDelay = 10e-3;  ///< s: OPM chains delay by 0.5-3 ms
/// The warning for a mismatch `why` (schedule_mismatch or the caller's own reason).
std::string schedule_mismatch_warning(const std::string& why);

}  // namespace opmloc
