// opmloc/estimation/network_problem.h — the estimation problem of a whole acquisition, in
// the manner of ceres::Problem plus GTSAM's factor graph and Values:
//
//   min over x of 1/2 sum_edges rho(|W (h(x) + offset - c)|^2) + 1/2 sum_priors |(x - 0) / sigma|^2
//
// rho is ProblemOptions::loss (loss.h: Gaussian by default), per edge; the information,
// and so the covariance, and chi^2 are those of the problem reweighted at x by each
// edge's IRLS weight rho'(s).
//
// Parameter blocks (estimation/network_state.h):
//   - one pose per active sensor, on the SE(3) manifold (left perturbations; held sensor
//     constant: the gauge);
//   - with --calibrate, one calibration block per sensor (gains and moments; with full,
//     axis and coil tilts too), components with a zero tolerance held at zero; priors
//     from the layout's tolerances;
//   - one block per head coil: position and axis (a 5-dof manifold), and its moment
//     error under --calibrate (prior from its tolerance);
//   - a known distance between two sensors (--scale-reference) as a prior.
// ParameterIndex names where every free component sits in the information matrix; the
// same edge model (edge_model.h) gives the residuals, the Ceres Jacobians and the Fisher
// information, so the solver, the bound and the diagnostics cannot disagree.
#pragma once

#include <functional>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "estimation/edge_model.h"
#include "estimation/gauge.h"
#include "estimation/loss.h"
#include "estimation/measurement_graph.h"
#include "estimation/network_state.h"

namespace opmloc {

/// A prior on the distance between two sensors (m), anchoring the global scale.
struct DistancePrior {
  SensorIndex a, b;
  double distance = 0, sigma = 1e-6;
};

struct ProblemOptions {
  CalibrationLevel calibration = CalibrationLevel::kNone;
  FieldModel model = FieldModel::kExact;
  std::vector<bool> active;         ///< per sensor; empty: all
  std::vector<bool> head_active;    ///< per head coil; empty: all that are measured
  SensorIndex held;                 ///< pose held during the solve (invalid: none)
  std::vector<SensorIndex> trusted; ///< sensors whose calibration is exact (--scale-reference)
  std::vector<DistancePrior> distances;
  /// Estimate the acquisition chain's residual gain curvature (when the graph knows the
  /// drive frequencies; prior kChainCurvaturePrior).
  bool chain_gains = true;
  /// The robust loss of every edge (loss.h): the Ceres cost, information() and chi2().
  Loss loss;
  /// Throws InputError "field: expected ..." for a value outside its meaning; the
  /// constructor also checks `active`, `held`, `trusted` and `distances` against the layout.
  void validate() const;
};

/// Prior std (Hz^-2) of the chain's residual gain curvature: what the response correction
/// may miss. A first-order low-pass realised digitally (bilinear, exponential smoothing)
/// has the analog model's phase but an amplitude off by up to ~0.7 % at 90 Hz for 2 kHz
/// sampling, whatever its cut-off, growing as f^2: common to every receiver, and
/// identifiable from the network's geometry when the moments are known.
inline constexpr double kChainCurvaturePrior = 1e-6;

/// Tangent size of a head coil's block: position (3) and the axis on the sphere (2).
constexpr int kHeadTangent = 5;

/// The kinds of parameter block (network_state.h holds their values).
enum class BlockKind {
  kPose,               ///< a sensor's pose: SE(3), 6 tangent components; no prior (the gauge holds one)
  kCalibration,        ///< a sensor's CalibrationLayout vector; held components fixed; prior: tolerances
  kHeadCoil,           ///< a head coil's position and axis: 5 tangent components; no prior
  kHeadMoment,         ///< a head coil's relative moment error; prior: its tolerance
  kChainCurvature,     ///< the acquisition chain's gain curvature; prior kChainCurvaturePrior
  kReceiverCurvature,  ///< a receiver's own gain curvature; prior from the couplings file
};
const char* to_string(BlockKind kind);

/// One free parameter block of the problem: the table row that the Ceres problem (its
/// storage, manifold and prior residual), information(), prior_information(), the
/// dimension and the covariance's offsets are all read from.
struct ParameterBlock {
  BlockKind kind = BlockKind::kPose;
  int owner = 0;   ///< sensor or head-coil index (0 for the chain)
  int offset = 0;  ///< of its first free component in the information matrix
  /// Per component of the block's tangent (calibration: per CalibrationLayout component,
  /// held ones included): the offset in the information matrix (-1: held) and the prior
  /// std (0: none).
  std::vector<int> components;
  std::vector<double> prior;
  int free() const;
};

/// Where each free parameter component sits in the information matrix (-1: not free).
class ParameterIndex {
 public:
  int dimension() const { return dim_; }
  /// Every free block, in offset order (blocks whose components are all held are absent).
  const std::vector<ParameterBlock>& blocks() const { return blocks_; }
  int pose(SensorIndex s) const { return pose_[s.value]; }
  /// Offset of calibration component k of sensor s (-1: held at its value).
  int calib(SensorIndex s, int k) const;
  int head(HeadCoilIndex h) const { return head_[h.value]; }
  int head_moment(HeadCoilIndex h) const { return head_moment_[h.value]; }
  /// Offset of the chain's gain curvature (k = 0; -1: not estimated).
  int chain(int k) const { return k >= 0 && k < static_cast<int>(chain_.size()) ? chain_[k] : -1; }
  int num_chain() const { return static_cast<int>(chain_.size()); }
  /// Offset of a receiver's gain curvature (-1: not estimated).
  int receiver_curvature(SensorIndex s) const { return rcurv_.empty() ? -1 : rcurv_[s.value]; }
  const std::vector<int>& calib_components(SensorIndex s) const { return calib_[s.value]; }

