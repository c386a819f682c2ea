#include "io/helmet_presets.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>
#include <sstream>

#include "physics/rotation.h"

namespace opmloc {

namespace {
constexpr double kA = 0.075, kB = 0.095, kC = 0.085;  // scalp semi-axes x, y, z (m)
constexpr double kLift = 0.0065;                       // cell centre above the scalp (m)

// Three orthogonal coils along the frame's x, y, z.
std::vector<Coil> triaxial_coils(CoilType type, double radius, double turns, double current) {
  std::vector<Coil> coils;
  for (int k = 0; k < 3; ++k) {
    Coil c;
    c.type = type;
    c.axis = Vec3d::Unit(k);
    c.radius = radius;
    c.turns = turns;
    c.current = current;
    coils.push_back(c);
  }
  return coils;
}

SensorModel patent_model(bool single_axis) {
  SensorModel m;
  if (single_axis) {
    m.measure_axes = {Vec3d::UnitZ()};
  } else {
    m.measure_axes = {Vec3d::UnitX(), Vec3d::UnitY(), Vec3d::UnitZ()};
  }
  m.coils = triaxial_coils(CoilType::kHelmholtz, 0.005, 1, 0.001);
  return m;
}
}  // namespace

std::vector<std::string> helmet_preset_examples() {
  return {"adult32", "adult64", "adult128", "adult48_single", "adult64_single"};
}

Layout helmet_preset(const std::string& name) {
  int n = 0;
  char tail[32] = {0};
  const int got = std::sscanf(name.c_str(), "adult%d%31s", &n, tail);
  const std::string t = tail;
  if (got < 1 || n < 4 || n > 256 || (got == 2 && t != "_single"))
    throw InputError("preset: unknown preset \"" + name +
                     "\" (expected adult<N> or adult<N>_single, N = 4..256, e.g. adult64)");
  const bool single = t == "_single";
  Layout L;
  L.frame = "helmet";
  L.default_model = patent_model(single);
  // Fibonacci lattice over the cap: polar angle from the vertex to 105 deg at the back,
  // 95 deg at the front (the face is left free), equal-area spacing.
  const double golden = kPi * (3.0 - std::sqrt(5.0));
  const double cmin = std::cos(100.0 * kPi / 180.0);
  for (int i = 0; i < n; ++i) {
    const double cz = 1.0 - (1.0 - cmin) * (i + 0.5) / n;
    const double sz = std::sqrt(std::max(0.0, 1.0 - cz * cz));
    const double phi = golden * i;
    // Point on the ellipsoid via the sphere direction, then the outward normal.
    const Vec3d u(sz * std::cos(phi), sz * std::sin(phi), cz);
    const Vec3d on(kA * u(0), kB * u(1), kC * u(2));
    const Vec3d normal = Vec3d(on(0) / (kA * kA), on(1) / (kB * kB), on(2) / (kC * kC)).normalized();
    Element e;
    char id[16];
    std::snprintf(id, sizeof id, "S%03d", i + 1);
    e.id = id;
    e.pose.position = on + kLift * normal;
    // x axis: the local "anterior" tangent (projection of +y), or +x at the vertex.
    Vec3d ref = Vec3d::UnitY();
    if (std::abs(normal.dot(ref)) > 0.95) ref = Vec3d::UnitX();
    const Vec3d x = (ref - normal.dot(ref) * normal).normalized();
    const Vec3d y = normal.cross(x);
    e.pose.R.col(0) = x;
    e.pose.R.col(1) = y;
    e.pose.R.col(2) = normal;
    e.model = L.default_model;
    e.gains.assign(e.model.n(), 1.0);
    L.add(std::move(e));
  }
  return L;
}

void add_external_sources(Layout* L, int k) {
  for (int i = 0; i < k; ++i) {
    Element e;
    e.id = "X";  // (not "X" + to_string: GCC 12 warns falsely, -Wrestrict)
    e.id += std::to_string(i + 1);
    e.kind = ElementKind::kFixedSource;
    const double phi = 2 * kPi * i / k + 0.3;
    e.pose.position = Vec3d(0.25 * std::cos(phi), 0.25 * std::sin(phi), 0.05);
    const Vec3d z = Vec3d(-e.pose.position(0), -e.pose.position(1), 0).normalized();  // facing the head
    const Vec3d x = Vec3d::UnitZ().cross(z).normalized();
    e.pose.R.col(0) = x;
    e.pose.R.col(1) = z.cross(x);
    e.pose.R.col(2) = z;
    e.model.coils = triaxial_coils(CoilType::kLoop, 0.02, 20, 0.001);
    L->add(std::move(e));
  }
}

Tolerances datasheet_tolerances() {
  Tolerances t;
  t.gain = 0.03;
  t.moment = 0.03;
  t.axis = 2.0 * kPi / 180;
  t.coil_axis = 2.0 * kPi / 180;
  return t;
}

Tolerances parse_tolerances_spec(const std::string& spec, const std::string& what) {
  Tolerances t;
  std::stringstream ss(spec);
  for (std::string item; std::getline(ss, item, ',');) {
    const auto eq = item.find('=');
    const std::string key = item.substr(0, eq);
    double v = -1;
    try {
      size_t used = 0;
      v = eq == std::string::npos ? -1 : std::stod(item.substr(eq + 1), &used);
      if (eq != std::string::npos && used != item.size() - eq - 1) v = -1;
    } catch (const std::exception&) {
      v = -1;
    }
    if (!(v >= 0) || v > 30) throw InputError(what + ": \"" + item + "\": expected KEY=VALUE with 0 <= VALUE <= 30");
    if (key == "gain") t.gain = v;
    else if (key == "moment") t.moment = v;
    else if (key == "axis_deg") t.axis = v * kPi / 180;
    else if (key == "coil_axis_deg") t.coil_axis = v * kPi / 180;
    else throw InputError(what + ": unknown key \"" + key + "\" (expected gain, moment, axis_deg, coil_axis_deg)");
  }
  if (t.gain > 0.5 || t.moment > 0.5) throw InputError(what + ": gain and moment are fractions (0.03 for 3 %)");
  return t;
}

void set_tolerances(Layout* L, const Tolerances& t) {
  L->default_model.tolerances = t;
  for (int i = 0; i < L->num_sensors(); ++i) L->model_mut(EmitterRef::of(SensorIndex(i))).tolerances = t;
}

void set_reference_cell(Layout* L, int coil_type, const std::string& what) {
  const std::shared_ptr<const Cell> cell = mne_reference_cell(coil_type);
  if (!cell) throw InputError(what + ": no reference cell for coil type " + std::to_string(coil_type) +
                              " (expected 8001, 8002, 8101 or 8201)");
  L->default_model.cell = cell;
  L->default_model.coil_type = coil_type;
  for (int i = 0; i < L->num_sensors(); ++i) {
    SensorModel& m = L->model_mut(EmitterRef::of(SensorIndex(i)));
    m.cell = cell;
    m.coil_type = coil_type;
  }
}

Layout miscalibrate(const Layout& truth, const Tolerances& t, std::uint64_t seed) {
  std::mt19937_64 rng(seed ^ 0x63616c69ULL);
  std::normal_distribution<double> g;
  auto draw = [&](double sigma) {
    double v;
    do v = g(rng);
    while (std::abs(v) > 3.0);
    return sigma * v;
  };
  auto tilt = [&](const Vec3d& a, double sigma) {
    const Vec3d e1 = a.unitOrthogonal(), e2 = a.cross(e1);
    return (exp_so3(Vec3d(e1 * draw(sigma) + e2 * draw(sigma))) * a).normalized();
  };
  Layout L = truth;
  for (int i = 0; i < L.num_sensors(); ++i) {
    const EmitterRef r = EmitterRef::of(SensorIndex(i));
    SensorModel& m = L.model_mut(r);
    for (auto& a : m.measure_axes) a = tilt(a, t.axis);
    for (auto& c : m.coils) {
      c.axis = tilt(c.axis, t.coil_axis);
      const double s = 1.0 + draw(t.moment);
      if (c.type == CoilType::kDipole) c.moment *= s;
      else c.turns *= s;
    }
    for (auto& gain : L.gains_mut(SensorIndex(i))) gain *= 1.0 + draw(t.gain);
  }
  return L;
}

namespace {

double nearest_sensor(const Layout& L, const Vec3d& p) {
  double d = 1.0;
  for (const auto& s : L.sensors()) d = std::min(d, (s.pose.position - p).norm());
  return d;
}

Vec3d scalp_point(double polar, double azimuth) {
  const Vec3d u(std::sin(polar) * std::cos(azimuth), std::sin(polar) * std::sin(azimuth), std::cos(polar));
  return Vec3d(kA * u(0), kB * u(1), kC * u(2));
}

// A point of the scalp at (polar, azimuth); where `free`, moved within 8 degrees to the
// spot farthest from the helmet's sensors (a coil is taped between the cells, and its
// drive is limited by the nearest one).
Vec3d scalp_spot(const Layout& helmet, double polar, double azimuth, bool free) {
  Vec3d best = scalp_point(polar, azimuth);
  if (!free) return best;
  double far = nearest_sensor(helmet, best);
  const double step = kPi / 180;
  for (int i = -8; i <= 8; ++i)
    for (int j = -8; j <= 8; ++j) {
      const Vec3d p = scalp_point(polar + i * step, azimuth + j * step);
      const double d = nearest_sensor(helmet, p);
      if (d > far) {
        far = d;
        best = p;
      }
    }
  return best;
}

}  // namespace

void add_head_coils(Layout* nominal, Layout* truth, int k, double guess_error, std::uint64_t seed) {
  if (k < 0 || k > 8) throw InputError("head_coils: expected 0 to 8");
  // (polar angle from the vertex, azimuth from +x) of each coil on the scalp ellipsoid.
  const double deg = kPi / 180;
  const struct { double polar, azimuth; Fiducial label; } places[8] = {
      {100 * deg, 90 * deg, Fiducial::kNasion}, {100 * deg, 180 * deg, Fiducial::kLpa},
      {100 * deg, 0 * deg, Fiducial::kRpa},     {50 * deg, 135 * deg, Fiducial::kNone},
      {50 * deg, 45 * deg, Fiducial::kNone},    {70 * deg, 270 * deg, Fiducial::kNone},
      {30 * deg, 270 * deg, Fiducial::kNone},   {80 * deg, 225 * deg, Fiducial::kNone}};
  std::mt19937_64 rng(seed ^ 0x68656164ULL);
  std::normal_distribution<double> g;
  const Layout& helmet = nominal ? *nominal : *truth;
  for (int h = 0; h < k; ++h) {
    const Vec3d on = scalp_spot(helmet, places[h].polar, places[h].azimuth, places[h].label == Fiducial::kNone);
    const Vec3d normal = Vec3d(on(0) / (kA * kA), on(1) / (kB * kB), on(2) / (kC * kC)).normalized();
    Element e;
    e.id = "HPI";
    e.id += std::to_string(h + 1);
    e.kind = ElementKind::kHeadCoil;
    e.label = places[h].label;
    Coil c;
    c.type = CoilType::kLoop;
    c.radius = 0.0025;
    c.turns = 10;
    c.axis = normal;
    e.pose.position = on + 0.001 * normal;  // taped on the skin
    // The strongest drive that keeps the nearest sensor within half the linear range of
    // opmloc simulate (2 nT): a dipole estimate at the nearest cell, capped at 10 mA.
    const double dmin = nearest_sensor(helmet, e.pose.position);
    const double moment = 2e-9 * dmin * dmin * dmin / 2e-7;  // B ~ 2e-7 m / d^3 on the axis
    c.current = std::clamp(moment / (c.turns * kPi * c.radius * c.radius), 1e-5, 0.01);
    e.model.coils = {c};
    Element guess = e;
    const Vec3d err(g(rng), g(rng), g(rng));
    guess.pose.position += guess_error * err.normalized();
    // The true coil is taped a little askew (about 10 degrees).
    const Vec3d tilt_axis = normal.cross(Vec3d(g(rng), g(rng), g(rng))).normalized();
    e.model.coils[0].axis = (exp_so3(Vec3d(tilt_axis * (10 * deg * std::abs(g(rng))))) * normal).normalized();
    if (truth) truth->add(e);
    if (nominal) nominal->add(guess);
  }
}

Layout perturb_layout(const Layout& nominal, double flex, double tilt, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> g(0.0, 1.0);
  auto clipped = [&]() {
    double v;
    do v = g(rng);
    while (std::abs(v) > 2.5);
    return v;
  };
  Layout L = nominal;
  for (int i = 0; i < L.num_sensors(); ++i) {
    Pose p = L.sensors()[i].pose;
    const Mat3d R = p.R;
    p.position += R.col(2) * (flex * clipped()) + R.col(0) * (0.5 * flex * clipped()) +
                  R.col(1) * (0.5 * flex * clipped());
    Vec3d axis(g(rng), g(rng), g(rng));
    axis.normalize();
    p.R = project_to_so3(exp_so3(Vec3d(axis * (tilt * clipped()))) * R);
    L.set_pose(EmitterRef::of(SensorIndex(i)), p);
  }
  return L;
}

}  // namespace opmloc
