// The poses file's "summary" object (io/run_summary.h) as JSON, and back. The keys are
// the ones opmloc has always written; a file's keys this version cannot read are kept in
// RunSummary::other and merged back when it is written again.
#include <utility>

#include "io/poses_io.h"

namespace opmloc {

namespace {

Json patent_json(const PatentSummary& s) {
  return Json{{"pairs_ok", s.pairs_ok},
              {"pairs_hemisphere_ambiguous", s.pairs_ambiguous},
              {"pairs_underdetermined", s.pairs_underdetermined},
              {"pairs_failed", s.pairs_failed},
              {"frames_placed", s.frames_placed},
              {"frames_total", s.frames_total},
              {"reference_frame", s.reference},
              {"time_s", s.seconds}};
}

Json joint_json(const JointSummary& s) {
  Json worst = Json::array();
  for (const auto& [id, v] : s.worst) worst.push_back(Json{{"id", id}, {"chi2_per_residual", v}});
  return Json{{"termination", s.termination},
              {"usable", s.usable},
              {"initial_cost", s.initial_cost},
              {"final_cost", s.final_cost},
              {"chi2", s.chi2},
              {"chi2_per_dof", s.chi2_per_dof},
              {"dof", s.dof},
              {"chi2_quantile_999", s.chi2_quantile},
              {"model_mismatch", s.model_mismatch},
              {"covariance_inflation", s.inflation},
              {"model_error", s.model_error},
              {"worst_sensors", worst},
              {"iterations", s.iterations},
              {"residuals", s.residuals},
              {"parameters", s.parameters},
              {"gauge", s.gauge},
              {"unit_weights", s.unit_weights}};
}

Json bound_json(const BoundSummary& b) {
  return Json{{"noise_density", b.noise_density}, {"window", b.window},   {"max_distance", b.max_distance},
              {"calibration", b.calibration},     {"rms_position", b.rms_position},
              {"rms_orientation", b.rms_orientation}, {"rms_sensing_axis", b.rms_sensing_axis},
              {"rms_gain", b.rms_gain},           {"gauge", b.gauge}};
}

// src's keys into dst, objects merged key by key (nothing deleted, unlike a merge patch).
void merge_into(Json* dst, const Json& src) {
  for (auto it = src.begin(); it != src.end(); ++it) {
    Json& d = (*dst)[it.key()];
    if (d.is_object() && it.value().is_object())
      merge_into(&d, it.value());
    else
      d = it.value();
  }
}

}  // namespace

Json run_summary_to_json(const RunSummary& s) {
  Json j = Json::object();
  if (s.patent && !s.joint) merge_into(&j, patent_json(*s.patent));
  if (s.joint) {
    j = joint_json(*s.joint);
    if (s.patent) j["initialisation"] = patent_json(*s.patent);
  }
  if (s.patent_fit)
    merge_into(&j, Json{{"chi2_per_dof", s.patent_fit->chi2_per_dof},
                        {"model_mismatch", s.patent_fit->model_mismatch},
                        {"covariance_inflation", s.patent_fit->covariance_inflation}});
  if (s.bound) merge_into(&j, bound_json(*s.bound));
  if (!s.method.empty()) j["method"] = s.method;
  if (!s.calibration.empty()) j["calibration"] = s.calibration;
  if (s.bound_rms_position) j["bound_rms_position"] = *s.bound_rms_position;
  if (s.bound_rms_position_known_calibration)
    j["bound_rms_position_known_calibration"] = *s.bound_rms_position_known_calibration;
  if (!s.weak_modes.empty()) j["weak_modes"] = s.weak_modes;
  if (!s.warnings.empty()) j["warnings"] = s.warnings;
  if (s.sensors_ok) j["sensors_ok"] = *s.sensors_ok;
  if (s.sensors_total) j["sensors_total"] = *s.sensors_total;
  if (s.measurements) j["measurements"] = *s.measurements;
  if (s.time_s) j["time_s"] = *s.time_s;
  if (s.demo)
    j["demo"] = Json{{"rms_position_error", s.demo->rms_position_error},
                     {"rms_orientation_error", s.demo->rms_orientation_error},
                     {"crb_rms_position", s.demo->crb_rms_position},
                     {"crb_rms_orientation", s.demo->crb_rms_orientation}};
  if (!s.other.empty()) {
    const Json o = parse_json_text(s.other, "summary");
    if (!o.is_object()) return o;  // a file's summary that was not an object, kept as it was
    merge_into(&j, o);
  }
  return j;
}

namespace {

// Takes the keys it can read out of an object; what is left is what it could not.
class KeyTaker {
 public:
  explicit KeyTaker(Json j) : rest_(std::move(j)) {}
  bool has(const char* k) const { return rest_.contains(k); }
  bool take(const char* k, double* v) { return take_if(k, &Json::is_number, v); }
  bool take(const char* k, int* v) { return take_if(k, &Json::is_number_integer, v); }
  bool take(const char* k, bool* v) { return take_if(k, &Json::is_boolean, v); }
  bool take(const char* k, std::string* v) { return take_if(k, &Json::is_string, v); }
  bool take(const char* k, std::vector<std::string>* v) {
    if (!has(k) || !rest_[k].is_array()) return false;
    for (const Json& e : rest_[k])
      if (!e.is_string()) return false;
    *v = rest_[k].get<std::vector<std::string>>();
    rest_.erase(k);
    return true;
  }
  template <class T>
  bool take(const char* k, std::optional<T>* v) {
    T t{};
    if (!take(k, &t)) return false;
    *v = t;
    return true;
  }
  bool take_worst(const char* k, std::vector<std::pair<std::string, double>>* v) {
    if (!has(k) || !rest_[k].is_array()) return false;
    std::vector<std::pair<std::string, double>> out;
    for (const Json& e : rest_[k]) {
      if (!e.is_object() || e.size() != 2 || !e.contains("id") || !e["id"].is_string() ||
          !e.contains("chi2_per_residual") || !e["chi2_per_residual"].is_number())
        return false;
      out.emplace_back(e["id"].get<std::string>(), e["chi2_per_residual"].get<double>());
    }
    *v = std::move(out);
    rest_.erase(k);
    return true;
  }
  Json& rest() { return rest_; }

