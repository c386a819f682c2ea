// opmloc/physics/coupling.h — the measurement model h: the n x m coupling between a
// source (its coils) and a receiver (its axes and gains), for any pair of poses.
//
//   C(i, j) = g_i * a_i . (R_rcv^T B_j(p_rcv)),
// with B_j the field (outer frame) of source coil j at nominal current at the receiver
// cell centre p_rcv, scaled by the coil's moment scale s_j (1 for a coil as described),
// a_i the receiver's i-th measuring axis (receiver frame) and g_i its gain. Everything is
// templated on the scalar T so that the batch solver, the filter and the tests
// differentiate the very same code with ceres::Jet.
//
// Two views describe the ends as the estimators see them: EmitterCoils (coils with their
// axes and moment scales, possibly calibrated away from the layout's model) and
// ReceiverAxes (measuring axes and gains). A view of an uncalibrated layout element is
// EmitterCoils::of(model) / ReceiverAxes::of(model, gains).
//
// Example:
//   CouplingMatrix<double> C = coupling<double>(EmitterCoils::of(src.model),
//       ReceiverAxes::of(rcv.model, rcv.gains), p_src, R_src, p_rcv, R_rcv, FieldModel::kExact);
#pragma once

#include <array>
#include <vector>

#include "physics/loop_field.h"
#include "physics/sensor_model.h"

