#include "acquisition/recording.h"
#include "acquisition/recording_json.h"
#include "physics/scalar.h"
#include "opmloc_version.h"

#include <algorithm>
#include <cstdint>
#include <cmath>
#include <filesystem>
#include <set>

#include "io/file_guard.h"
#include "io/file_util.h"
#include "io/layout.h"
#include "io/name_table.h"

#include "acquisition/npy.h"

namespace opmloc {

namespace {
constexpr NameEntry<SampleFlagKind> kFlagNames[] = {{SampleFlagKind::kBlind, "blind"},
                                                                 {SampleFlagKind::kNonlinear, "nonlinear"},
                                                                 {SampleFlagKind::kSaturated, "saturated"},
                                                                 {SampleFlagKind::kDead, "dead"}};
}  // namespace

const char* to_string(SampleFlagKind kind) { return name_in(kFlagNames, kind, "other"); }

constexpr NameEntry<Protocol> kProtocolNames[] = {{Protocol::kTdm, "tdm"}, {Protocol::kFdm, "fdm"}, {Protocol::kCdm, "cdm"}};

const char* to_string(Protocol p) { return name_in(kProtocolNames, p, "fdm"); }

Protocol protocol_from_string(const std::string& name, const std::string& key) {
  for (const auto& [p, n] : kProtocolNames)
    if (name == n) return p;
  throw InputError(key + ": expected tdm, fdm or cdm, got \"" + name + "\"");
}

SampleFlagKind sample_flag_kind_from_string(const std::string& name) {
  return value_in(kFlagNames, name, SampleFlagKind::kOther);
}

namespace {
double drive_code(const Drive& d, double n) {
  if (d.code.empty()) return 1.0;
  const long k = static_cast<long>(std::floor((n - d.start) / d.chip));
  return d.code[std::clamp<long>(k, 0, static_cast<long>(d.code.size()) - 1)];
}
}  // namespace

double drive_value(const Drive& d, double n, double fs) {
  if (n < d.start || n >= d.stop) return 0.0;
  return (d.amplitude / d.nominal_current) * drive_code(d, n) *
         std::sin(2.0 * kPi * d.frequency * (n / fs) + d.phase);
}

double drive_quadrature(const Drive& d, double n, double fs) {
  if (n < d.start || n >= d.stop) return 0.0;
  return -(d.amplitude / d.nominal_current) * drive_code(d, n) *
         std::cos(2.0 * kPi * d.frequency * (n / fs) + d.phase);
}

std::vector<std::pair<long, long>> merged_intervals(std::vector<std::pair<long, long>> iv) {
  std::sort(iv.begin(), iv.end());
  std::vector<std::pair<long, long>> out;
  for (const auto& x : iv) {
    if (!out.empty() && x.first <= out.back().second) out.back().second = std::max(out.back().second, x.second);
    else out.push_back(x);
  }
  return out;
}

std::vector<std::vector<size_t>> simultaneous_spans(const RecordingInfo& info) {
  std::vector<std::vector<size_t>> groups;
  for (size_t si = 0; si < info.schedule.size(); ++si) {
    const Span& s = info.schedule[si];
    bool placed = false;
    for (auto& g : groups) {
      const Span& f = info.schedule[g.front()];
      if (f.start == s.start && f.stop == s.stop) {
        g.push_back(si);
        placed = true;
        break;
      }
    }
    if (!placed) groups.push_back({si});
  }
  return groups;
}

Json recording_to_json(const RecordingInfo& r) {
  Json j;
  j["format"] = "opmloc.recording/1";
  j["units"] = "SI (samples in T, times in s, currents in A)";
  j["opmloc_version"] = kVersion;  // provenance
  j["sample_rate"] = r.sample_rate;
  j["samples"] = r.samples;
  j["protocol"] = r.protocol;
  j["frame"] = r.frame;
  j["channels"] = Json::array();
  for (const auto& c : r.channels) j["channels"].push_back({{"sensor", c.sensor}, {"axis", c.axis}});
  j["schedule"] = Json::array();
  for (const auto& s : r.schedule) {
    Json e{{"source", s.source}, {"start", s.start}, {"stop", s.stop},
           {"t_start", s.start / r.sample_rate}, {"t_stop", s.stop / r.sample_rate},
           {"receivers", s.receivers}};
    e["drives"] = Json::array();
    for (const auto& d : s.drives) {
      Json dj{{"coil", d.coil}, {"waveform", "sine"}, {"frequency", d.frequency},
              {"phase", d.phase}, {"amplitude", d.amplitude},
              {"nominal_current", d.nominal_current}, {"start", d.start}, {"stop", d.stop}};
      if (!d.code.empty()) {
        dj["code"] = d.code;
        dj["chip"] = d.chip;
      }
      e["drives"].push_back(dj);
    }
    e["off_slots"] = Json::array();
    for (const auto& [a, b] : s.off_slots) e["off_slots"].push_back({a, b});
    j["schedule"].push_back(e);
  }
  j["flags"] = Json::array();
  for (const auto& f : r.flags)
    j["flags"].push_back({{"channel", f.channel}, {"start", f.start}, {"stop", f.stop}, {"kind", to_string(f.kind)}});
  j["simulation"] = r.simulation.empty() ? Json::object() : parse_json_text(r.simulation, "simulation");
  return j;
}

namespace {
long index_in(const JsonCursor& c, long lo, long hi) {
  const double v = c.number();
  // (range first: casting an out-of-range double to long is undefined)
  if (!(v >= static_cast<double>(lo) && v <= static_cast<double>(hi)) || v != std::floor(v))
    c.fail("expected an integer in [" + std::to_string(lo) + ", " + std::to_string(hi) + "]");
  return static_cast<long>(v);
}

Drive drive_from_json(const JsonCursor& d, const Span& sp, double sample_rate, long N) {
  Drive dr;
  dr.coil = static_cast<int>(index_in(d.at("coil"), 0, 2));
  if (d.has("waveform") && d.at("waveform").string() != "sine") d.at("waveform").fail("only \"sine\" is supported");
  dr.frequency = d.at("frequency").number_in(0, 0.5 * sample_rate, "Hz (Nyquist)");
  dr.phase = d.at("phase").number_in(-1e3, 1e3, "rad");
  dr.amplitude = d.at("amplitude").number_in(-100, 100, "A");
  dr.nominal_current = d.at("nominal_current").number_in(-100, 100, "A");
  if (dr.nominal_current == 0) d.at("nominal_current").fail("must be non-zero");
  dr.start = index_in(d.at("start"), sp.start, sp.stop);
  dr.stop = index_in(d.at("stop"), dr.start, sp.stop);
  if (d.has("code")) {
    const JsonCursor cc = d.at("code");
    if (cc.array_size() > 4096) cc.fail("more than 4096 chips");
    for (size_t q = 0; q < cc.array_size(); ++q) {
      const double v = cc.at(q).number();
      if (v != 1.0 && v != -1.0) cc.at(q).fail("a code chip is +1 or -1");
      dr.code.push_back(static_cast<int>(v));
    }
    dr.chip = index_in(d.at("chip"), 1, N);
  }
  return dr;
}

Span span_from_json(const JsonCursor& s, double sample_rate, long N) {
  Span sp;
  sp.source = s.at("source").string();
  sp.start = index_in(s.at("start"), 0, N);
  sp.stop = index_in(s.at("stop"), sp.start, N);
  const JsonCursor rc = s.at("receivers");
  for (size_t k = 0; k < rc.array_size(); ++k) sp.receivers.push_back(rc.at(k).string());
  const JsonCursor dc = s.at("drives");
  if (dc.array_size() == 0) dc.fail("no drive");
  std::set<int> driven;
  for (size_t k = 0; k < dc.array_size(); ++k) {
    sp.drives.push_back(drive_from_json(dc.at(k), sp, sample_rate, N));
    if (!driven.insert(sp.drives.back().coil).second) dc.at(k).at("coil").fail("the same coil driven twice in one span");
  }
  if (s.has("off_slots")) {
    const JsonCursor oc = s.at("off_slots");
    for (size_t k = 0; k < oc.array_size(); ++k) {
      const long a = index_in(oc.at(k).at(0), sp.start, sp.stop);
      sp.off_slots.emplace_back(a, index_in(oc.at(k).at(1), a, sp.stop));
    }
  }
  return sp;
}
}  // namespace

RecordingInfo recording_from_json(const Json& j, const std::string& file) {
  const JsonCursor root(j, file);
  if (root.at("format").string() != "opmloc.recording/1")
    root.at("format").fail("expected \"opmloc.recording/1\"");
  RecordingInfo r;
  r.sample_rate = root.at("sample_rate").number_in(1.0, 1e7, "Hz");
  r.samples = index_in(root.at("samples"), 0, 1L << 40);
  r.protocol = root.at("protocol").string();
  if (root.has("frame")) r.frame = root.at("frame").string();
  const JsonCursor ch = root.at("channels");
  for (size_t i = 0; i < ch.array_size(); ++i) {
    const std::string id = ch.at(i).at("sensor").string();
    const std::string why = name_problem(id);  // ids go into TSV files (track)
    if (!why.empty()) ch.at(i).at("sensor").fail(why);
    r.channels.push_back({id, static_cast<int>(index_in(ch.at(i).at("axis"), 0, 2))});
  }
  const long N = r.samples;
  const JsonCursor sc = root.at("schedule");
  for (size_t i = 0; i < sc.array_size(); ++i) r.schedule.push_back(span_from_json(sc.at(i), r.sample_rate, N));
  if (root.has("flags")) {
    const JsonCursor fc = root.at("flags");
    const long C = static_cast<long>(r.channels.size());
    for (size_t i = 0; i < fc.array_size(); ++i) {
      const JsonCursor f = fc.at(i);
      SampleFlag fl;
      fl.channel = static_cast<int>(index_in(f.at("channel"), 0, C - 1));
      fl.start = index_in(f.at("start"), 0, N);
      fl.stop = index_in(f.at("stop"), fl.start, N);
      fl.kind = sample_flag_kind_from_string(f.at("kind").string());
      r.flags.push_back(fl);
    }
  }
  if (root.has("simulation")) {
    const JsonCursor sim = root.at("simulation");
    if (!sim.json().is_object()) sim.fail("expected an object");
    r.simulation = sim.json().dump();
    if (sim.json().contains("linear_range") && sim.json()["linear_range"].is_number())
      r.linear_range = sim.json()["linear_range"].get<double>();
    if (sim.has("line_frequency")) r.line_frequency = sim.at("line_frequency").number_in(0, 1e4, "Hz", true);
  }
  return r;
}

void validate_recording(const RecordingInfo& info, const Layout& L, const std::string& what) {
  std::set<std::pair<std::string, int>> seen;
  for (size_t c = 0; c < info.channels.size(); ++c) {
    const RecChannel& ch = info.channels[c];
    const std::string key = what + ": channels[" + std::to_string(c) + "]";
    const auto r = L.find(ch.sensor);
    if (!r || !r->is_sensor()) throw InputError(key + ".sensor: \"" + ch.sensor + "\" is not a sensor of the layout");
    if (ch.axis >= L.sensor(r->sensor()).model.n())
      throw InputError(key + ".axis: " + std::to_string(ch.axis) + " beyond the sensor's " +
                       std::to_string(L.sensor(r->sensor()).model.n()) + " measure axes");
    if (!seen.insert({ch.sensor, ch.axis}).second) throw InputError(key + ": the same sensor axis twice");
  }
  for (size_t i = 0; i < info.schedule.size(); ++i) {
    const Span& sp = info.schedule[i];
    const std::string key = what + ": schedule[" + std::to_string(i) + "]";
    const auto s = L.find(sp.source);
    if (!s) throw InputError(key + ".source: unknown id \"" + sp.source + "\"");
    const int m = L.element(*s).model.m();
    if (m == 0) throw InputError(key + ".source: \"" + sp.source + "\" has no coils");
    if (sp.drives.empty()) throw InputError(key + ".drives: no drive");
    std::set<int> coils;
    for (size_t k = 0; k < sp.drives.size(); ++k) {
      const int c = sp.drives[k].coil;
      if (c >= m) throw InputError(key + ".drives[" + std::to_string(k) + "].coil: " + std::to_string(c) +
                                   " beyond the source's " + std::to_string(m) + " coils");
      coils.insert(c);
    }
    if (static_cast<int>(coils.size()) != m)
      throw InputError(key + ".drives: " + std::to_string(coils.size()) + " of the source's " + std::to_string(m) +
                       " coils are driven (each coupling needs every coil)");
    for (size_t k = 0; k < sp.receivers.size(); ++k) {
      const auto r = L.find(sp.receivers[k]);
      if (!r || !r->is_sensor())
        throw InputError(key + ".receivers[" + std::to_string(k) + "]: \"" + sp.receivers[k] + "\" is not a sensor");
    }
  }
}

namespace {
// The recording's parts tied together: the samples' size and FNV-1a hash in the sidecar
// (`samples_npy`, what every reader checks), and beside it opmloc's content hash
// (`samples_hash64`, what this reader checks when present: it runs at memory speed,
// FNV-1a at ~0.3 s per 100 MB; issue 25). A new key, not a new member of samples_npy:
// older readers compare samples_npy whole.
Json samples_tie(const std::vector<double>& samples) {
  uint64_t h = 1469598103934665603ULL;
  const auto* p = reinterpret_cast<const unsigned char*>(samples.data());
  const size_t n = samples.size() * sizeof(double);
  for (size_t k = 0; k < n; ++k) h = (h ^ p[k]) * 1099511628211ULL;
  return Json{{"bytes", n}, {"fnv1a64", strformat("%016llx", static_cast<unsigned long long>(h))}};
}

std::string samples_hash(const std::vector<double>& samples) {
  return content_hash_hex(samples.data(), samples.size() * sizeof(double));
}

// The tie holds: size and the fast hash when the sidecar has it, else FNV-1a.
bool tie_holds(const Json& j, const std::vector<double>& samples) {
  const Json& tie = j["samples_npy"];
  if (!j.contains("samples_hash64")) return samples_tie(samples) == tie;
  return tie.is_object() && tie.value("bytes", Json()) == Json(samples.size() * sizeof(double)) &&
         j["samples_hash64"] == Json(samples_hash(samples));
}
}  // namespace

void write_recording(const std::string& dir, const RecordingInfo& info,
                     const std::vector<double>& samples) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) throw InputError(dir + ": cannot create directory: " + ec.message());
  // Samples first: a failed write (full disk) then leaves no recording.json that
  // announces samples which are not there.
  Json j = recording_to_json(info);
  j["samples_npy"] = samples_tie(samples);
  j["samples_hash64"] = samples_hash(samples);
  recording_from_json(j, dir + "/recording.json");  // what demodulate and track read: checked first
  write_npy(dir + "/samples.npy", samples.data(), info.samples, static_cast<long>(info.channels.size()));
  write_json_file(dir + "/recording.json", j);
}

