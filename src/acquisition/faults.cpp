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


FaultSpec::Clip parse_clip(const std::string& arg, const Layout& L) {
  const auto last = arg.rfind('/');
  const std::string what = "faults: clip:" + arg + ": ";
  if (last == std::string::npos || last == 0 || arg.size() < last + 4 || arg.substr(arg.size() - 2) != "nT")
    throw InputError(what + "expected clip:ID/K/LnT");
  const auto [id, k] = id_and_index("clip", arg.substr(0, last), L, false);
  double level = -1;
  try {
    level = std::stod(arg.substr(last + 1, arg.size() - last - 3)) * 1e-9;
  } catch (const std::exception&) {
    level = -1;
  }
  if (!(level > 0) || level > 1e-3) throw InputError(what + "level must be in (0, 1e6] nT");
  return {id, k, level};
}

FaultSpec::Move parse_move(const std::string& arg_in, const Layout& L) {
  const auto at = arg_in.find('@');
  const std::string arg = arg_in.substr(0, at);
  FaultSpec::Move m;
  if (at != std::string::npos) {
    const std::string when = arg_in.substr(at + 1);
    if (when == "emitted") {
      m.time = FaultSpec::Move::kAfterEmission;
    } else {
      try {
        size_t used = 0;
        m.time = std::stod(when, &used);
        if (used != when.size()) m.time = -1;
      } catch (const std::exception&) {
        m.time = -1;
      }
      if (!(m.time >= 0) || m.time > 1e6) throw InputError("faults: move:" + arg_in + ": expected @SECONDS or @emitted");
    }
  }
  const auto slash = arg.find('/');
  if (slash == std::string::npos || arg.size() < slash + 3 || arg.substr(arg.size() - 2) != "mm")
    throw InputError("faults: move:" + arg + ": expected move:ID/Dmm");
  m.id = arg.substr(0, slash);
  L.sensor_index(m.id, "faults: move");
  try {
    m.distance = std::stod(arg.substr(slash + 1, arg.size() - slash - 3)) * 1e-3;
  } catch (const std::exception&) {
    m.distance = -1;
  }
  if (!(m.distance > 0) || m.distance > 0.05) throw InputError("faults: move:" + arg + ": distance must be in (0, 50] mm");
  return m;
}
}  // namespace

namespace {
// The injection syntax's names of the kinds (KIND:ARGS).
constexpr std::pair<const char*, FaultKind> kSyntax[] = {
    {"swap", FaultKind::kSwapped},       {"polarity", FaultKind::kCoilPolarity}, {"dead-coil", FaultKind::kDeadCoil},
    {"dead-axis", FaultKind::kDeadAxis}, {"flat-axis", FaultKind::kFlatAxis},    {"clip", FaultKind::kClipped},
    {"move", FaultKind::kMoved}};

FaultKind injected_kind(const std::string& name) {
  for (const auto& [n, k] : kSyntax)
    if (name == n) return k;
  throw InputError("faults: unknown kind \"" + name +
                   "\" (expected swap, polarity, dead-axis, dead-coil, move, flat-axis, clip)");
}

void add_swap(const std::string& arg, const Layout& L, FaultSpec* f) {
  const auto comma = arg.find(',');
  if (comma == std::string::npos) throw InputError("faults: swap:" + arg + ": expected swap:A,B");
  const std::string a = arg.substr(0, comma), b = arg.substr(comma + 1);
  L.sensor_index(a, "faults: swap");
  L.sensor_index(b, "faults: swap");
  if (a == b) throw InputError("faults: swap:" + arg + ": the same sensor twice");
  f->swaps.emplace_back(a, b);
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
    switch (injected_kind(kind)) {
      case FaultKind::kSwapped: add_swap(arg, L, &f); break;
      case FaultKind::kCoilPolarity: f.polarity.push_back(id_and_index(kind, arg, L, true)); break;
      case FaultKind::kDeadCoil: f.dead_coil.push_back(id_and_index(kind, arg, L, true)); break;
      case FaultKind::kDeadAxis: f.dead_axis.push_back(id_and_index(kind, arg, L, false)); break;
      case FaultKind::kFlatAxis: f.flat_axis.push_back(id_and_index(kind, arg, L, false)); break;
      case FaultKind::kClipped: f.clips.push_back(parse_clip(arg, L)); break;
      case FaultKind::kMoved: f.moves.push_back(parse_move(arg, L)); break;
      default: break;  // injected_kind returns only the kinds above
    }
  }
  return f;
}

std::vector<ChannelFault> channel_faults(const FaultSpec& f, const std::vector<std::pair<std::string, int>>& channels) {
  std::vector<ChannelFault> out(channels.size());
  for (size_t c = 0; c < channels.size(); ++c) {
    for (const auto& fa : f.flat_axis) out[c].flat = out[c].flat || fa == channels[c];
    for (const auto& cl : f.clips)
      if (cl.id == channels[c].first && cl.axis == channels[c].second) out[c].clip = cl.level;
  }
  return out;
}

Json faults_to_json(const FaultSpec& f) {
  Json j = Json::array();
  for (const auto& [a, b] : f.swaps) j.push_back({{"kind", to_string(FaultKind::kSwapped)}, {"sensors", {a, b}}});
  for (const auto& [a, k] : f.polarity) j.push_back({{"kind", to_string(FaultKind::kCoilPolarity)}, {"sensors", {a}}, {"coil", k}});
  for (const auto& [a, k] : f.dead_axis) j.push_back({{"kind", to_string(FaultKind::kDeadAxis)}, {"sensors", {a}}, {"axis", k}});
  for (const auto& [a, k] : f.dead_coil) j.push_back({{"kind", to_string(FaultKind::kDeadCoil)}, {"sensors", {a}}, {"coil", k}});
  for (const auto& m : f.moves) j.push_back({{"kind", to_string(FaultKind::kMoved)}, {"sensors", {m.id}}, {"distance", m.distance}, {"time", m.time}});
  for (const auto& [a, k] : f.flat_axis) j.push_back({{"kind", to_string(FaultKind::kFlatAxis)}, {"sensors", {a}}, {"axis", k}});
  for (const auto& c : f.clips) j.push_back({{"kind", to_string(FaultKind::kClipped)}, {"sensors", {c.id}}, {"axis", c.axis}, {"level", c.level}});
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
