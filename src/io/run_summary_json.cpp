// The poses file's "summary" object (io/run_summary.h) as JSON, and back. The keys are
// the ones opmloc has always written; a file's keys this version cannot read are kept in
// RunSummary::other and merged back when it is written again.
#include <climits>
#include <cstdint>
#include <utility>

#include "io/poses_io.h"

namespace opmloc {

namespace {

// Each struct's keys, once: `v(key, member)` for every member written and read (the
// writer and the reader both walk these lists, so a key cannot be spelt two ways).
template <class S, class V>
void patent_fields(S& p, V&& v) {
  v("pairs_ok", p.pairs_ok);
  v("pairs_hemisphere_ambiguous", p.pairs_ambiguous);
  v("pairs_underdetermined", p.pairs_underdetermined);
  v("pairs_failed", p.pairs_failed);
  v("frames_placed", p.frames_placed);
  v("frames_total", p.frames_total);
  v("reference_frame", p.reference);
}

template <class S, class V>
void joint_fields(S& s, V&& v) {
  v("termination", s.termination);
  v("usable", s.usable);
  v("initial_cost", s.initial_cost);
  v("final_cost", s.final_cost);
  v("chi2", s.chi2);
  v("chi2_per_dof", s.chi2_per_dof);
  v("dof", s.dof);
  v("chi2_quantile_999", s.chi2_quantile);
  v("model_mismatch", s.model_mismatch);
  v("covariance_inflation", s.inflation);
  v("model_error", s.model_error);
  v("worst_sensors", s.worst);
  v("iterations", s.iterations);
  v("residuals", s.residuals);
  v("parameters", s.parameters);
  v("gauge", s.gauge);
  v("unit_weights", s.unit_weights);
}

template <class S, class V>
void fit_fields(S& f, V&& v) {
  v("chi2_per_dof", f.chi2_per_dof);
  v("model_mismatch", f.model_mismatch);
  v("covariance_inflation", f.covariance_inflation);
}

template <class S, class V>
void bound_fields(S& b, V&& v) {
  v("noise_density", b.noise_density);
  v("window", b.window);
  v("max_distance", b.max_distance);
  v("calibration", b.calibration);
  v("rms_position", b.rms_position);
  v("rms_orientation", b.rms_orientation);
  v("rms_sensing_axis", b.rms_sensing_axis);
  v("rms_gain", b.rms_gain);
  v("gauge", b.gauge);
}

template <class S, class V>
void demo_fields(S& c, V&& v) {
  v("rms_position_error", c.rms_position_error);
  v("rms_orientation_error", c.rms_orientation_error);
  v("crb_rms_position", c.crb_rms_position);
  v("crb_rms_orientation", c.crb_rms_orientation);
}

// The run's own keys; each written only when set (a string or list not empty, an optional
// holding a value).
template <class S, class V>
void run_fields(S& s, V&& v) {
  v("method", s.method);
  v("calibration", s.calibration);
  v("bound_rms_position", s.bound_rms_position);
  v("bound_rms_position_known_calibration", s.bound_rms_position_known_calibration);
  v("weak_modes", s.weak_modes);
  v("warnings", s.warnings);
  v("sensors_ok", s.sensors_ok);
  v("sensors_total", s.sensors_total);
  v("measurements", s.measurements);
  v("time_s", s.time_s);
}

bool is_set(const std::string& v) { return !v.empty(); }
bool is_set(const std::vector<std::string>& v) { return !v.empty(); }
template <class T>
bool is_set(const std::optional<T>& v) {
  return v.has_value();
}

template <class T>
Json value_json(const std::optional<T>& v) {
  return Json(*v);
}
template <class T>
Json value_json(const T& v) {
  return Json(v);
}
Json value_json(const std::vector<std::pair<std::string, double>>& worst) {
  Json a = Json::array();
  for (const auto& [id, v] : worst) a.push_back(Json{{"id", id}, {"chi2_per_residual", v}});
  return a;
}

// One struct as an object, through its field list.
template <class S, class Fields>
Json object_of(const S& s, Fields fields) {
  Json j = Json::object();
  fields(s, [&](const char* k, const auto& m) { j[k] = value_json(m); });
  return j;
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
  const auto patent = [](const PatentSummary& p) {
    Json o = object_of(p, [](const auto& x, auto&& v) { patent_fields(x, v); });
    o["time_s"] = p.seconds;
    return o;
  };
  if (s.patent && !s.joint) merge_into(&j, patent(*s.patent));
  if (s.joint) {
    j = object_of(*s.joint, [](const auto& x, auto&& v) { joint_fields(x, v); });
    if (s.patent) j["initialisation"] = patent(*s.patent);
  }
  if (s.patent_fit) merge_into(&j, object_of(*s.patent_fit, [](const auto& x, auto&& v) { fit_fields(x, v); }));
  if (s.bound) merge_into(&j, object_of(*s.bound, [](const auto& x, auto&& v) { bound_fields(x, v); }));
  run_fields(s, [&](const char* k, const auto& m) {
    if (is_set(m)) j[k] = value_json(m);
  });
  if (s.demo) j["demo"] = object_of(*s.demo, [](const auto& x, auto&& v) { demo_fields(x, v); });
  for (const std::string& key : s.absent) {  // keys the file read did not have
    const Json::json_pointer ptr(key);
    if (!ptr.empty() && j.contains(ptr)) j.at(ptr.parent_pointer()).erase(ptr.back());
  }
  if (!s.other.empty()) {
    const Json o = parse_json_text(s.other, "summary");
    if (!o.is_object()) return o;  // a file's summary that was not an object, kept as it was
    merge_into(&j, o);
  }
  return j;
}

namespace {

// Takes the keys it can read out of an object; what is left is what it could not.
// `absent` collects (as JSON pointers below `path`) the keys a struct has and the object
// did not: the writer leaves them out again instead of inventing their defaults.
class KeyTaker {
 public:
  KeyTaker(Json j, std::string path, std::vector<std::string>* absent)
      : rest_(std::move(j)), path_(std::move(path)), absent_(absent) {}
  bool has(const char* k) const { return rest_.contains(k); }
  void note_absent(const char* k) { absent_->push_back(path_ + "/" + k); }
  const std::string& path() const { return path_; }
  std::vector<std::string>* absent() { return absent_; }
  /// An empty string or list: a run's key holding it is left in `other` (the writer
  /// would not write it back).
  bool holds_empty(const char* k) const {
    return has(k) && ((rest_[k].is_string() && rest_[k].get_ref<const std::string&>().empty()) ||
                      (rest_[k].is_array() && rest_[k].empty()));
  }
  // A double only from a JSON float, an int only from an integer in its range: anything
  // else stays in `other`, to be written back as it was.
  bool take(const char* k, double* v) { return take_if(k, &Json::is_number_float, v); }
  bool take(const char* k, int* v) {
    if (!has(k) || !rest_[k].is_number_integer()) return false;
    const bool fits = rest_[k].is_number_unsigned() ? rest_[k].get<std::uint64_t>() <= INT_MAX
                                                     : rest_[k].get<std::int64_t>() >= INT_MIN &&
                                                           rest_[k].get<std::int64_t>() <= INT_MAX;
    return fits && take_if(k, &Json::is_number_integer, v);
  }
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
  bool take(const char* k, std::vector<std::pair<std::string, double>>* v) {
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
  std::string path_;
  std::vector<std::string>* absent_;
};

// A struct's members taken out of an object through its field list.
template <class S, class Fields>
S taken(KeyTaker* t, Fields fields) {
  S s;
  fields(s, [&](const char* k, auto& m) {
    if (!t->has(k))
      t->note_absent(k);
    else
      t->take(k, &m);
  });
  return s;
}

// A nested object read whole or not at all (left in `other`): "initialisation", "demo".
template <class F>
void take_nested(KeyTaker* t, const char* key, F&& read) {
  if (!t->has(key) || !t->rest()[key].is_object()) return;
  KeyTaker inner(t->rest()[key], t->path() + "/" + key, t->absent());
  read(&inner);
  if (inner.rest().empty())
    t->rest().erase(key);
  else
    t->rest()[key] = inner.rest();
}

void take_patent_or_joint(KeyTaker* t, RunSummary* s) {
  if (t->has("termination")) {
    s->joint = taken<JointSummary>(t, [](auto& x, auto&& v) { joint_fields(x, v); });
    take_nested(t, "initialisation", [&](KeyTaker* in) {
      s->patent = taken<PatentSummary>(in, [](auto& x, auto&& v) { patent_fields(x, v); });
      if (!in->take("time_s", &s->patent->seconds) && !in->has("time_s")) in->note_absent("time_s");
    });
  } else if (t->has("pairs_ok")) {
    s->patent = taken<PatentSummary>(t, [](auto& x, auto&& v) { patent_fields(x, v); });
    if (t->has("chi2_per_dof")) s->patent_fit = taken<FitConsistency>(t, [](auto& x, auto&& v) { fit_fields(x, v); });
  }
}

}  // namespace

RunSummary run_summary_from_json(const Json& j) {
  RunSummary s;
  if (!j.is_object()) {
    s.other = j.dump();
    return s;
  }
  KeyTaker t(j, "", &s.absent);
  take_patent_or_joint(&t, &s);
  if (t.has("noise_density")) s.bound = taken<BoundSummary>(&t, [](auto& x, auto&& v) { bound_fields(x, v); });
  run_fields(s, [&](const char* k, auto& m) {
    if (!t.holds_empty(k)) t.take(k, &m);
  });
  if (s.patent && !s.joint && !t.has("time_s") && !s.time_s) s.absent.push_back("/time_s");
  if (s.patent && !s.joint && s.time_s) s.patent->seconds = *s.time_s;
  if (s.joint && s.time_s) s.joint->seconds = *s.time_s - (s.patent ? s.patent->seconds : 0.0);
  take_nested(&t, "demo",
              [&](KeyTaker* in) { s.demo = taken<TruthCheck>(in, [](auto& x, auto&& v) { demo_fields(x, v); }); });
  t.take("opmloc_version", &s.opmloc_version);
  if (!t.rest().empty()) s.other = t.rest().dump();
  return s;
}

}  // namespace opmloc