 private:
  template <class T>
  bool take_if(const char* k, bool (Json::*is)() const noexcept, T* v) {
    if (!has(k) || !(rest_[k].*is)()) return false;
    *v = rest_[k].get<T>();
    rest_.erase(k);
    return true;
  }
  Json rest_;
};

PatentSummary take_patent(KeyTaker* t) {
  PatentSummary p;
  t->take("pairs_ok", &p.pairs_ok);
  t->take("pairs_hemisphere_ambiguous", &p.pairs_ambiguous);
  t->take("pairs_underdetermined", &p.pairs_underdetermined);
  t->take("pairs_failed", &p.pairs_failed);
  t->take("frames_placed", &p.frames_placed);
  t->take("frames_total", &p.frames_total);
  t->take("reference_frame", &p.reference);
  return p;
}

JointSummary take_joint(KeyTaker* t) {
  JointSummary s;
  t->take("termination", &s.termination);
  t->take("usable", &s.usable);
  t->take("initial_cost", &s.initial_cost);
  t->take("final_cost", &s.final_cost);
  t->take("chi2", &s.chi2);
  t->take("chi2_per_dof", &s.chi2_per_dof);
  t->take("dof", &s.dof);
  t->take("chi2_quantile_999", &s.chi2_quantile);
  t->take("model_mismatch", &s.model_mismatch);
  t->take("covariance_inflation", &s.inflation);
  t->take("model_error", &s.model_error);
  t->take_worst("worst_sensors", &s.worst);
  t->take("iterations", &s.iterations);
  t->take("residuals", &s.residuals);
  t->take("parameters", &s.parameters);
  t->take("gauge", &s.gauge);
  t->take("unit_weights", &s.unit_weights);
  return s;
}

BoundSummary take_bound(KeyTaker* t) {
  BoundSummary b;
  t->take("noise_density", &b.noise_density);
  t->take("window", &b.window);
  t->take("max_distance", &b.max_distance);
  t->take("calibration", &b.calibration);
  t->take("rms_position", &b.rms_position);
  t->take("rms_orientation", &b.rms_orientation);
  t->take("rms_sensing_axis", &b.rms_sensing_axis);
  t->take("rms_gain", &b.rms_gain);
  t->take("gauge", &b.gauge);
  return b;
}

// A nested object read whole or not at all (left in `other`): "initialisation", "demo".
template <class F>
void take_nested(KeyTaker* t, const char* key, F&& read) {
  if (!t->has(key) || !t->rest()[key].is_object()) return;
  KeyTaker inner(t->rest()[key]);
  read(&inner);
  if (inner.rest().empty())
    t->rest().erase(key);
  else
    t->rest()[key] = inner.rest();
}

void take_patent_or_joint(KeyTaker* t, RunSummary* s) {
  if (t->has("termination")) {
    s->joint = take_joint(t);
    take_nested(t, "initialisation", [&](KeyTaker* in) {
      s->patent = take_patent(in);
      in->take("time_s", &s->patent->seconds);
    });
  } else if (t->has("pairs_ok")) {
    s->patent = take_patent(t);
    if (t->has("chi2_per_dof")) {
      FitConsistency f;
      t->take("chi2_per_dof", &f.chi2_per_dof);
      t->take("model_mismatch", &f.model_mismatch);
      t->take("covariance_inflation", &f.covariance_inflation);
      s->patent_fit = f;
    }
  }
}

}  // namespace

RunSummary run_summary_from_json(const Json& j) {
  RunSummary s;
  if (!j.is_object()) {
    s.other = j.dump();
    return s;
  }
  KeyTaker t(j);
  take_patent_or_joint(&t, &s);
  if (t.has("noise_density")) s.bound = take_bound(&t);
  t.take("method", &s.method);
  t.take("calibration", &s.calibration);
  t.take("bound_rms_position", &s.bound_rms_position);
  t.take("bound_rms_position_known_calibration", &s.bound_rms_position_known_calibration);
  t.take("weak_modes", &s.weak_modes);
  t.take("warnings", &s.warnings);
  t.take("sensors_ok", &s.sensors_ok);
  t.take("sensors_total", &s.sensors_total);
  t.take("measurements", &s.measurements);
  t.take("time_s", &s.time_s);
  if (s.patent && !s.joint && s.time_s) s.patent->seconds = *s.time_s;
  if (s.joint && s.time_s) s.joint->seconds = *s.time_s - (s.patent ? s.patent->seconds : 0.0);
  take_nested(&t, "demo", [&](KeyTaker* in) {
    TruthCheck c;
    in->take("rms_position_error", &c.rms_position_error);
    in->take("rms_orientation_error", &c.rms_orientation_error);
    in->take("crb_rms_position", &c.crb_rms_position);
    in->take("crb_rms_orientation", &c.crb_rms_orientation);
    s.demo = c;
  });
  t.take("opmloc_version", &s.opmloc_version);
  if (!t.rest().empty()) s.other = t.rest().dump();
  return s;
}

}  // namespace opmloc