// A reading beyond 10 mT is not an OPM's (they saturate at nanotesla): corrupt data.
constexpr double kMaxSample = kMaxRecordedField;

RecordingInfo read_recording(const std::string& dir, std::vector<double>* samples) {
  const std::string meta = dir + "/recording.json";
  const Json j = read_json_file(meta);
  RecordingInfo info = recording_from_json(j, meta);
  const std::string npy = dir + "/samples.npy";
  // The header first: a shape mismatch is refused before gigabytes are read.
  const NpyShape shape = read_npy_shape(npy);
  if (shape.rows != info.samples || shape.cols != static_cast<long>(info.channels.size()))
    throw InputError(npy + ": shape (" + std::to_string(shape.rows) + ", " + std::to_string(shape.cols) +
                     ") does not match recording.json (" + std::to_string(info.samples) + ", " +
                     std::to_string(info.channels.size()) + ")");
  NpyArray a = read_npy(npy);
  for (size_t k = 0; k < a.data.size(); ++k)  // NaN marks a sample with no reading (flagged)
    if (!std::isnan(a.data[k]) && !(std::abs(a.data[k]) <= kMaxSample))
      throw InputError(dir + "/samples.npy: sample " + std::to_string(k / std::max<size_t>(1, info.channels.size())) +
                       ", channel " + std::to_string(k % std::max<size_t>(1, info.channels.size())) + ": " +
                       format_number(a.data[k], "%g") + " T is not a magnetometer reading (beyond 0.01 T)");
  if (j.contains("samples_npy") && !tie_holds(j, a.data))
    throw InputError(npy + ": not the samples recording.json was written with (samples_npy: size or hash differs; "
                     "a write interrupted between the two files?)");
  *samples = std::move(a.data);
  return info;
}

}  // namespace opmloc
