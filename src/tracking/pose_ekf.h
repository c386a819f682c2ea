// opmloc/tracking/pose_ekf.h — the patent's Bayesian tracker: a discrete extended Kalman
// filter on the pose manifold, for one or several sensors, sharing the measurement
// function (estimation/coupling_factor.h) with the batch solvers.
//
// Nominal state per tracked sensor: position p, rotation R (and, with the constant-
// velocity model, velocity v and angular velocity w, outer frame). Error state
// dx = (dp, dth [, dv, dw]) with R = Exp(dth) R_hat. Named layout: block b of the state
// vector starts at b * block_size(); within a block, offsets kP, kTh, kV, kW.
//
//   predict:  identity evolution x_k = x_{k-1} + noise (the patent's), or constant velocity;
//             P = F P F^T + Q dt
//   update:   innovation nu = c - h(x) (whitened), S = H P H^T + I, K = P H^T S^-1 (LDLT),
//             iterated (Gauss–Newton) relinearisation while the correction is large,
//             Joseph form P = (I - K H) P (I - K H)^T + K K^T, then injection and reset.
//   gating:   NIS = nu^T S^-1 nu against the chi-square quantile of `gate_probability`;
//             a measurement beyond it is rejected (logged, not fused).
//
// Sensors that are sources of a measurement but not tracked by this filter are taken at
// their given pose (fixed sources, or sensors of another filter).
#pragma once

#include <array>
#include <limits>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "estimation/edge_model.h"
#include "estimation/measurement_graph.h"
#include "math/statistics.h"
#include "io/layout.h"
#include "io/poses.h"
#include "physics/coupling.h"

namespace opmloc {

struct EkfOptions {
  bool constant_velocity = true;
  double q_position = 1e-3;      ///< m^2/s (random walk) or m^2/s^3 (cv acceleration)
  double q_rotation = 1.0;       ///< rad^2/s or rad^2/s^3
  double p0_position = 5e-3;     ///< m, prior std (nominal layout)
  double p0_rotation = 0.17;     ///< rad, prior std
  double p0_velocity = 0.05;     ///< m/s
  double p0_angular = 0.5;       ///< rad/s
  double gate_probability = 0.9999;  ///< chi-square gate; 1: no gating
  int max_iterations = 5;        ///< iterated EKF relinearisations per update
  double relinearize_above = 3e-4;  ///< m or rad: relinearise while corrections exceed it (error ~ change^2 / distance)
  FieldModel model = FieldModel::kExact;
  /// Throws InputError "field: expected ..." for a value outside its meaning.
  void validate() const;
};


struct UpdateLog {
  EmitterRef source;
  SensorIndex receiver;
  double nis = 0;
  int dof = 0;
  bool accepted = false;
  /// log N(nu; 0, S) of the innovation at the prior (before the gate): the measurement's
  /// likelihood under this filter, for model probabilities (tracking/motion_models.h).
  double log_likelihood = 0;
};

class PoseEkf {
 public:
  enum Offset { kP = 0, kTh = 3, kV = 6, kW = 9 };

  /// Tracks `sensors` from `initial` poses (layout order).
  PoseEkf(const Layout& layout, std::vector<SensorIndex> sensors, const std::vector<Pose>& initial,
          const EkfOptions& options);

  int block_size() const { return opt_.constant_velocity ? 12 : 6; }
  int dimension() const { return static_cast<int>(P_.rows()); }
  bool tracks(SensorIndex sensor) const { return block_of_[sensor.value] >= 0; }

  /// Replaces the prior covariance of one sensor's (p, th) block (e.g. from a batch solve).
  void set_prior(SensorIndex sensor, const Mat6d& covariance);

  void predict(double dt);
  /// Fuses one measured coupling (an edge: source -> receiver) if it passes the gate.
  /// `poses` gives the pose of any sensor not tracked here (layout sensor order).
  UpdateLog update(const Edge& edge, const std::vector<Pose>& poses);

  /// Gauge of a self-localizing network (no external reference): a pseudo-measurement
  /// that the constellation's global rigid motion (and, with constant velocity, its global
  /// rigid velocity) since the last call is zero, with std `sigma` (m, rad). Without it
  /// that unobservable mode's covariance grows without bound.
  void anchor_rigid_motion(double sigma = 1e-7);

  Pose pose(SensorIndex sensor) const;
  Mat6d covariance(SensorIndex sensor) const;  ///< (p, th) block
  Vec3d velocity(SensorIndex sensor) const;
  const Eigen::MatrixXd& P() const { return P_; }

  /// Raw state access for the smoother: nominal poses and velocities in block order.
  struct State {
    std::vector<Pose> pose;
    std::vector<Vec3d> v, w;
  };
  const State& state() const { return x_; }
  void set(State s, Eigen::MatrixXd P) {
    x_ = std::move(s);
    P_ = std::move(P);
  }
  /// dx = a (-) b in error-state coordinates (position and velocity differences,
  /// log(R_a R_b^T) for rotations).
  Eigen::VectorXd difference(const State& a, const State& b) const;
  State plus(const State& s, const Eigen::VectorXd& dx) const;
  /// Transition Jacobian F of the last predict (error state).
  Eigen::MatrixXd transition(double dt) const;

 private:
  template <int kD>
  UpdateLog update_sized(const Edge& edge, const std::vector<Pose>& poses);
  /// The common one-sensor filter: H = [J 0] (the pose block only), every product on the
  /// non-zero block, fixed sizes (kQ: residuals, or Dynamic up to 9), no heap.
  template <int kD, int kQ>
  UpdateLog update_one(const Edge& edge, const std::vector<Pose>& poses);
  /// The edge's coils and axes, and the pose of an end this filter does not track.
  EdgeEnds edge_ends(const Edge& edge, const std::vector<Pose>& poses) const;
  /// chi2_quantile(gate_probability, dof), computed once per dof.
  double gate(int dof);

  const Layout& L_;
  std::vector<SensorIndex> sensors_;
  std::vector<int> block_of_;  // per layout sensor: block index or -1
  EkfOptions opt_;
  State x_;
  Eigen::MatrixXd P_;
  std::array<double, 10> gate_;  // per dof: the gate's quantile (NaN: not yet computed)
};

/// Rauch–Tung–Striebel smoother over a filter's history (offline use): given the
/// filtered states/covariances after each step k and the predicted ones before step
/// k + 1 (with the step's dt), returns the smoothed states and covariances.
void rts_smooth(const PoseEkf& filter, const std::vector<PoseEkf::State>& x_filt,
                const std::vector<Eigen::MatrixXd>& P_filt,
                const std::vector<PoseEkf::State>& x_pred,
                const std::vector<Eigen::MatrixXd>& P_pred, const std::vector<double>& dt,
                std::vector<PoseEkf::State>* x_smooth, std::vector<Eigen::MatrixXd>* P_smooth);

}  // namespace opmloc
