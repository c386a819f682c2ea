// opmloc/planning/plan.h — `opmloc plan`: the drive program that meets position and
// sensing-axis targets in the least acquisition time (INTERFACES.md, third release).
//
// What limits the time of a sequential acquisition (one source at a time, 0.5 s each:
// 64 s for 128 sensors) is the protocol, not the noise. A program here is:
//   - a subset of E emitters (farthest-point order over the nominal positions: spread
//     evenly), split into k groups; the groups emit one after the other, and inside a
//     group every emitter emits at once, each of its coils on its own carrier (frequency
//     division across sources). An emitter's own channels are blind while it emits, so
//     k >= 2 and the groups are drawn to keep near emitters apart (greedy colouring);
//     every other sensor receives all the time;
//   - carriers on a grid of spacing 1 / T (T: the fitted window of the group), which
//     makes every carrier orthogonal to every other over the window; the grid spans the
//     usable band [carrier_lo, carrier_hi] without the band of interest (`band_*`) and
//     without the line harmonics (with a guard, wider unshielded); phases of the
//     multi-sine spread (Schroeder) so that the sum at a receiver stays low;
//   - amplitudes scaled down, emitter by emitter, until every receiver channel's predicted
//     sum of the group's fields stays within `headroom` x its linear range (the nominal
//     layout; the headroom covers the flex of a real fitting);
//   - the settling after each switch (`settle`) outside the fitted window.
// The bound of a program is the Cramér–Rao bound (estimation/crb.h, Bayesian with the
// layout's tolerances when calibrating) of the couplings it yields: per entry the
// variance rho^2 (1 + f_c/f) (1 + (f/f_b)^2) / (T a^2), white noise of density rho with a
// 1/f corner f_c, behind a first-order low-pass of cut-off f_b (`bandwidth`, 0: flat), at
// a drive amplitude a relative to the nominal current (the demodulator's own sigma for
// such a fit, s^2 (X^T X)^-1).
//
// The time of a program is, for each group, the settling plus the window its carriers
// need: N_g carriers on a grid of spacing 1/T in a band B take T >= N_g / B. The sum over
// groups, m E / B + k settle, is what the information budget of the issue says: every
// receiver channel resolves ~ 2 B T real amplitudes. The search takes every candidate
// (E, m coils, k groups) in order of time and keeps the first whose bound meets both
// targets (or, with `max_duration`, the best bound within that time), stretching the
// windows when the shortest one is not enough.
//
// Usage:
//   PlanOptions o;  o.calibration = CalibrationLevel::kFull;
//   const PlanResult p = plan_drives(nominal, o);
//   write_schedule("plan.json", p.schedule);   // p.schedule.plan holds the prediction
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "acquisition/schedule.h"
#include "estimation/network_state.h"
#include "io/layout.h"

namespace opmloc {

struct PlanOptions {
  double target_position = 100e-6;   ///< m, RMS position bound to reach
  double target_axis = 1.7453292519943295e-3;  ///< rad (0.1 deg), RMS sensing-axis bound
  CalibrationLevel calibration = CalibrationLevel::kNone;
  double noise_density = 200e-15;    ///< T/sqrt(Hz), white, per axis
  double corner_frequency = 2.0;     ///< Hz, 1/f corner of the noise (0: white)
  std::string ambient = "shielded";  ///< shielded | unshielded | none: the guard at the line harmonics
  double line_frequency = 50;        ///< Hz
  int harmonics = 5;                 ///< line harmonics the demodulator rejects (kept clear)
  double band_lo = 0, band_hi = 0;   ///< Hz: carriers kept out of [lo, hi] (0, 0: none)
  double carrier_lo = 10, carrier_hi = 100;  ///< Hz: the usable carriers
  double bandwidth = 0;              ///< Hz: receivers' assumed first-order cut-off (0: flat)
  double sample_rate = 2000;         ///< Hz
  double max_duration = 0;           ///< s: > 0, the best bound within this time instead
  /// In (0, 1): the position target applies to ONE acquisition's RMS error, met with this
  /// probability (its spread, see PlanCandidate), not to the bound; 0: the bound.
  double confidence = 0;
  double settle = 0.02;              ///< s left out after each switch
  double linear_range = 4e-9;        ///< T, the receivers' linear range
  double headroom = 1.0;             ///< fraction of the linear range the drives may use
  double min_amplitude = 0.1;        ///< drives turned down to this fraction of nominal at most
  double zone_radius = 0.20;         ///< m: receivers demodulated for each emitter
  int max_evaluations = 12;          ///< bounds computed by the search, at most
  std::function<void(const std::string& line)> log;  ///< optional progress, one line per candidate
  /// Throws InputError naming the field for an out-of-range value.
  void validate() const;
};

/// One program the search looked at.
struct PlanCandidate {
  int emitters = 0, coils = 0, groups = 0;
  double duration = 0;          ///< s
  double rms_position = 0;      ///< m (predicted; 0 when not evaluated)
  double rms_sensing_axis = 0;  ///< rad
  /// What ONE acquisition's RMS position error is likely to be: its square is
  /// sum_i lambda_i z_i^2 / N over the eigenvalues of the bound's joint position
  /// covariance (CrbResult::position_modes), so where a few modes dominate (the common
  /// scale when calibrating) it scatters far more than an RMS over N sensors suggests.
  /// Its central 90 % interval (m) and the probability that it meets the target.
  double rms_position_low = 0, rms_position_high = 0;
  double position_target_probability = 0;
  /// m: the figure held against the position target: rms_position, or with a confidence
  /// that one acquisition's quantile.
  double position_figure = 0;
  bool evaluated = false, targets_met = false;
};

struct PlanResult {
  ScheduleFile schedule;             ///< the program; schedule.plan: the prediction (JSON)
  PlanCandidate chosen;
  double carrier_spacing = 0;        ///< Hz, of the longest group
  double min_amplitude = 1;          ///< smallest drive amplitude / nominal current
  double sequential_duration = 0;    ///< s: one source at a time, 0.5 s each (today's default)
  /// m, calibrating: the position bound if the common scale of gains and moments were known
  /// (one exact emitter); the rest of rms_position is that one shared mode. 0: not calibrating.
  double rms_position_scale_known = 0;
  std::vector<PlanCandidate> tried;  ///< in the order evaluated
  std::vector<std::string> warnings;
};

/// The program for a nominal layout (sensors with coils are the possible emitters; every
/// sensor with measure axes receives). Throws InputError for a layout without two
/// emitters or for options out of range.
PlanResult plan_drives(const Layout& nominal, const PlanOptions& options);

}  // namespace opmloc
