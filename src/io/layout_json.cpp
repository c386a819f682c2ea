// opmloc/io/layout_json.cpp — opmloc.layout/1 to and from the domain model (io/layout.h).
#include "io/layout_json.h"

#include <algorithm>
#include <cmath>
#include <iostream>
#include <set>
#include <sstream>

#include <Eigen/LU>

namespace opmloc {

namespace {

constexpr double kUnitTolerance = 1e-6;  // unit vectors and orthonormal axes
constexpr size_t kMaxIdLength = 256;      // ids and channel names (TSV, MAT and FIF writers)
// What a physical quantity of a layout may be (beyond: an input error, not a NaN later).
constexpr double kMaxCoilRadius = 1.0;    // m
constexpr double kMaxMoment = 1e3;        // A m^2
constexpr double kMaxTurns = 1e6;
constexpr double kMaxCurrent = 100.0;     // A
constexpr double kMaxPosition = 10.0;     // m from the frame's origin
constexpr double kMaxGain = 1e6;
constexpr double kMaxLinearRange = 1.0;   // T

Vec3d bounded_position(const JsonCursor& c) {
  const Vec3d p = c.vec3();
  if (p.norm() > kMaxPosition) c.fail("a position more than 10 m from the frame's origin");
  return p;
}

Vec3d unit_vec3(const JsonCursor& c) {
  const Vec3d v = c.vec3();
  if (std::abs(v.norm() - 1.0) > kUnitTolerance) {
    std::ostringstream os;
    os << "not a unit vector (norm " << v.norm() << ")";
    c.fail(os.str());
  }
  return v;
}

/// Ids and channel names go into TSV, MAT and FIF files: printable, no tab or newline.
std::string parse_name(const JsonCursor& c, const char* what) {
  const std::string s = c.string();
  if (s.empty()) c.fail(std::string("empty ") + what);
  if (s.size() > kMaxIdLength)
    c.fail(std::string(what) + " longer than " + std::to_string(kMaxIdLength) + " characters");
  for (unsigned char ch : s) {
    if (ch < 0x20 || ch == 0x7f) c.fail(std::string(what) + " contains a control character (tab, newline, ...)");
    if (ch >= 0x80) c.fail(std::string(what) + " contains a non-ASCII character (the MAT and FIF writers take ASCII names)");
  }
  return s;
}

Coil parse_coil(const JsonCursor& c, bool axis_required) {
  Coil coil;
  if (axis_required || c.has("axis")) coil.axis = unit_vec3(c.at("axis"));
  const std::string type = c.at("type").string();
  if (type == "dipole") {
    coil.type = CoilType::kDipole;
    coil.moment = c.at("moment").number_in(0, kMaxMoment, "A m^2", true);
  } else if (type == "loop" || type == "helmholtz") {
    coil.type = type == "loop" ? CoilType::kLoop : CoilType::kHelmholtz;
    coil.radius = c.at("radius").number_in(0, kMaxCoilRadius, "m", true);
  } else {
    c.at("type").fail("unknown coil type \"" + type + "\" (expected dipole, loop or helmholtz)");
  }
  if (c.has("turns")) coil.turns = c.at("turns").number_in(0, kMaxTurns, "turns", true);
  if (c.has("current")) {
    coil.current = c.at("current").number_in(-kMaxCurrent, kMaxCurrent, "A");
    if (coil.current == 0.0) c.at("current").fail("must be non-zero");
  }
  if (c.has("offset")) {
    coil.offset = c.at("offset").vec3();
    if (coil.offset.norm() > kMaxCoilRadius) c.at("offset").fail("a coil more than 1 m from its sensor's centre");
  }
  return coil;
}

Tolerances parse_tolerances(const JsonCursor& c) {
  Tolerances t;
  auto get = [&](const char* key, double scale, double* out) {
    if (!c.has(key)) return;
    const double v = c.at(key).number();
    if (v < 0) c.at(key).fail("must be non-negative");
    *out = v * scale;
  };
  get("gain", 1.0, &t.gain);
  get("moment", 1.0, &t.moment);
  get("axis_deg", kPi / 180.0, &t.axis);
  get("coil_axis_deg", kPi / 180.0, &t.coil_axis);
  if (t.gain > 0.5 || t.moment > 0.5) c.fail("relative gain and moment tolerances above 0.5 are not a calibration");
  if (t.axis > 0.5 || t.coil_axis > 0.5) c.fail("axis tolerances above ~30 degrees are not a calibration");
  return t;
}

constexpr size_t kMaxCellPoints = 1000;

/// sensor_model.cell: {"points": [[x,y,z], ...] (m, sensor frame), "weights": [...]}, or
/// {"mne_coil_type": 8001 | 8002 | 8101 | 8201} for MNE's reference cell of that type.
std::shared_ptr<const Cell> parse_cell(const JsonCursor& c) {
  if (!c.json().is_object()) c.fail("expected an object {\"points\": [...], \"weights\": [...]}");
  if (c.has("mne_coil_type")) {
    if (c.has("points") || c.has("weights")) c.fail("give either points and weights or mne_coil_type, not both");
    const double t = c.at("mne_coil_type").number();
    auto cell = t == std::floor(t) && std::abs(t) < 1e6 ? mne_reference_cell(static_cast<int>(t)) : nullptr;
    if (!cell) c.at("mne_coil_type").fail("no reference cell for this coil type (expected 8001, 8002, 8101 or 8201)");
    return cell;
  }
  const JsonCursor pc = c.at("points");
  const size_t n = pc.array_size(1, kMaxCellPoints);
  std::vector<Vec3d> points;
  for (size_t k = 0; k < n; ++k) {
    points.push_back(pc.at(k).vec3());
    if (points.back().norm() >= kMaxCellRadius)
      pc.at(k).fail("a cell point 1 cm or more from the sensor's origin (points are in metres)");
  }
  const JsonCursor wc = c.at("weights");
  if (wc.array_size() != n)
    wc.fail("expected " + std::to_string(n) + " weights (one per point), got " + std::to_string(wc.array_size()));
  std::vector<double> weights;
  double sum = 0.0;
  for (size_t k = 0; k < n; ++k) {
    weights.push_back(wc.at(k).number());
    if (weights.back() < 0) wc.at(k).fail("a negative weight (the cell reads a weighted mean of the field)");
    sum += weights.back();
  }
  if (!(sum > 0) || !std::isfinite(sum)) wc.fail("the weights must sum to a finite number > 0");
  return make_cell(std::move(points), std::move(weights));
}

void parse_model_extras(const JsonCursor& c, SensorModel* m) {
  if (c.has("tolerances")) m->tolerances = parse_tolerances(c.at("tolerances"));
  if (c.has("feedback")) {
    const std::string f = c.at("feedback").string();
    if (f == "closed_loop") {
      m->feedback = Feedback::kClosedLoop;
    } else if (f != "open_loop") {
      c.at("feedback").fail("expected \"open_loop\" or \"closed_loop\", got \"" + f + "\"");
    }
  }
  if (c.has("coil_type")) {
    const double v = c.at("coil_type").number();
    if (v != std::floor(v) || v < 0 || v > 1e6) c.at("coil_type").fail("expected an integer");
    m->coil_type = static_cast<int>(v);
  }
  if (c.has("linear_range")) m->linear_range = c.at("linear_range").number_in(0, kMaxLinearRange, "T", true);
  if (c.has("cell")) m->cell = parse_cell(c.at("cell"));
}

void check_closed_loop(const JsonCursor& c, const SensorModel& m) {
  if (m.feedback != Feedback::kClosedLoop) return;
  if (m.m() == 0) c.at("feedback").fail("closed loop needs coils to null the field with");
  for (const auto& coil : m.coils)
    if (!coil.finite()) c.at("feedback").fail("closed loop needs coils of finite size (loop, helmholtz)");
}

SensorModel parse_model(const JsonCursor& c, bool need_axes, const SensorModel* inherit) {
  SensorModel m;
  if (inherit) {  // a sensor's own model inherits what it does not say (tolerances, feedback)
    m.tolerances = inherit->tolerances;
    m.feedback = inherit->feedback;
    m.coil_type = inherit->coil_type;
    m.linear_range = inherit->linear_range;
    m.cell = inherit->cell;
  }
  if (need_axes || c.has("measure_axes")) {
    const JsonCursor axes = c.at("measure_axes");
    const size_t n = axes.array_size(1, 3);
    for (size_t i = 0; i < n; ++i) m.measure_axes.push_back(unit_vec3(axes.at(i)));
  }
  const JsonCursor coils = c.at("coils");
  const size_t k = coils.array_size(0, 3);
  for (size_t i = 0; i < k; ++i) m.coils.push_back(parse_coil(coils.at(i), true));
  parse_model_extras(c, &m);
  check_closed_loop(c, m);
  return m;
}

Pose parse_pose(const JsonCursor& c) {
  Pose p;
  p.position = bounded_position(c.at("position"));
  const JsonCursor axes = c.at("axes");
  axes.array_size(3, 3);
  for (int i = 0; i < 3; ++i) p.R.col(i) = axes.at(i).vec3();
  const double err = (p.R.transpose() * p.R - Mat3d::Identity()).cwiseAbs().maxCoeff();
  if (err > kUnitTolerance) {
    std::ostringstream os;
    os << "axes are not orthonormal (max |R^T R - I| = " << err << ", tolerance 1e-6)";
    axes.fail(os.str());
  }
  if (p.R.determinant() < 0) axes.fail("axes are not right-handed (x cross y != z)");
  return p;
}

std::string parse_id(const JsonCursor& c, std::set<std::string>* seen) {
  const JsonCursor idc = c.at("id");
  const std::string id = parse_name(idc, "id");
  if (!seen->insert(id).second) idc.fail("duplicate id \"" + id + "\"");
  return id;
}

Element parse_sensor(const JsonCursor& s, const SensorModel& def, std::set<std::string>* seen,
                     std::set<std::string>* channel_names) {
  Element e;
  e.kind = ElementKind::kSensor;
  e.id = parse_id(s, seen);
  e.pose = parse_pose(s);
  e.has_own_model = s.has("model");
  e.model = e.has_own_model ? parse_model(s.at("model"), true, &def) : def;
  e.gains.assign(e.model.n(), 1.0);
  if (s.has("gains")) {
    const JsonCursor g = s.at("gains");
    g.array_size(e.model.n(), e.model.n());
    for (int a = 0; a < e.model.n(); ++a) e.gains[a] = g.at(a).number_in(0, kMaxGain, "", true);
  }
  if (s.has("channels")) {
    const JsonCursor ch = s.at("channels");
    ch.array_size(e.model.n(), e.model.n());
    for (int a = 0; a < e.model.n(); ++a) {
      e.channels.push_back(parse_name(ch.at(a), "channel name"));
      if (!channel_names->insert(e.channels.back()).second)
        ch.at(a).fail("duplicate channel name \"" + e.channels.back() + "\"");
    }
  }
  return e;
}

Element parse_source(const JsonCursor& s, std::set<std::string>* seen) {
  Element e;
  e.kind = ElementKind::kFixedSource;
  e.id = parse_id(s, seen);
  e.pose = parse_pose(s);
  e.model = parse_model(s, false, nullptr);
  if (e.model.m() == 0) s.at("coils").fail("a fixed source needs at least one coil");
  return e;
}

Element parse_head_coil(const JsonCursor& s, std::set<std::string>* seen) {
  Element e;
  e.kind = ElementKind::kHeadCoil;
  e.id = parse_id(s, seen);
  e.pose.position = bounded_position(s.at("position"));
  const JsonCursor coils = s.at("coils");
  coils.array_size(1, 1);
  e.model.coils.push_back(parse_coil(coils.at(0), false));
  if (s.has("tolerances")) e.model.tolerances = parse_tolerances(s.at("tolerances"));
  if (s.has("label")) {
    const std::string l = s.at("label").string();
    if (l == "nasion") e.label = Fiducial::kNasion;
    else if (l == "lpa") e.label = Fiducial::kLpa;
    else if (l == "rpa") e.label = Fiducial::kRpa;
    else s.at("label").fail("expected \"nasion\", \"lpa\" or \"rpa\", got \"" + l + "\"");
  }
  return e;
}

// ---- keys opmloc does not know: a warning each, never silence ----
using KeySet = std::initializer_list<const char*>;
const KeySet kModelKeys = {"measure_axes", "coils", "tolerances", "feedback", "coil_type", "linear_range", "cell"};
const KeySet kCoilKeys = {"axis", "type", "moment", "radius", "turns", "current", "offset"};
const KeySet kToleranceKeys = {"gain", "moment", "axis_deg", "coil_axis_deg"};
const KeySet kCellKeys = {"points", "weights", "mne_coil_type"};

void unknown_in(const Json& j, const std::string& path, KeySet known, std::vector<std::string>* out) {
  if (!j.is_object()) return;
  for (auto it = j.begin(); it != j.end(); ++it) {
    bool ok = false;
    for (const char* k : known) ok = ok || it.key() == k;
    if (!ok) out->push_back((path.empty() ? "" : path + ".") + it.key());
  }
}

template <class F>
void each(const Json& j, const std::string& key, const std::string& path, F f) {
  if (!j.is_object() || !j.contains(key) || !j[key].is_array()) return;
  for (size_t i = 0; i < j[key].size(); ++i) f(j[key][i], path + key + "[" + std::to_string(i) + "]");
}

void unknown_model_keys(const Json& m, const std::string& path, KeySet known, std::vector<std::string>* out) {
  unknown_in(m, path, known, out);
  if (!m.is_object()) return;
  each(m, "coils", path + ".", [&](const Json& c, const std::string& p) { unknown_in(c, p, kCoilKeys, out); });
  if (m.contains("tolerances")) unknown_in(m["tolerances"], path + ".tolerances", kToleranceKeys, out);
  if (m.contains("cell")) unknown_in(m["cell"], path + ".cell", kCellKeys, out);
}

}  // namespace

std::vector<std::string> unknown_layout_keys(const Json& j) {
  std::vector<std::string> out;
  unknown_in(j, "", {"format", "units", "frame", "sensor_model", "sensors", "sources", "head_coils"}, &out);
  if (!j.is_object()) return out;
  if (j.contains("sensor_model")) unknown_model_keys(j["sensor_model"], "sensor_model", kModelKeys, &out);
  each(j, "sensors", "", [&](const Json& s, const std::string& p) {
    unknown_in(s, p, {"id", "position", "axes", "model", "gains", "channels"}, &out);
    if (s.is_object() && s.contains("model")) unknown_model_keys(s["model"], p + ".model", kModelKeys, &out);
  });
  each(j, "sources", "", [&](const Json& s, const std::string& p) {
    unknown_model_keys(s, p, {"id", "position", "axes", "coils", "measure_axes", "tolerances", "feedback",
                              "coil_type", "linear_range", "cell"}, &out);
  });
  each(j, "head_coils", "", [&](const Json& s, const std::string& p) {
    unknown_model_keys(s, p, {"id", "position", "coils", "tolerances", "label"}, &out);
  });
  return out;
}

void warn_unknown_layout_keys(const Json& j, const std::string& file) {
  const std::vector<std::string> keys = unknown_layout_keys(j);
  const size_t shown = std::min<size_t>(keys.size(), 10);
  for (size_t i = 0; i < shown; ++i)
    std::cerr << "warning: " << file << ": " << keys[i] << ": unknown key, ignored\n";
  if (keys.size() > shown)
    std::cerr << "warning: " << file << ": " << keys.size() - shown << " more unknown keys, ignored\n";
}


Layout parse_layout(const Json& j, const std::string& file) {
  const JsonCursor root(j, file);
  if (!j.is_object()) root.fail("expected a JSON object");
  const std::string format = root.at("format").string();  // another kind of file: one line, no warnings
  if (format != "opmloc.layout/1") {
    root.at("format").fail("expected \"opmloc.layout/1\", got \"" + format + "\"");
  }
  warn_unknown_layout_keys(j, file);
  // "units": "SI" (as the contract's example files say); anything else would be misread.
  if (root.has("units") && root.at("units").string() != "SI")
    root.at("units").fail("opmloc reads SI units only (m, T, A, A m^2, s, rad), got \"" + root.at("units").string() + "\"");
  Layout L;
  if (root.has("frame")) L.frame = root.at("frame").string();
  L.default_model = parse_model(root.at("sensor_model"), true, nullptr);
  std::set<std::string> seen, channel_names;
  const JsonCursor sensors = root.at("sensors");
  const size_t ns = sensors.array_size();
  if (ns == 0) sensors.fail("no sensors");
  for (size_t i = 0; i < ns; ++i) L.add(parse_sensor(sensors.at(i), L.default_model, &seen, &channel_names));
  if (root.has("sources")) {
    const JsonCursor src = root.at("sources");
    for (size_t i = 0; i < src.array_size(); ++i) L.add(parse_source(src.at(i), &seen));
  }
  if (root.has("head_coils")) {
    const JsonCursor hc = root.at("head_coils");
    std::set<Fiducial> labels;
    for (size_t i = 0; i < hc.array_size(); ++i) {
      Element e = parse_head_coil(hc.at(i), &seen);
      if (e.label != Fiducial::kNone && !labels.insert(e.label).second)
        hc.at(i).at("label").fail(std::string("two head coils labelled \"") + to_string(e.label) + "\"");
      L.add(std::move(e));
    }
  }
  return L;
}

Layout read_layout(const std::string& path) { return parse_layout(read_json_file(path), path); }

namespace {
Json coil_to_json(const Coil& c) {
  Json j;
  j["axis"] = to_json(c.axis);
  switch (c.type) {
    case CoilType::kDipole: j["type"] = "dipole"; j["moment"] = c.moment; break;
    case CoilType::kLoop: j["type"] = "loop"; j["radius"] = c.radius; break;
    case CoilType::kHelmholtz: j["type"] = "helmholtz"; j["radius"] = c.radius; break;
  }
  j["turns"] = c.turns;
  j["current"] = c.current;
  if (!c.offset.isZero(0.0)) j["offset"] = to_json(c.offset);
  return j;
}
Json tolerances_to_json(const Tolerances& t) {
  return Json{{"gain", t.gain}, {"moment", t.moment}, {"axis_deg", t.axis * 180.0 / kPi},
              {"coil_axis_deg", t.coil_axis * 180.0 / kPi}};
}
Json model_to_json(const SensorModel& m) {
  Json j;
  if (m.n() > 0) {
    j["measure_axes"] = Json::array();
    for (const auto& a : m.measure_axes) j["measure_axes"].push_back(to_json(a));
  }
  j["coils"] = Json::array();
  for (const auto& c : m.coils) j["coils"].push_back(coil_to_json(c));
  if (m.tolerances.any()) j["tolerances"] = tolerances_to_json(m.tolerances);
  if (m.feedback == Feedback::kClosedLoop) j["feedback"] = "closed_loop";
  if (m.coil_type) j["coil_type"] = *m.coil_type;
  if (m.linear_range) j["linear_range"] = *m.linear_range;
  if (m.cell) {
    Json points = Json::array();
    for (const auto& p : m.cell->exact.points) points.push_back(to_json(p));
    j["cell"] = Json{{"points", points}, {"weights", m.cell->exact.weights}};
  }
  return j;
}
bool same_model(const SensorModel& a, const SensorModel& b) {
  return model_to_json(a) == model_to_json(b);
}
Json pose_fields(const Element& e, Json j) {
  j["id"] = e.id;
  j["position"] = to_json(e.pose.position);
  j["axes"] = Json::array();
  for (int i = 0; i < 3; ++i) j["axes"].push_back(to_json(Vec3d(e.pose.R.col(i))));
  return j;
}
}  // namespace

Json layout_to_json(const Layout& L) {
  Json j;
  j["format"] = "opmloc.layout/1";
  j["frame"] = L.frame;
  j["sensor_model"] = model_to_json(L.default_model);
  j["sensors"] = Json::array();
  for (const auto& e : L.sensors()) {
    Json s = pose_fields(e, Json::object());
    if (!same_model(e.model, L.default_model)) s["model"] = model_to_json(e.model);
    bool unit = true;
    for (double g : e.gains) unit = unit && g == 1.0;
    if (!unit) s["gains"] = e.gains;
    if (!e.channels.empty()) s["channels"] = e.channels;
    j["sensors"].push_back(s);
  }
  if (!L.sources().empty()) {
    j["sources"] = Json::array();
    for (const auto& e : L.sources()) {
      Json s = pose_fields(e, Json::object());
      s["coils"] = model_to_json(e.model)["coils"];
      j["sources"].push_back(s);
    }
  }
  if (!L.head_coils().empty()) {
    j["head_coils"] = Json::array();
    for (const auto& e : L.head_coils()) {
      Json h{{"id", e.id}, {"position", to_json(e.pose.position)},
             {"coils", model_to_json(e.model)["coils"]}};
      if (e.model.tolerances.any()) h["tolerances"] = tolerances_to_json(e.model.tolerances);
      if (e.label != Fiducial::kNone) h["label"] = to_string(e.label);
      j["head_coils"].push_back(h);
    }
  }
  return j;
}

void write_layout(const std::string& path, const Layout& L) {
  write_json_file(path, layout_to_json(L));
}

}  // namespace opmloc
