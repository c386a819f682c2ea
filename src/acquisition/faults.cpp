#include "acquisition/faults.h"

#include <random>
#include <sstream>

namespace opmloc {

namespace {

std::pair<std::string, int> id_and_index(const std::string& kind, const std::string& arg, const Layout& L,
                                         bool coil) {
  const auto slash = arg.find('/');
  if (slash == std::string::npos) throw InputError("faults: " + kind + ":" + arg + ": expected ID/K");
  const std::string id = arg.substr(0, slash);
  const SensorIndex s = L.sensor_index(id, "faults: " + kind);
  int k = -1;
  try {
    size_t used = 0;
    k = std::stoi(arg.substr(slash + 1), &used);
    if (used != arg.size() - slash - 1) k = -1;
  } catch (const std::exception&) {
    k = -1;
  }
  const int limit = coil ? L.sensor(s).model.m() : L.sensor(s).model.n();
  if (k < 0 || k >= limit)
    throw InputError("faults: " + kind + ":" + arg + ": " + (coil ? "coil" : "axis") + " index must be in 0.." +
                     std::to_string(limit - 1));
  return {id, k};
}

}  // namespace

FaultSpec parse_faults(const std::vector<std::string>& items_in, const Layout& L) {
  std::vector<std::string> items;
  for (const auto& it : items_in) {
    std::stringstream ss(it);
    for (std::string w; std::getline(ss, w, ';');) {
      std::stringstream ws(w);
      for (std::string v; ws >> v;) items.push_back(v);
    }
  }
  FaultSpec f;
  for (const auto& item : items) {
    const auto colon = item.find(':');
    if (colon == std::string::npos) throw InputError("faults: \"" + item + "\": expected KIND:ARGS");
    const std::string kind = item.substr(0, colon), arg = item.substr(colon + 1);
    if (kind == "swap") {
      const auto comma = arg.find(',');
      if (comma == std::string::npos) throw InputError("faults: swap:" + arg + ": expected swap:A,B");
      const std::string a = arg.substr(0, comma), b = arg.substr(comma + 1);
      L.sensor_index(a, "faults: swap");
      L.sensor_index(b, "faults: swap");
      if (a == b) throw InputError("faults: swap:" + arg + ": the same sensor twice");
      f.swaps.emplace_back(a, b);
    } else if (kind == "polarity") {
      f.polarity.push_back(id_and_index(kind, arg, L, true));
    } else if (kind == "dead-coil") {
      f.dead_coil.push_back(id_and_index(kind, arg, L, true));
    } else if (kind == "dead-axis") {
      f.dead_axis.push_back(id_and_index(kind, arg, L, false));
    } else if (kind == "move") {
      const auto slash = arg.find('/');
      if (slash == std::string::npos || arg.size() < slash + 3 || arg.substr(arg.size() - 2) != "mm")
        throw InputError("faults: move:" + arg + ": expected move:ID/Dmm");
      FaultSpec::Move m;
      m.id = arg.substr(0, slash);
      L.sensor_index(m.id, "faults: move");
      try {
        m.distance = std::stod(arg.substr(slash + 1, arg.size() - slash - 3)) * 1e-3;
      } catch (const std::exception&) {
        m.distance = -1;
      }
      if (!(m.distance > 0) || m.distance > 0.05) throw InputError("faults: move:" + arg + ": distance must be in (0, 50] mm");
      f.moves.push_back(m);
    } else {
      throw InputError("faults: unknown kind \"" + kind + "\" (expected swap, polarity, dead-axis, dead-coil, move)");
    }
  }
  return f;
}

Json faults_to_json(const FaultSpec& f) {
  Json j = Json::array();
  for (const auto& [a, b] : f.swaps) j.push_back({{"kind", "swapped"}, {"sensors", {a, b}}});
  for (const auto& [a, k] : f.polarity) j.push_back({{"kind", "coil_polarity"}, {"sensors", {a}}, {"coil", k}});
  for (const auto& [a, k] : f.dead_axis) j.push_back({{"kind", "dead_axis"}, {"sensors", {a}}, {"axis", k}});
  for (const auto& [a, k] : f.dead_coil) j.push_back({{"kind", "dead_coil"}, {"sensors", {a}}, {"coil", k}});
  for (const auto& m : f.moves) j.push_back({{"kind", "moved"}, {"sensors", {m.id}}, {"distance", m.distance}, {"time", m.time}});
  return j;
}

Layout apply_faults(Layout L, const FaultSpec& f, double t, std::uint64_t seed) {
  for (const auto& [a, b] : f.swaps) {  // A's cable on B's sensor and vice versa
    const EmitterRef ra = L.ref(a), rb = L.ref(b);
    const Element ea = L.element(ra), eb = L.element(rb);
    L.set_pose(ra, eb.pose);
    L.set_pose(rb, ea.pose);
    L.model_mut(ra) = eb.model;
    L.model_mut(rb) = ea.model;
    L.gains_mut(ra.sensor()) = eb.gains;
    L.gains_mut(rb.sensor()) = ea.gains;
  }
  for (const auto& [a, k] : f.polarity) {
    Coil& c = L.model_mut(L.ref(a)).coils[k];
    c.axis = -c.axis;
  }
  for (const auto& [a, k] : f.dead_coil) L.model_mut(L.ref(a)).coils[k].turns = 0.0;
  for (const auto& [a, k] : f.dead_axis) L.gains_mut(L.ref(a).sensor())[k] = 0.0;
  std::mt19937_64 rng(seed ^ 0x6d6f7665ULL);
  std::normal_distribution<double> g;
  for (const auto& m : f.moves) {
    const EmitterRef r = L.ref(m.id);
    Pose p = L.element(r).pose;
    const Vec3d dir = (p.R.col(0) * g(rng) + p.R.col(1) * g(rng)).normalized();  // along the scalp
    if (t >= m.time) p.position += m.distance * dir;
    L.set_pose(r, p);
  }
  return L;
}

}  // namespace opmloc
