// opmloc/estimation/joint_solver.h — one maximum-likelihood (with calibration: maximum a
// posteriori) estimate of every sensor pose, calibration and head coil from every
// measured coupling: the NetworkProblem solved by Levenberg–Marquardt (Ceres), the
// covariance from its information at the solution in the gauge (gauge.h), the result in
// the layout's frame.
//
// Steps: choose the gauge and the reachable sensors; start from the initial state (the
// patent method's estimate, or nominal); solve; with closed-loop sensors, re-evaluate
// the secondary (feedback) terms at the solution and solve again until they stop
// changing (closed_loop.h); compute the covariance; express everything in the output
// frame (rigid fit to nominal unless a reference or fixed sources anchor it).
//
// Options in, a result with a Summary out: termination reason, cost, chi-square per
// degree of freedom, iterations, time, and a usable flag.
#pragma once

#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "estimation/covariance.h"
#include "estimation/measurement_graph.h"
#include "estimation/model_error.h"
#include "estimation/network_problem.h"
#include "io/layout.h"
#include "io/poses.h"
#include "io/run_summary.h"

namespace opmloc {

struct JointOptions {
  std::optional<SensorIndex> reference;  ///< sensor anchoring the frame (default: gauge.h)
  std::vector<Pose> initial;             ///< per layout sensor; empty: the nominal layout
  std::vector<bool> initial_valid;       ///< which entries of `initial` to use
  std::vector<HeadCoilState> initial_head;  ///< per head coil; empty: the layout's guesses
  FieldModel model = FieldModel::kExact;
  CalibrationLevel calibration = CalibrationLevel::kNone;
  std::vector<SensorIndex> trusted;      ///< exact calibration (scale reference)
  std::vector<DistancePrior> distances;  ///< known distances (scale reference)
  /// Target of the rigid fit of the default gauge, per sensor (a repaired permutation:
  /// the layout sensor whose nominal place it occupies). Empty: itself.
  std::vector<int> nominal_place;
  Loss loss;                             ///< robust loss of every edge (loss.h; default Gaussian)
  int max_iterations = 100;
  int num_threads = 2;
  int max_closed_loop_passes = 8;        ///< fixed-point passes of the feedback terms
  /// From this many free parameters a converging solve is finished by Gauss-Newton steps
  /// on the covariance's inverse instead of one more factorization (NetworkProblem::
  /// refine; the same 1e-4 stop); 0: always, -1: never.
  int hand_over_dimension = 1500;
  std::function<void(int iteration, double cost)> progress;  ///< optional
  /// Throws InputError "field: expected ..." for a value outside its meaning.
  void validate() const;
};

struct JointResult {
  std::vector<PoseEstimate> sensors;        ///< layout.sensors order, output frame
  std::vector<HeadCoilEstimate> head_coils; ///< layout.head_coils order, output frame
  NetworkState state;                       ///< the estimate in the solver's frame
  SE3 to_output;                            ///< solver frame -> output frame
  CalibrationLevel calibration = CalibrationLevel::kNone;
  JointSummary summary;
};

/// Moves a result's estimates (sensors, head coils that are ok, their covariances) by T
/// and composes T onto its output frame: to_output <- T to_output.
void transform_result(const SE3& T, JointResult* result);

/// Bad configuration (unknown reference, calibration without tolerances) throws
/// InputError; numerical failure is reported in the summary and the statuses.
JointResult solve_joint(const Layout& layout, const MeasurementGraph& graph,
                        const JointOptions& options = {});

/// Pose estimates of a state with the covariance of its gauge (layout sensor order, the
/// solver's frame), calibration included when the problem estimates it.
std::vector<PoseEstimate> estimates_of(const Layout& layout, const NetworkState& x,
                                       const NetworkCovariance& cov, CalibrationLevel level);
std::vector<HeadCoilEstimate> head_estimates_of(const Layout& layout, const NetworkState& x,
                                                const NetworkCovariance& cov);

/// The calibrated layout of a joint result: models and gains at the estimate (in the
/// estimated body frames), nominal poses kept, each sensor's tolerances shrunk to its
/// posterior standard deviations; head coils at their estimates (output frame).
Layout calibrated_layout_of(const Layout& layout, const JointResult& result);

}  // namespace opmloc
