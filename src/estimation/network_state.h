// opmloc/estimation/network_state.h — the unknowns of one acquisition (GTSAM's "Values"):
// every sensor's pose and calibration, every head coil's position, axis and moment.
//
// Calibration of a sensor with n measure axes and m coils (INTERFACES.md, "Additions"),
// relative to its layout model (all zero: the model as described):
//   gain error   gamma_i  : g_i = g0_i (1 + gamma_i)
//   moment error mu_j     : coil j's moment scaled by (1 + mu_j)
//   axis tilt    t_i (2)  : a_i = Exp(E_i t_i) a0_i, E_i = tangent_basis(a0_i) (3 x 2)
//   coil tilt    tau_j (2): coil j rotated about its centre by Exp(F_j tau_j), F_j = tangent_basis(axis0_j)
// stored in CalibrationLayout order. Priors (the layout's tolerances): independent
// Gaussians, std `gain`, `moment`, and `axis`, `coil_axis` per tilt component.
#pragma once

#include <vector>

#include <Eigen/Core>

#include "io/layout.h"
#include "physics/coupling.h"

namespace opmloc {

enum class CalibrationLevel { kNone, kGains, kFull };
const char* to_string(CalibrationLevel c);
/// "none" | "gains" | "full"; throws InputError naming `what` otherwise.
CalibrationLevel calibration_level(const std::string& s, const std::string& what);

/// Named offsets of one sensor's calibration parameters.
struct CalibrationLayout {
  int n = 0, m = 0;
  CalibrationLayout() = default;
  CalibrationLayout(int n_axes, int m_coils) : n(n_axes), m(m_coils) {}
  int size() const { return 3 * (n + m); }
  int gain(int i) const { return i; }
  int moment(int j) const { return n + j; }
  int axis_tilt(int i) const { return n + m + 2 * i; }        ///< 2 components
  int coil_tilt(int j) const { return 3 * n + m + 2 * j; }    ///< 2 components
  bool is_tilt(int k) const { return k >= n + m; }
};

/// An orthonormal basis (3 x 2) of the plane perpendicular to the unit vector a.
Eigen::Matrix<double, 3, 2> tangent_basis(const Vec3d& a);
/// A unit vector moved on the sphere: Exp(E t) a with E = tangent_basis(a), normalised.
Vec3d direction_exp(const Vec3d& a, const Eigen::Vector2d& t);
/// Its inverse: the t with direction_exp(a, t) = b (the rotation vector taking a to b,
/// which lies in a's tangent plane, in that basis); zero for b parallel to a.
Eigen::Vector2d direction_log(const Vec3d& a, const Vec3d& b);

struct HeadCoilState {
  Vec3d position = Vec3d::Zero();
  Vec3d axis = Vec3d::UnitZ();  ///< unit, layout frame
  double moment_error = 0.0;    ///< relative, like mu_j
};

struct NetworkState {
  std::vector<Pose> pose;                 ///< per sensor
  std::vector<Eigen::VectorXd> calib;     ///< per sensor, CalibrationLayout order
  std::vector<HeadCoilState> head;        ///< per head coil
  /// The acquisition chain's residual gain, common to every receiver, as a curvature:
  /// a coupling at drive frequency f is scaled by 1 + chain(0) f^2 (Hz^-2): what the
  /// demodulator's response correction could not know (network_problem.h). Empty: zero.
  Eigen::VectorXd chain;
  /// Per sensor: its own gain curvature (Hz^-2, the same scaling 1 + c f^2 of every coupling
  /// it receives at drive frequency f): the part of its response the demodulator fitted
  /// with an uncertainty (MeasurementGraph::receiver_curvature_prior). Empty: zero.
  Eigen::VectorXd receiver_curvature;

  /// Nominal layout poses, zero calibration, head coils at their guesses.
  static NetworkState nominal(const Layout& layout);
};

/// The calibrated views of an emitter and a receiver at a state (calibration zero: the
/// layout's models).
EmitterCoils emitter_view(const Layout& layout, const NetworkState& x, EmitterRef e);
ReceiverAxes receiver_view(const Layout& layout, const NetworkState& x, SensorIndex s);
/// The same from raw values: a sensor's CalibrationLayout vector (null: zero); for a head
/// coil, its axis and moment error.
EmitterCoils sensor_coils(const Element& sensor, const double* calib);
EmitterCoils head_coil_view(const Element& head, const Vec3d& axis, double moment_error);
ReceiverAxes sensor_axes(const Element& sensor, const double* calib);
/// The body rotation Q at which a sensor's axis and coil tilts carry no common rotation
/// (the frame its priors prefer), with `calib`'s tilts re-expressed in that frame so that
/// every axis and coil keeps its direction once the pose's rotation becomes R Q. The
/// couplings do not change (exactly, when the coils are centred on the cell); the prior
/// cost falls. This is the gauge along which, at high SNR, Levenberg–Marquardt only
/// crawls: the data fix each direction R a_k tightly, the split between R and the tilts
/// is fixed by the priors alone, along a curved valley. `prior_sigma` as
/// calibration_priors; identity (and nothing changed) when a tilt is held or the
/// directions do not fix a rotation.
Mat3d recentre_body_frame(const Element& sensor, const std::vector<double>& prior_sigma, Eigen::VectorXd* calib);

/// Pose of any emitter at a state (fixed sources: their layout pose; head coils: at
/// their position with identity rotation, the coil axis carried by the view).
Pose emitter_pose(const Layout& layout, const NetworkState& x, EmitterRef e);

/// The layout with every sensor's model, gains and the head coils replaced by their
/// calibrated values at x (tolerances kept as given: see shrink_tolerances).
Layout calibrated_layout(const Layout& layout, const NetworkState& x);

}  // namespace opmloc