namespace opmloc {

enum class FieldModel {
  kExact,   ///< loops and Helmholtz pairs by complete elliptic integrals
  kDipole,  ///< every coil replaced by its point dipole at the coil centre
};

/// The emitting side of a coupling: up to 3 coils (emitter frame) and their moment scales.
struct EmitterCoils {
  int m = 0;
  std::array<Coil, 3> coil;
  std::array<double, 3> scale{1.0, 1.0, 1.0};
  static EmitterCoils of(const SensorModel& model) {
    EmitterCoils e;
    e.m = model.m();
    for (int j = 0; j < e.m; ++j) e.coil[j] = model.coils[j];
    return e;
  }
};

/// The receiving side: up to 3 measuring axes (unit, receiver frame) and their gains.
struct ReceiverAxes {
  int n = 0;
  std::array<Vec3d, 3> axis;
  std::array<double, 3> gain{1.0, 1.0, 1.0};
  static ReceiverAxes of(const SensorModel& model, const std::vector<double>& gains) {
    ReceiverAxes r;
    r.n = model.n();
    for (int i = 0; i < r.n; ++i) {
      r.axis[i] = model.measure_axes[i];
      r.gain[i] = gains.empty() ? 1.0 : gains[i];
    }
    return r;
  }
};

/// Field (T, in the source frame) of coil `c` with its axis replaced by `axis` (unit,
/// same scalar as the point), at point `p` (source frame), at nominal current.
template <class T>
inline Vec3<T> coil_field_axis(const Coil& c, const Vec3<T>& axis, const Vec3<T>& p,
                               FieldModel model) {
  const Vec3<T> d = p - c.offset.template cast<T>();
  if (model == FieldModel::kDipole || c.type == CoilType::kDipole) {
    return dipole_field<T>(Vec3<T>(c.dipole_moment() * axis), d);
  }
  const double I = c.turns * c.current;
  if (c.type == CoilType::kLoop) return loop_field<T>(c.radius, I, axis, d);
  // Helmholtz: two coaxial loops at +-radius/2 along the axis, same current sense.
  const Vec3<T> h = (0.5 * c.radius) * axis;
  return loop_field<T>(c.radius, I, axis, Vec3<T>(d - h)) +
         loop_field<T>(c.radius, I, axis, Vec3<T>(d + h));
}

/// Field (T, in the source frame) of coil `c` at point `p` (source frame), at nominal
/// current.
template <class T>
inline Vec3<T> coil_field(const Coil& c, const Vec3<T>& p, FieldModel model) {
  const Vec3<T> d = p - c.offset.template cast<T>();
  if (model == FieldModel::kDipole || c.type == CoilType::kDipole) {
    return dipole_field<T>(Vec3d(c.dipole_moment() * c.axis), d);
  }
  const double I = c.turns * c.current;
  if (c.type == CoilType::kLoop) return loop_field<T>(c.radius, I, c.axis, d);
  const Vec3d h = 0.5 * c.radius * c.axis;
  return loop_field<T>(c.radius, I, c.axis, Vec3<T>(d - h.cast<T>())) +
         loop_field<T>(c.radius, I, c.axis, Vec3<T>(d + h.cast<T>()));
}

/// Coupling with the receiver pose given in the source frame (p_src_rcv, R_src_rcv):
/// the pair estimator's model.
template <class T>
inline CouplingMatrix<T> relative_coupling(const EmitterCoils& src, const ReceiverAxes& rcv,
                                           const Vec3<T>& p_src_rcv,
                                           const Mat3<T>& R_src_rcv, FieldModel model) {
  CouplingMatrix<T> C(rcv.n, src.m);
  const Mat3<T> R_rcv_src = R_src_rcv.transpose();
  for (int j = 0; j < src.m; ++j) {
    const Vec3<T> B_rcv = R_rcv_src * (src.scale[j] * coil_field<T>(src.coil[j], p_src_rcv, model));
    for (int i = 0; i < rcv.n; ++i)
      C(i, j) = rcv.gain[i] * rcv.axis[i].template cast<T>().dot(B_rcv);
  }
  return C;
}

/// Coupling matrix (T) with the source at (p_src, R_src) and the receiver at
/// (p_rcv, R_rcv), poses in any common outer frame.
template <class T>
inline CouplingMatrix<T> coupling(const EmitterCoils& src, const ReceiverAxes& rcv,
                                  const Vec3<T>& p_src, const Mat3<T>& R_src,
                                  const Vec3<T>& p_rcv, const Mat3<T>& R_rcv, FieldModel model) {
  const Vec3<T> p_src_rcv = R_src.transpose() * (p_rcv - p_src);
  const Mat3<T> R_src_rcv = R_src.transpose() * R_rcv;
  return relative_coupling<T>(src, rcv, p_src_rcv, R_src_rcv, model);
}

/// Convenience: the coupling of two layout-style models (uncalibrated), double.
inline CouplingMatrix<double> model_coupling(const SensorModel& src, const SensorModel& rcv,
                                             const std::vector<double>& gains, const Pose& ps,
                                             const Pose& pr, FieldModel model) {
  return coupling<double>(EmitterCoils::of(src), ReceiverAxes::of(rcv, gains), ps.position,
                          ps.R, pr.position, pr.R, model);
}

/// Fully generic coupling for differentiation tests: every coil axis, moment scale,
/// measuring axis and gain is a T (the calibration parameters as Jets).
template <class T>
inline CouplingMatrix<T> generic_coupling(const EmitterCoils& src,
                                          const std::array<Vec3<T>, 3>& coil_axis,
                                          const std::array<T, 3>& scale,
                                          const std::array<Vec3<T>, 3>& rcv_axis,
                                          const std::array<T, 3>& gain, int n,
                                          const Vec3<T>& p_src, const Mat3<T>& R_src,
                                          const Vec3<T>& p_rcv, const Mat3<T>& R_rcv,
                                          FieldModel model) {
  const Vec3<T> q = R_src.transpose() * (p_rcv - p_src);
  CouplingMatrix<T> C(n, src.m);
  for (int j = 0; j < src.m; ++j) {
    const Vec3<T> B = R_src * (scale[j] * coil_field_axis<T>(src.coil[j], coil_axis[j], q, model));
    for (int i = 0; i < n; ++i) C(i, j) = gain[i] * (R_rcv * rcv_axis[i]).dot(B);
  }
  return C;
}

}  // namespace opmloc
