// opmloc/io/run_summary.h — what a run says of itself: the poses file's "summary"
// (INTERFACES.md), typed. No JSON: its form is io/poses_io.h (run_summary_to_json).
//
// Which parts are set: `localize --method patent` sets `patent` (its pairs and chain) and
// `patent_fit` (chi2 of the chained poses); `--method joint` sets `joint`, and `patent` as
// its start (written as "initialisation"); `crb --output` sets `bound`; the demo adds
// `demo`. Keys of a file this version does not know are kept in `other` and written back.
#pragma once

#include <optional>
#include <string>
#include <utility>
#include <vector>

namespace opmloc {

/// The patent method's pair estimates and chain (network/patent_method.h).
struct PatentSummary {
  int pairs_ok = 0, pairs_ambiguous = 0, pairs_underdetermined = 0, pairs_failed = 0;
  int frames_placed = 0, frames_total = 0;
  std::string reference;
  double seconds = 0;
};

/// The joint maximum-likelihood solve (estimation/joint_solver.h).
struct JointSummary {
  std::string termination;  ///< Ceres' termination type and message
  bool usable = false;
  double initial_cost = 0, final_cost = 0;
  double chi2 = 0;          ///< sum of squared whitened residuals (measurements only; loss-weighted)
  double chi2_per_dof = 0;  ///< chi2 / (residuals - free parameters + prior components)
  int dof = 0;
  int iterations = 0;
  int residuals = 0, parameters = 0;
  int closed_loop_passes = 0;
  double seconds = 0;
  std::string gauge;
  bool unit_weights = false;  ///< no sigma given: covariance scaled by chi2_per_dof
  // Consistency (model_error.h): chi2 against its 99.9 % quantile.
  bool model_mismatch = false;
  double chi2_quantile = 0;
  double inflation = 1.0;           ///< factor on the noise covariance
  std::string model_error;          ///< "", "chi2" or "chi2+calibration_tolerances"
  std::vector<std::pair<std::string, double>> worst;  ///< ids, chi2 per residual
  /// RMS position std (m) of the estimate, and of the same problem with the calibration
  /// known (held at its estimate): the price of calibrating.
  double rms_position = 0, rms_position_known_calibration = 0;
};

/// The chi2 test of the patent method's answer against every coupling.
struct FitConsistency {
  double chi2_per_dof = 0;
  bool model_mismatch = false;
  double covariance_inflation = 1;  ///< factor on the covariances (at least 1)
};

/// `opmloc crb --output`: the configuration and its Cramer-Rao bound.
struct BoundSummary {
  double noise_density = 0;  ///< T / sqrt(Hz)
  double window = 0;         ///< s
  double max_distance = 0;   ///< m
  std::string calibration, gauge;
  double rms_position = 0, rms_orientation = 0, rms_sensing_axis = 0, rms_gain = 0;  ///< m, rad, rad, relative
};

/// The demo's check of an estimate against the simulated truth.
struct TruthCheck {
  double rms_position_error = 0, rms_orientation_error = 0;  ///< m, rad (rigidly aligned)
  double crb_rms_position = 0, crb_rms_orientation = 0;      ///< m, rad
};

struct RunSummary {
  std::string method;                    ///< "patent", "joint" (empty: not written)
  std::optional<PatentSummary> patent;   ///< patent: the answer's; joint: its start
  std::optional<FitConsistency> patent_fit;
  std::optional<JointSummary> joint;
  std::optional<BoundSummary> bound;
  std::string calibration;               ///< joint: the calibration level (empty: not written)
  /// --calibrate: RMS position std (m) of the estimate and with the calibration known.
  std::optional<double> bound_rms_position, bound_rms_position_known_calibration;
  std::string weak_modes;                ///< --calibrate: what the priors alone fix
  std::vector<std::string> warnings;
  std::optional<int> sensors_ok, sensors_total, measurements;
  std::optional<double> time_s;          ///< s, the whole estimate
  std::optional<TruthCheck> demo;
  std::string opmloc_version;            ///< as read (written: this build's)
  /// Keys this version does not know (or whose value it cannot read), as the JSON text of
  /// an object (or a file's whole summary when that was not an object); empty: none.
  /// Written back as they were read.
  std::string other;
  /// Keys a struct above has that the file read did not (JSON pointers, e.g.
  /// "/initialisation/time_s"): written back absent, not with invented defaults.
  std::vector<std::string> absent;

  /// Whether the estimate's chi2 says the model does not explain the couplings.
  bool model_mismatch() const {
    return joint ? joint->model_mismatch : patent_fit ? patent_fit->model_mismatch : false;
  }
};

}  // namespace opmloc