 private:
  friend class NetworkProblem;
  // Appends a block at the end of the index; a component is free unless `held_without_prior`
  // and its prior std is 0. Returns the components' offsets (-1: held); no block when none is free.
  std::vector<int> add(BlockKind kind, int owner, std::vector<double> prior, bool held_without_prior);
  int dim_ = 0;
  std::vector<ParameterBlock> blocks_;
  std::vector<int> pose_, head_, head_moment_, chain_, rcurv_;
  std::vector<std::vector<int>> calib_;  // per sensor, per component: offset or -1
};

struct SolveOptions {
  int max_iterations = 100;
  int num_threads = 2;
  /// Stop after an undamped Gauss-Newton step that changed the cost by less than 1e-4
  /// (0.014 sigma in the information's norm; network_problem.cpp, StatisticalConvergence);
  /// false: Ceres' own tolerances only.
  bool statistical_stop = true;
  /// > 0 (with statistical_stop): also stop after an undamped step that changed the cost
  /// by less than this and by at most 5 % of the step before, i.e. converging
  /// superlinearly; the report says handed_over and the caller finishes with refine().
  double hand_over_cost_change = 0;
  std::function<void(int iteration, double cost)> progress;
  /// Throws InputError "field: expected ..." for a value outside its meaning.
  void validate() const;
};

struct SolveReport {
  std::string termination;
  bool usable = false;
  double initial_cost = 0, final_cost = 0;
  int iterations = 0;
  bool handed_over = false;  ///< stopped by SolveOptions::hand_over_cost_change
};

/// What refine() did: Gauss-Newton steps taken with a fixed inverse information.
struct RefineReport {
  bool converged = false;         ///< the next step's predicted decrease is below 1e-4
  int steps = 0;                  ///< steps kept (each one lowered the cost; a step that raised it is undone)
  double cost_before = 0, cost_after = 0;  ///< the Ceres cost (1/2 chi2 with priors)
  double predicted_decrease = 0;  ///< 1/2 g^T F^-1 g at the end
};

class NetworkProblem {
 public:
  NetworkProblem(const Layout& layout, const MeasurementGraph& graph, ProblemOptions options);

  const ParameterIndex& index() const { return index_; }
  const ProblemOptions& options() const { return opt_; }
  const Layout& layout() const { return L_; }
  const MeasurementGraph& graph() const { return G_; }
  bool active(SensorIndex s) const { return opt_.active.empty() || opt_.active[s.value]; }
  /// An edge is used when both of its ends are active (head coils: when they are free).
  bool uses(const Edge& e) const;
  /// Prior std of calibration component k of sensor s (0: held).
  double prior_sigma(SensorIndex s, int k) const;
  double head_moment_sigma(HeadCoilIndex h) const;
  bool estimates_chain() const { return index_.num_chain() > 0; }

  /// Information matrix (dimension()^2) at x: sum w J^T J over used edges + priors
  /// (w: each edge's loss weight at x; 1 without a robust loss).
  Eigen::MatrixXd information(const NetworkState& x) const;
  /// The priors' part of its diagonal (1 / sigma^2 of every component with a prior).
  Eigen::VectorXd prior_information() const;
  /// chi^2 of the used edges at x (sum of w s, s the squared whitened residual norm of
  /// an edge, w its loss weight), and their residual count.
  double chi2(const NetworkState& x, int* residuals = nullptr) const;

  /// J^T J of the Ceres problem that solve() builds, evaluated by ceres::Problem::Evaluate
  /// at x (tangent Jacobians, loss applied), in ParameterIndex order: what information()
  /// must equal without a robust loss (a test of the two against each other; dense, for
  /// small problems).
  Eigen::MatrixXd ceres_information(const NetworkState& x) const;
  /// One Levenberg–Marquardt solve (Ceres, sparse normal Cholesky) from x; x updated.
  SolveReport solve(NetworkState* x, const SolveOptions& options) const;
  /// F^-1 g for a gradient g in ParameterIndex order (the covariance's inverse).
  using NewtonSolve = std::function<Eigen::VectorXd(const Eigen::VectorXd& g)>;
  /// Up to max_steps Gauss-Newton steps from x with a fixed inverse (`newton`, e.g. the
  /// covariance's, built at a point of a solve that was handed over), until the next
  /// step's predicted decrease 1/2 g^T F^-1 g is below 1e-4: the same statistical stop
  /// as solve(), without a factorization. x is updated by every step that lowered the
  /// cost; a step that did not (or could not be applied) is undone and converged is false
  /// (the caller inverts F again where the steps led, or lets solve() finish from there).
  RefineReport refine(NetworkState* x, const NewtonSolve& newton, int max_steps, int num_threads) const;

 private:
  struct SolveBlocks;  // the Ceres problem of one solve and the storage its blocks point into
  void build_index();
  void build(SolveBlocks* b, const NetworkState& x) const;  // the Ceres problem at x
  void add_edge_costs(SolveBlocks* b, const NetworkState& x) const;
  void add_manifolds_and_priors(SolveBlocks* b) const;
  bool apply_tangent_step(SolveBlocks* b, const std::vector<double*>& blocks, const Eigen::VectorXd& d) const;
  void add_prior_information(const NetworkState& x, Eigen::MatrixXd* F) const;
  const Layout& L_;
  const MeasurementGraph& G_;
  ProblemOptions opt_;
  ParameterIndex index_;
  std::vector<std::vector<double>> prior_;  // per sensor, per component: std (0: held)
  std::vector<double> head_prior_;
};

/// Free calibration components of a sensor at a level, with their prior std (0: held):
/// the layout's tolerances (CalibrationLayout order).
std::vector<double> calibration_priors(const Element& sensor, CalibrationLevel level);

}  // namespace opmloc
