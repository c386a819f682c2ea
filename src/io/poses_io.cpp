#include "io/poses_io.h"
#include "opmloc_version.h"

#include <cmath>

#include "io/file_guard.h"
#include "io/file_util.h"

namespace opmloc {

namespace {
constexpr struct {
  Status s;
  const char* name;
} kStatusNames[] = {
    {Status::kOk, "ok"},
    {Status::kUnreachable, "unreachable"},
    {Status::kUnderdetermined, "underdetermined"},
    {Status::kSolverFailed, "solver_failed"},
    {Status::kNonFinite, "non_finite"},
    {Status::kImplausible, "implausible"},
    {Status::kMoved, "moved"},
    {Status::kDead, "dead"},
    {Status::kNoMeasurement, "no_measurement"},
    {Status::kUncertain, "uncertain"},
};

Json axes_json(const Mat3d& R) {
  Json a = Json::array();
  for (int i = 0; i < 3; ++i) a.push_back(to_json(Vec3d(R.col(i))));
  return a;
}

Json calibration_json(const CalibrationEstimate& c) {
  Json axes = Json::array(), moments = Json::array();
  for (const auto& a : c.sensing_axes) axes.push_back(to_json(a));
  for (const auto& m : c.coil_moments) moments.push_back(to_json(m));
  return Json{{"gains", c.gains},
              {"gain_std", c.gain_std},
              {"sensing_axes", axes},
              {"sensing_axis_std", c.sensing_axis_std},
              {"coil_moments", moments},
              {"moment_std", c.moment_std},
              {"coil_axis_std", c.coil_axis_std}};
}

Json sensor_json(const PoseEstimate& s) {
  Json e;
  e["id"] = s.id;
  e["status"] = s.status_string();
  if (!s.channels.empty()) e["channels"] = s.channels;
  if (!s.ok()) return e;
  e["position"] = to_json(s.pose.position);
  e["axes"] = axes_json(s.pose.R);
  Json ps = Json::array(), os = Json::array(), cov = Json::array();
  for (int i = 0; i < 3; ++i) {
    ps.push_back(std::sqrt(std::max(0.0, s.covariance(i, i))));
    os.push_back(std::sqrt(std::max(0.0, s.covariance(i + 3, i + 3))));
  }
  for (int r = 0; r < 6; ++r)
    for (int c = 0; c < 6; ++c) cov.push_back(s.covariance(r, c));
  e["position_std"] = ps;
  e["orientation_std"] = os;
  e["covariance"] = cov;
  if (s.calibration) e["calibration"] = calibration_json(*s.calibration);
  return e;
}

Json head_coil_json(const HeadCoilEstimate& h) {
  Json e{{"id", h.id}, {"status", to_string(h.status)}};
  if (h.label != Fiducial::kNone) e["label"] = to_string(h.label);
  if (!h.ok()) return e;
  e["position"] = to_json(h.position);
  e["axis"] = to_json(h.axis);
  Json ps = Json::array();
  for (int i = 0; i < 3; ++i) ps.push_back(std::sqrt(std::max(0.0, h.position_covariance(i, i))));
  e["position_std"] = ps;
  e["moment"] = h.moment;
  return e;
}

Mat3d read_axes(const JsonCursor& ax) {
  ax.array_size(3, 3);
  Mat3d R;
  for (int k = 0; k < 3; ++k) R.col(k) = ax.at(k).vec3();
  const double err = (R.transpose() * R - Mat3d::Identity()).cwiseAbs().maxCoeff();
  if (err > 1e-6) ax.fail("axes are not orthonormal (max |R^T R - I| = " + std::to_string(err) + ")");
  if (R.determinant() < 0) ax.fail("axes are not right-handed");
  return R;
}

// Ids and channel names go into TSV, MAT and FIF files (the exports).
std::string checked_name(const JsonCursor& c) {
  const std::string s = c.string();
  const std::string why = name_problem(s);
  if (!why.empty()) c.fail(why);
  return s;
}

// A position beyond 10 m is no sensor's (1.8e308 would be exported as inf).
Vec3d physical_position(const JsonCursor& c) {
  constexpr double kMaxPosition = 10.0;  // m, as for layouts
  const Vec3d p = c.vec3();
  if (!(p.norm() <= kMaxPosition)) c.fail("a position beyond 10 m is no sensor's");
  return p;
}

PoseEstimate parse_sensor(const JsonCursor& s) {
  PoseEstimate e;
  e.id = checked_name(s.at("id"));
  const std::string st = s.at("status").string();
  e.status = status_from_string(st);
  if (e.status == Status::kOther) e.status_text = st;
  if (s.has("channels")) {
    const JsonCursor ch = s.at("channels");
    for (size_t k = 0; k < ch.array_size(); ++k) e.channels.push_back(checked_name(ch.at(k)));
  }
  if (!e.ok()) return e;
  e.pose.position = physical_position(s.at("position"));
  e.pose.R = read_axes(s.at("axes"));
  if (s.has("covariance")) {
    const std::vector<double> c = s.at("covariance").numbers();
    if (c.size() != 36) s.at("covariance").fail("expected 36 numbers");
    for (int k = 0; k < 36; ++k) e.covariance(k / 6, k % 6) = c[k];
  }
  if (s.has("calibration")) {
    const JsonCursor c = s.at("calibration");
    CalibrationEstimate cal;
    cal.gains = c.at("gains").numbers();
    const auto vectors = [&](const char* key, std::vector<Vec3d>* out) {
      if (!c.has(key)) return;
      const JsonCursor a = c.at(key);
      for (size_t k = 0; k < a.array_size(); ++k) out->push_back(a.at(k).vec3());
    };
    const auto numbers = [&](const char* key, std::vector<double>* out) {
      if (c.has(key)) *out = c.at(key).numbers();
    };
    numbers("gain_std", &cal.gain_std);
    vectors("sensing_axes", &cal.sensing_axes);
    numbers("sensing_axis_std", &cal.sensing_axis_std);
    vectors("coil_moments", &cal.coil_moments);
    numbers("moment_std", &cal.moment_std);
    numbers("coil_axis_std", &cal.coil_axis_std);
    e.calibration = cal;
  }
  return e;
}

HeadCoilEstimate parse_head_coil(const JsonCursor& h) {
  HeadCoilEstimate e;
  e.id = checked_name(h.at("id"));
  if (h.has("status")) e.status = status_from_string(h.at("status").string());
  if (h.has("label")) {
    const std::string l = h.at("label").string();
    e.label = l == "nasion" ? Fiducial::kNasion : l == "lpa" ? Fiducial::kLpa : l == "rpa" ? Fiducial::kRpa : Fiducial::kNone;
  }
  if (!e.ok()) return e;
  e.position = physical_position(h.at("position"));
  if (h.has("axis")) e.axis = h.at("axis").vec3();
  if (h.has("position_std")) {
    const Vec3d s = h.at("position_std").vec3();
    e.position_covariance = s.cwiseAbs2().asDiagonal();
  }
  if (h.has("moment")) e.moment = h.at("moment").number();
  return e;
}

Diagnostic parse_diagnostic(const JsonCursor& c) {
  Diagnostic d;
  const std::string kind = c.at("kind").string();
  d.kind = fault_kind_from_string(kind);
  if (d.kind == FaultKind::kOther) d.other_kind = kind;
  const JsonCursor s = c.at("sensors");
  for (size_t k = 0; k < s.array_size(); ++k) d.sensors.push_back(s.at(k).string());
  if (c.has("evidence")) d.evidence = c.at("evidence").string();
  if (c.has("coil")) d.coil = static_cast<int>(c.at("coil").number());
  if (c.has("axis")) d.axis = static_cast<int>(c.at("axis").number());
  if (c.has("statistic")) d.statistic = c.at("statistic").number();
  if (c.has("threshold")) d.threshold = c.at("threshold").number();
  if (c.has("repaired") && c.at("repaired").json().is_boolean()) d.repaired = c.at("repaired").json().get<bool>();
  return d;
}

SE3 parse_matrix4(const JsonCursor& c) {
  const Eigen::MatrixXd M = c.matrix(4, 4);
  SE3 T;
  T.R = M.topLeftCorner<3, 3>();
  T.t = M.topRightCorner<3, 1>();
  if ((T.R.transpose() * T.R - Mat3d::Identity()).cwiseAbs().maxCoeff() > 1e-6 || T.R.determinant() < 0)
    c.fail("the rotation part is not a rotation");
  return T;
}
}  // namespace

const char* to_string(Status s) {
  for (const auto& e : kStatusNames)
    if (e.s == s) return e.name;
  return "other";
}

Status status_from_string(const std::string& s) {
  for (const auto& e : kStatusNames)
    if (s == e.name) return e.s;
  return Status::kOther;
}

Diagnostic diagnostic_from_json(const Json& j, const std::string& what) {
  return parse_diagnostic(JsonCursor(j, what));
}

Json diagnostic_to_json(const Diagnostic& d) {
  Json j{{"kind", d.kind_name()}, {"sensors", d.sensors}, {"evidence", d.evidence},
         {"statistic", d.statistic}, {"threshold", d.threshold}, {"repaired", d.repaired}};
  if (d.coil >= 0) j["coil"] = d.coil;
  if (d.axis >= 0) j["axis"] = d.axis;
  return j;
}

Json poses_to_json(const PosesFile& p) {
  Json j;
  j["format"] = "opmloc.poses/1";
  j["frame"] = p.frame;
  j["method"] = p.method;
  j["sensors"] = Json::array();
  for (const auto& s : p.sensors) j["sensors"].push_back(sensor_json(s));
  if (!p.head_coils.empty()) {
    j["head_coils"] = Json::array();
    for (const auto& h : p.head_coils) j["head_coils"].push_back(head_coil_json(h));
  }
  if (p.device_to_head) {
    Eigen::MatrixXd M = Eigen::MatrixXd::Identity(4, 4);
    M.topLeftCorner(3, 3) = p.device_to_head->R;
    M.topRightCorner(3, 1) = p.device_to_head->t;
    j["device_to_head"] = to_json(M);
  }
  j["diagnostics"] = Json::array();
  for (const auto& d : p.diagnostics) j["diagnostics"].push_back(diagnostic_to_json(d));
  j["summary"] = run_summary_to_json(p.summary);
  if (j["summary"].is_object()) j["summary"]["opmloc_version"] = kVersion;  // provenance
  return j;
}

void write_poses(const std::string& path, const PosesFile& p) {
  const Json j = poses_to_json(p);
  parse_poses(j, path);  // the next stage (report, export) reads it: checked before the rename
  write_json_file(path, j);
}

PosesFile parse_poses(const Json& j, const std::string& file) {
  const JsonCursor root(j, file);
  if (!j.is_object()) root.fail("expected a JSON object");
  if (root.at("format").string() != "opmloc.poses/1")
    root.at("format").fail("expected \"opmloc.poses/1\"");
  PosesFile p;
  if (root.has("frame")) p.frame = root.at("frame").string();
  if (root.has("method")) p.method = root.at("method").string();
  const JsonCursor ss = root.at("sensors");
  for (size_t i = 0; i < ss.array_size(); ++i) p.sensors.push_back(parse_sensor(ss.at(i)));
  if (root.has("head_coils")) {
    const JsonCursor hc = root.at("head_coils");
    for (size_t i = 0; i < hc.array_size(); ++i) p.head_coils.push_back(parse_head_coil(hc.at(i)));
  }
  if (root.has("device_to_head")) p.device_to_head = parse_matrix4(root.at("device_to_head"));
  if (root.has("diagnostics")) {
    const JsonCursor dc = root.at("diagnostics");
    for (size_t i = 0; i < dc.array_size(); ++i) p.diagnostics.push_back(parse_diagnostic(dc.at(i)));
  }
  if (root.has("summary")) p.summary = run_summary_from_json(root.at("summary").json());
  return p;
}

PosesFile read_poses(const std::string& path) { return parse_poses(read_json_file(path), path); }

}  // namespace opmloc
