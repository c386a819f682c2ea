// opmloc/estimation/crb.h — the Cramér–Rao bound of every sensor pose (and, with
// calibration, of every gain, sensing axis and head coil): the covariance of
// estimation/covariance.h evaluated at the true state, in the gauge of the estimate.
//
// With calibration the bound is Bayesian: the information of the couplings plus the
// information of the priors (the layout's tolerances), the bound on the error of any
// estimator averaged over calibrations drawn from those priors. It also shows the price
// of calibrating: a common scale of all moments and gains against all distances is fixed
// only by the priors (or a scale reference), and it dominates the position bound.
//
// Two entry points: the bound of a *design* (a layout taken as truth, every pair within
// max_distance measured with white noise rho / sqrt(window) per entry), and the bound of
// an *acquisition* (the measured graph's own sigmas, at the true poses).
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "estimation/covariance.h"
#include "estimation/measurement_graph.h"
#include "estimation/network_problem.h"
#include "io/layout.h"
#include "io/poses.h"
#include "physics/coupling.h"

namespace opmloc {

struct CrbOptions {
  double noise_density = 200e-15;  ///< T/sqrt(Hz)
  double window = 1.0;             ///< s per coupling
  double max_distance = 0.20;      ///< m
  FieldModel model = FieldModel::kExact;
  CalibrationLevel calibration = CalibrationLevel::kNone;
  std::optional<SensorIndex> reference;
  std::vector<SensorIndex> trusted;
  std::vector<DistancePrior> distances;
  /// Also the eigenvalues of the joint position covariance (CrbResult::position_modes):
  /// a 3 N square eigenproblem more.
  bool position_modes = false;
  /// Throws InputError naming the field for a non-positive or non-finite value.
  void validate() const;
};

struct CrbResult {
  std::vector<PoseEstimate> sensors;        ///< pose = the true pose, covariance = the bound
  std::vector<HeadCoilEstimate> head_coils;
  double rms_position = 0;      ///< sqrt(mean trace(Sigma_pp)) over ok sensors, m
  double rms_orientation = 0;   ///< sqrt(mean trace(Sigma_ww)), rad
  double rms_sensing_axis = 0;  ///< RMS over axes of the sensing-axis std (calibration), rad
  double rms_gain = 0;          ///< RMS over axes of the relative gain std (calibration)
  double rms_head_coil = 0;     ///< sqrt(mean trace) over head coils, m
  /// With CrbOptions::position_modes: the eigenvalues (m^2, descending) of the joint
  /// covariance of the ok sensors' positions. One acquisition's squared RMS position error
  /// is sum_i lambda_i z_i^2 / N (z_i ~ N(0, 1)): a few large modes (the common scale when
  /// calibrating) make it scatter from one acquisition to the next.
  Eigen::VectorXd position_modes;
  int measurements = 0;
  std::string gauge;
};

/// Every pair within max_distance of a layout taken as truth (sources: sensors with coils,
/// fixed sources, head coils; receivers: sensors), white noise of the given variance per
/// entry, measured values zero (only the design matters for the information).
MeasurementGraph design_graph(const Layout& truth, double variance, double max_distance);

/// The bound of a design.
CrbResult layout_crb(const Layout& truth, const CrbOptions& options);

/// The bound of an acquisition: the graph's sigmas at the true state of `truth`.
CrbResult acquisition_crb(const Layout& truth, const MeasurementGraph& graph, const CrbOptions& options);

/// RMS summaries of a set of covariances (ok sensors only).
void rms_std(const std::vector<PoseEstimate>& s, double* rms_position, double* rms_orientation);

}  // namespace opmloc
