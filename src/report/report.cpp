#include "report/report.h"

#include <algorithm>
#include <fstream>
#include <functional>

#include "estimation/gauge.h"
#include "io/file_util.h"
#include "physics/rotation.h"
#include "report/report_page.h"

namespace opmloc {

namespace {
std::string html_escape(const std::string& s) {
  std::string o;
  for (char c : s) {
    switch (c) {
      case '<': o += "&lt;"; break;
      case '>': o += "&gt;"; break;
      case '&': o += "&amp;"; break;
      case '"': o += "&quot;"; break;
      default: o += c;
    }
  }
  return o;
}
void replace_all(std::string* s, const std::string& from, const std::string& to) {
  for (size_t pos = s->find(from); pos != std::string::npos; pos = s->find(from, pos + to.size()))
    s->replace(pos, from.size(), to);
}
std::string number(double v, int prec) {
  std::string buf;
  buf = strformat("%.*g", prec, v);
  return buf;
}
}  // namespace

namespace {

// Alignment of the estimate to the truth (as shape_error does), for the error vectors.
SE3 truth_alignment(const ReportInput& in) {
  return in.truth ? fit_to_layout(in.poses->sensors, *in.truth) : SE3{};
}

Json calibration_json(const PoseEstimate& e, const Layout& L) {
  const CalibrationEstimate& c = *e.calibration;
  Json j{{"gains", c.gains}, {"gain_std", c.gain_std}, {"axis_std", c.sensing_axis_std}};
  // Tilt of each sensing axis away from its nominal direction in the estimated body frame.
  Json tilt = Json::array();
  const auto r = L.find(e.id);
  for (size_t k = 0; k < c.sensing_axes.size(); ++k) {
    double t = 0;
    if (r && r->is_sensor() && k < L.sensor(r->sensor()).model.measure_axes.size()) {
      const Vec3d a0 = e.pose.R * L.sensor(r->sensor()).model.measure_axes[k];
      t = std::acos(std::clamp(a0.dot(c.sensing_axes[k].normalized()), -1.0, 1.0));
    }
    tilt.push_back(t);
  }
  j["axis_tilt"] = tilt;
  return j;
}

struct Totals {
  int ok = 0;
  double sp = 0, so = 0, ep = 0, eo = 0;
};

Json sensor_json(const ReportInput& in, const PoseEstimate& e, const SE3& Tinv, Totals* t) {
  const Layout& L = *in.nominal;
  Json s;
  s["id"] = e.id;
  s["status"] = e.status_string();
  const auto r = L.find(e.id);
  const Vec3d nominal = r ? L.element(*r).pose.position : e.pose.position;
  s["nominal"] = to_json(nominal);
  Json faults = Json::array();
  for (const auto& d : in.poses->diagnostics)
    if (std::find(d.sensors.begin(), d.sensors.end(), e.id) != d.sensors.end()) faults.push_back(d.kind_name());
  s["faults"] = faults;
  if (!e.ok()) return s;
  ++t->ok;
  s["est"] = to_json(e.pose.position);
  s["axes"] = Json::array();
  for (int k = 0; k < 3; ++k) s["axes"].push_back(to_json(Vec3d(e.pose.R.col(k))));
  Json c = Json::array();
  for (int a = 0; a < 3; ++a)
    for (int q = 0; q < 3; ++q) c.push_back(e.covariance(a, q));
  s["cov_pp"] = c;
  const double stdp = std::sqrt(std::max(0.0, e.covariance.block<3, 3>(0, 0).trace()));
  const double stdo = std::sqrt(std::max(0.0, e.covariance.block<3, 3>(3, 3).trace()));
  s["std_p"] = stdp;
  s["std_o"] = stdo;
  t->sp += stdp * stdp;
  t->so += stdo * stdo;
  if (e.calibration) s["calibration"] = calibration_json(e, L);
  const auto tr = in.truth ? in.truth->find(e.id) : std::nullopt;
  if (tr && tr->is_sensor()) {
    const Pose ta = Tinv.apply(in.truth->sensor(tr->sensor()).pose);  // truth in the estimate's frame
    s["truth_aligned"] = to_json(ta.position);
    const double errp = (ta.position - e.pose.position).norm();
    const double erro = rotation_angle(ta.R, e.pose.R);
    s["err_p"] = errp;
    s["err_o"] = erro;
    t->ep += errp * errp;
    t->eo += erro * erro;
  }
  return s;
}

std::string value_text(const Json& v) {
  if (v.is_string()) return v.get<std::string>();
  if (v.is_number_float()) return number(v.get<double>(), 4);
  return v.dump();
}

Json summary_rows(const ReportInput& in, const Totals& t) {
  const PosesFile& P = *in.poses;
  const Json S = run_summary_to_json(P.summary);
  Json summary = Json::array();
  summary.push_back({"method", P.method});
  summary.push_back({"frame", P.frame});
  summary.push_back({"sensors ok", std::to_string(t.ok) + " / " + std::to_string(P.sensors.size())});
  summary.push_back({"faults detected", std::to_string(P.diagnostics.size())});
  if (t.ok) {
    summary.push_back({"RMS reported position std", number(std::sqrt(t.sp / t.ok) * 1e6, 4) + " \u00b5m"});
    summary.push_back({"RMS reported orientation std", number(std::sqrt(t.so / t.ok) * 180 / kPi, 4) + " deg"});
    if (in.truth) {
      summary.push_back({"RMS position error (rigidly aligned)", number(std::sqrt(t.ep / t.ok) * 1e6, 4) + " \u00b5m"});
      summary.push_back({"RMS orientation error", number(std::sqrt(t.eo / t.ok) * 180 / kPi, 4) + " deg"});
    }
  }
  for (const char* k : {"chi2_per_dof", "model_mismatch", "covariance_inflation", "calibration", "bound_rms_position",
                        "bound_rms_position_known_calibration", "weak_modes", "iterations", "time_s", "gauge"})
    if (S.is_object() && S.contains(k)) summary.push_back({k, value_text(S[k])});
  std::function<void(const std::string&, const Json&)> add = [&](const std::string& k, const Json& v) {
    if (v.is_object()) {
      for (auto it = v.begin(); it != v.end(); ++it) add(k + ": " + it.key(), it.value());
    } else {
      summary.push_back({k, value_text(v)});
    }
  };
  for (auto it = in.extra.begin(); it != in.extra.end(); ++it) add(it.key(), it.value());
  return summary;
}

Json head_json(const PosesFile& P) {
  Json h = Json::array();
  for (const auto& c : P.head_coils) {
    if (!c.ok()) continue;
    h.push_back({{"id", c.id}, {"label", to_string(c.label)}, {"p", to_json(c.position)}, {"axis", to_json(c.axis)},
                 {"std", std::sqrt(c.position_covariance.trace())}});
  }
  return h;
}

Json head_frame_json(const PosesFile& P) {
  if (!P.device_to_head) return nullptr;
  const SE3 inv = P.device_to_head->inverse();  // head -> device: origin and axes in the device frame
  Json axes = Json::array();
  for (int k = 0; k < 3; ++k) axes.push_back(to_json(Vec3d(inv.R.col(k))));
  return Json{{"origin", to_json(inv.t)}, {"axes", axes}};
}

// The truth as the channels are labelled: a repaired swap (the poses report each channel
// where it really is) compares A's estimate with B's true pose, and B's with A's.
Layout truth_as_labelled(const Layout& truth, const PosesFile& P) {
  Layout out = truth;
  for (const auto& d : P.diagnostics) {
    if (d.kind != FaultKind::kSwapped || d.sensors.size() != 2) continue;
    const auto a = truth.find(d.sensors[0]), b = truth.find(d.sensors[1]);
    if (!a || !b || !a->is_sensor() || !b->is_sensor()) continue;
    out.set_pose(*a, truth.element(*b).pose);
    out.set_pose(*b, truth.element(*a).pose);
  }
  return out;
}

}  // namespace

std::string render_report(const ReportInput& given) {
  for (size_t i = 0; i < given.poses->sensors.size(); ++i) {
    const auto r = given.nominal->find(given.poses->sensors[i].id);
    if (!r || !r->is_sensor())
      throw InputError("poses: sensors[" + std::to_string(i) + "]: \"" + given.poses->sensors[i].id +
                       "\" is not a sensor of the layout");
  }
  ReportInput in = given;
  Layout labelled;
  if (given.truth) {
    labelled = truth_as_labelled(*given.truth, *given.poses);
    in.truth = &labelled;
  }
  const PosesFile& P = *in.poses;
  Json data;
  data["has_truth"] = in.truth != nullptr;
  const SE3 Tinv = truth_alignment(in).inverse();
  Totals t;
  Json sensors = Json::array();
  for (const auto& e : P.sensors) sensors.push_back(sensor_json(in, e, Tinv, &t));
  data["sensors"] = sensors;
  data["summary"] = summary_rows(in, t);
  data["diagnostics"] = Json::array();
  for (const auto& d : P.diagnostics) data["diagnostics"].push_back(diagnostic_to_json(d));
  data["mismatch"] = P.summary.model_mismatch();
  data["head_coils"] = head_json(P);
  data["head_frame"] = head_frame_json(P);
  data["subtitle"] = std::to_string(P.sensors.size()) + " sensors, method " + P.method +
                     (in.truth ? ", compared with the true layout" : "");
  std::string page = report_detail::kPage;
  std::string json = data.dump();
  replace_all(&json, "</", "<\\/");  // cannot close the script element
  replace_all(&page, "{{TITLE}}", html_escape(in.title));
  replace_all(&page, "{{DATA}}", json);
  return page;
}

void write_report(const std::string& path, const ReportInput& in) { write_text_file(path, render_report(in)); }

}  // namespace opmloc
