// opmloc/physics/closed_loop.h — couplings of a network whose sensors run in closed loop
// (INTERFACES.md, "Additions", sensor_model.feedback).
//
// A closed-loop sensor nulls the field on its measure axes with its own coils; its reading
// is the field it nulled, and its feedback currents radiate into the other sensors. For
// one emission (emitter j open loop, one coil at nominal current), every other sensor i
// has
//   z_i = b_i + sum_{k != i, j; k closed} W_ik u_k,   u_k = -pinv(S_k) z_k,   reading g_i z_i,
// b_i the open-loop field of the emitter on i's axes, W_ik the open-loop coupling of k's
// coils into i's axes (n_i x m_k), S_k the self coupling (k's coils at k's own cell, on
// k's axes), all without gains. Stacked: (I + M) z = b, M_ik = W_ik pinv(S_k). This solves
// that linear system exactly (LU per emitter); tests compare it with a brute-force
// fixed-point iteration of the same equations.
#pragma once

#include <vector>

#include <Eigen/Dense>

#include "physics/coupling.h"

namespace opmloc {

class ClosedLoopNetwork {
 public:
  /// Every sensor's coils, axes (gains ignored) and pose; `closed[i]` whether it feeds back.
  ClosedLoopNetwork(const std::vector<EmitterCoils>& coils, const std::vector<ReceiverAxes>& axes,
                    const std::vector<Pose>& poses, const std::vector<bool>& closed, FieldModel model);

  int size() const { return static_cast<int>(offset_.size()); }
  bool any_closed() const { return any_closed_; }

  /// Open-loop field of one emission on every sensor's axes (stacked, without gains):
  /// `columns` holds one column per emitter coil (n_total x m).
  /// Returns z (same shape) with sensor `excluded` (the emitting sensor, or -1) neither
  /// feeding back nor read (its rows are zero).
  Eigen::MatrixXd solve(const Eigen::MatrixXd& open_loop, int excluded) const;

  /// Row offset of sensor i in the stacked vectors; n_i rows.
  int offset(int i) const { return offset_[i]; }
  int rows(int i) const { return n_[i]; }
  int total_rows() const { return total_; }

  /// The feedback operator M (total x total) of the whole network (for tests).
  const Eigen::MatrixXd& feedback_operator() const { return M_; }

 private:
  std::vector<int> offset_, n_;
  int total_ = 0;
  bool any_closed_ = false;
  Eigen::MatrixXd M_;
};

/// The readings (gains included) of every sensor for one emitter (its coils at its pose;
/// `emitter_sensor` its sensor index, or -1 for a fixed source or head coil): per sensor
/// an n_i x m matrix (empty for the emitter itself). `axes` carry the gains.
std::vector<Eigen::MatrixXd> closed_loop_readings(const ClosedLoopNetwork& net, const EmitterCoils& emitter,
                                                  const Pose& emitter_pose, int emitter_sensor,
                                                  const std::vector<ReceiverAxes>& axes,
                                                  const std::vector<Pose>& poses, FieldModel model);

/// Self coupling S (n x m) of a sensor: its coils' fields at its own cell centre on its
/// axes, without gains. Needs coils of finite size.
Eigen::MatrixXd self_coupling(const EmitterCoils& coils, const ReceiverAxes& axes, FieldModel model);

}  // namespace opmloc
