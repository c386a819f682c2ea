// opmloc/diagnosis/options.h — the thresholds of the fault tests (diagnosis/*.h).
//
// Every test is a hypothesis test with a stated false-alarm probability per sensor and
// per acquisition on clean data, `false_alarm` (default 1e-5: with five test families,
// a 48-sensor helmet raises a false alarm in about one acquisition in 400). Faults of
// the kind the tests look for (a swapped cable, a reversed coil, a dead channel, a
// millimetre slip) give statistics thousands of times beyond these thresholds, so the
// detection rate does not depend on the exact level. Where noise alone cannot decide
// (a model error of real hardware also inflates chi^2), a physical threshold is added.
#pragma once

#include "io/option_checks.h"

namespace opmloc {

struct DiagnosisOptions {
  double false_alarm = 1e-5;  ///< per sensor, per test family, per acquisition
  /// dead_axis / dead_coil: the channel must be expected to carry at least this many
  /// times its noise energy (nominal geometry) for its silence to be evidence.
  double min_expected_snr2 = 100.0;
  /// coil_polarity / axis_polarity: a source (receiver) is suspect when the median over
  /// its pairs of chi^2/dof of the pair fits exceeds this (clean: ~0.8).
  double suspect_pair_chi2 = 5.0;
  int pairs_per_sensor = 12;  ///< nearest pairs fitted per sensor for the polarity tests
  /// coil_polarity / axis_polarity with calibration: a channel turned (or its scale
  /// negated) beyond this many prior stds, and within it of the reversed wiring, is a
  /// reversal the calibration absorbed (diagnosis/absorbed_polarity.h).
  double absorbed_sigmas = 5.0;
  /// swapped: a sensor is taken for another one's only if it sits at least this far from
  /// its own nominal place (m; the helmet's flex is a few mm).
  double min_swap_distance = 8e-3;
  /// moved: its emission and reception poses must also differ by this much (m).
  double min_move_distance = 0.15e-3;
  /// moved / outlier: a fault is one sensor (coupling) against the others. When more
  /// than this fraction of the sensors (couplings) fail a test at once, the model misfits
  /// the whole array (calibration: see summary.model_mismatch) and none is blamed; a
  /// moved sensor's statistic must also exceed relative_factor x the sensors' median.
  double systematic_fraction = 0.1;
  double relative_factor = 10.0;
  bool change_points = true;  ///< moved: also split at every change point of the acquisition order
  /// moved: a significant split is refitted without the coupling contributing most to it
  /// and the smaller statistic kept (one bad coupling is not a move).
  bool robust_split = true;
  /// moved: the two poses must explain the sensor's data: the chi2 they leave beyond its
  /// dof at most this many times the likelihood ratio. Measured: 3 mm moves on calibrated
  /// 16-48 sensor helmets leave 0.8-3.2 x; sensors with several outlier couplings
  /// (2 % of them bad) 26-2200 x.
  double max_unexplained = 8.0;
  int max_moved = 4;    ///< at most this many sensors flagged moved (one re-solve each)
  int max_outlier_rounds = 1;
  /// Throws InputError "field: expected ..." for a value outside its meaning.
  void validate() const {
    check_range(false_alarm, 0.0, 0.5, "false_alarm", LowBound::kOpen);
    check_range(min_expected_snr2, 0.0, 1e12, "min_expected_snr2");
    check_range(suspect_pair_chi2, 0.0, 1e6, "suspect_pair_chi2", LowBound::kOpen);
    check_count(pairs_per_sensor, 1, 100000, "pairs_per_sensor");
    check_range(absorbed_sigmas, 0.0, 1e3, "absorbed_sigmas", LowBound::kOpen);
    check_range(min_swap_distance, 0.0, 1.0, "min_swap_distance");
    check_range(min_move_distance, 0.0, 1.0, "min_move_distance");
    check_range(systematic_fraction, 0.0, 1.0, "systematic_fraction", LowBound::kOpen);
    check_range(relative_factor, 1.0, 1e6, "relative_factor");
    check_count(max_moved, 0, 100000, "max_moved");
    check_count(max_outlier_rounds, 0, 1000, "max_outlier_rounds");
    check_range(max_unexplained, 0.0, 1e9, "max_unexplained", LowBound::kOpen);
  }
};

}  // namespace opmloc
