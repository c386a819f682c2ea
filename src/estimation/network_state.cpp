#include "estimation/network_state.h"

#include <cmath>

#include "physics/rotation.h"

namespace opmloc {

const char* to_string(CalibrationLevel c) {
  switch (c) {
    case CalibrationLevel::kNone: return "none";
    case CalibrationLevel::kGains: return "gains";
    case CalibrationLevel::kFull: return "full";
  }
  return "none";
}

CalibrationLevel calibration_level(const std::string& s, const std::string& what) {
  if (s == "none") return CalibrationLevel::kNone;
  if (s == "gains") return CalibrationLevel::kGains;
  if (s == "full") return CalibrationLevel::kFull;
  throw InputError(what + ": expected none, gains or full, got \"" + s + "\"");
}

Eigen::Matrix<double, 3, 2> tangent_basis(const Vec3d& a) {
  Eigen::Matrix<double, 3, 2> E;
  E.col(0) = a.unitOrthogonal();
  E.col(1) = a.cross(Vec3d(E.col(0))).normalized();
  return E;
}

Vec3d direction_exp(const Vec3d& a, const Eigen::Vector2d& t) {
  return (exp_so3(Vec3d(tangent_basis(a) * t)) * a).normalized();
}

Eigen::Vector2d direction_log(const Vec3d& a, const Vec3d& b) {
  const Vec3d c = a.cross(b);
  const double s = c.norm();
  if (!(s > 0)) return Eigen::Vector2d::Zero();
  return tangent_basis(a).transpose() * Vec3d(c / s * std::atan2(s, a.dot(b)));
}

namespace {
Vec3d tilted(const Vec3d& a0, const double* c, int k) {
  if (!c || (c[k] == 0.0 && c[k + 1] == 0.0)) return a0;
  return direction_exp(a0, Eigen::Vector2d(c[k], c[k + 1]));
}
}  // namespace

EmitterCoils sensor_coils(const Element& el, const double* c) {
  EmitterCoils v = EmitterCoils::of(el.model);
  if (!c) return v;
  const CalibrationLayout cl(el.model.n(), el.model.m());
  for (int j = 0; j < v.m; ++j) {
    v.scale[j] = 1.0 + c[cl.moment(j)];
    v.coil[j].axis = tilted(el.model.coils[j].axis, c, cl.coil_tilt(j));
  }
  return v;
}

EmitterCoils head_coil_view(const Element& head, const Vec3d& axis, double moment_error) {
  EmitterCoils v = EmitterCoils::of(head.model);
  v.coil[0].axis = axis;
  v.scale[0] = 1.0 + moment_error;
  return v;
}

namespace {
struct TiltedDirection {
  Vec3d nominal, current;  // body frame
  int offset;              // of its 2 tilt components
  double weight;           // 1 / sigma^2
};
}  // namespace

Mat3d recentre_body_frame(const Element& el, const std::vector<double>& sigma, Eigen::VectorXd* c) {
  constexpr int kSteps = 3;  // Gauss–Newton steps on the 3 rotation unknowns
  const CalibrationLayout cl(el.model.n(), el.model.m());
  std::vector<TiltedDirection> dirs;
  for (int i = 0; i < cl.n; ++i) dirs.push_back({el.model.measure_axes[i], Vec3d::Zero(), cl.axis_tilt(i), 0});
  for (int j = 0; j < cl.m; ++j) dirs.push_back({el.model.coils[j].axis, Vec3d::Zero(), cl.coil_tilt(j), 0});
  for (auto& d : dirs) {
    if (!(sigma[d.offset] > 0) || !(sigma[d.offset + 1] > 0)) return Mat3d::Identity();  // a held tilt fixes the frame
    d.weight = 1.0 / (sigma[d.offset] * sigma[d.offset]);
    d.current = tilted(d.nominal, c->data(), d.offset);
  }
  Mat3d Q = Mat3d::Identity();  // new body-frame directions: Q^T d.current
  for (int step = 0; step < kSteps; ++step) {
    Mat3d A = Mat3d::Zero();
    Vec3d b = Vec3d::Zero();
    for (const auto& d : dirs) {
      const Eigen::Matrix<double, 3, 2> E = tangent_basis(d.nominal);
      A += d.weight * E * E.transpose();
      b += d.weight * E * direction_log(d.nominal, Q.transpose() * d.current);
    }
    if (!(std::abs(A.determinant()) > 1e-9 * std::pow(A.trace() / 3, 3))) return Mat3d::Identity();
    Q = Q * exp_so3(Vec3d(A.ldlt().solve(b)));
  }
  for (const auto& d : dirs) c->segment<2>(d.offset) = direction_log(d.nominal, Q.transpose() * d.current);
  return Q;
}

ReceiverAxes sensor_axes(const Element& el, const double* c) {
  ReceiverAxes v = ReceiverAxes::of(el.model, el.gains);
  if (!c) return v;
  const CalibrationLayout cl(el.model.n(), el.model.m());
  for (int i = 0; i < v.n; ++i) {
    v.gain[i] *= 1.0 + c[cl.gain(i)];
    v.axis[i] = tilted(el.model.measure_axes[i], c, cl.axis_tilt(i));
  }
  return v;
}

NetworkState NetworkState::nominal(const Layout& L) {
  NetworkState x;
  for (const auto& e : L.sensors()) {
    x.pose.push_back(e.pose);
    x.calib.push_back(Eigen::VectorXd::Zero(CalibrationLayout(e.model.n(), e.model.m()).size()));
  }
  for (const auto& h : L.head_coils()) {
    HeadCoilState s;
    s.position = h.pose.position;
    s.axis = h.model.coils[0].axis;
    x.head.push_back(s);
  }
  return x;
}

EmitterCoils emitter_view(const Layout& L, const NetworkState& x, EmitterRef e) {
  const Element& el = L.element(e);
  if (e.is_sensor()) return sensor_coils(el, x.calib[e.index].data());
  if (e.is_head_coil()) return head_coil_view(el, x.head[e.index].axis, x.head[e.index].moment_error);
  return EmitterCoils::of(el.model);
}

ReceiverAxes receiver_view(const Layout& L, const NetworkState& x, SensorIndex s) {
  return sensor_axes(L.sensor(s), x.calib[s.value].data());
}

Pose emitter_pose(const Layout& L, const NetworkState& x, EmitterRef e) {
  switch (e.kind) {
    case ElementKind::kSensor: return x.pose[e.index];
    case ElementKind::kFixedSource: return L.source(SourceIndex(e.index)).pose;
    case ElementKind::kHeadCoil: return Pose{x.head[e.index].position, Mat3d::Identity()};
  }
  return Pose{};
}

Layout calibrated_layout(const Layout& L, const NetworkState& x) {
  Layout out;
  out.frame = L.frame;
  out.default_model = L.default_model;
  for (int i = 0; i < L.num_sensors(); ++i) {
    const SensorIndex s(i);
    Element e = L.sensor(s);
    const EmitterCoils ev = emitter_view(L, x, EmitterRef::of(s));
    const ReceiverAxes rv = receiver_view(L, x, s);
    for (int a = 0; a < e.model.n(); ++a) {
      e.model.measure_axes[a] = rv.axis[a];
      e.gains[a] = rv.gain[a];
    }
    for (int j = 0; j < e.model.m(); ++j) {
      Coil& c = e.model.coils[j];
      c.axis = ev.coil[j].axis;
      if (c.type == CoilType::kDipole) c.moment *= ev.scale[j];
      else c.turns *= ev.scale[j];
    }
    e.has_own_model = true;
    out.add(std::move(e));
  }
  for (const auto& s : L.sources()) out.add(s);
  for (int h = 0; h < L.num_head_coils(); ++h) {
    Element e = L.head_coils()[h];
    e.pose.position = x.head[h].position;
    e.model.coils[0].axis = x.head[h].axis;
    Coil& c = e.model.coils[0];
    const double s = 1.0 + x.head[h].moment_error;
    if (c.type == CoilType::kDipole) c.moment *= s;
    else c.turns *= s;
    out.add(std::move(e));
  }
  return out;
}

}  // namespace opmloc
