#include "acquisition/schedule.h"
#include "opmloc_version.h"

#include <cmath>
#include <filesystem>
#include <set>

#include "acquisition/npy.h"
#include "io/file_util.h"

namespace opmloc {

ScheduleFile schedule_of(const RecordingInfo& info) {
  ScheduleFile s;
  const double fs = info.sample_rate;
  for (const Span& sp : info.schedule) {
    ScheduleFile::TimedSpan t;
    t.source = sp.source;
    t.t_start = sp.start / fs;
    t.t_stop = sp.stop / fs;
    t.receivers = sp.receivers;
    for (const auto& [a, b] : sp.off_slots) t.off_slots.emplace_back(a / fs, b / fs);
    for (const Drive& d : sp.drives) t.drives.push_back({d, d.start / fs, d.stop / fs, d.chip / fs});
    s.timed.push_back(std::move(t));
  }
  return s;
}

Json schedule_to_json(const ScheduleFile& s) {
  Json spans = Json::array();
  for (const auto& t : s.timed) {
    Json e{{"source", t.source}, {"t_start", t.t_start}, {"t_stop", t.t_stop}};
    if (!t.receivers.empty()) e["receivers"] = t.receivers;
    e["off_slots"] = Json::array();
    for (const auto& [a, b] : t.off_slots) e["off_slots"].push_back({a, b});
    e["drives"] = Json::array();
    for (const auto& td : t.drives) {
      const Drive& d = td.drive;
      Json dj{{"coil", d.coil}, {"waveform", "sine"}, {"frequency", d.frequency}, {"phase", d.phase},
              {"amplitude", d.amplitude}, {"nominal_current", d.nominal_current},
              {"t_start", td.t_start}, {"t_stop", td.t_stop}};
      if (!d.code.empty()) {
        dj["code"] = d.code;
        dj["chip"] = td.chip;
      }
      e["drives"].push_back(dj);
    }
    spans.push_back(e);
  }
  Json out{{"format", "opmloc.schedule/1"}, {"units", "SI (times in s from the trigger, currents in A)"}, {"spans", spans},
           {"opmloc_version", kVersion}};
  if (s.plan.is_object()) out["plan"] = s.plan;
  return out;
}

namespace {

double time_in(const JsonCursor& c, double lo, double hi) {
  const double v = c.number();
  if (v < lo || v > hi) c.fail("time out of range [" + format_number(lo, "%g") + ", " + format_number(hi, "%g") + "] s");
  return v;
}

ScheduleFile::TimedDrive parse_drive(const JsonCursor& d, const ScheduleFile::TimedSpan& sp, int coils) {
  ScheduleFile::TimedDrive td;
  Drive& dr = td.drive;
  const double c = d.at("coil").number();
  if (c != std::floor(c) || c < 0 || c >= coils)
    d.at("coil").fail("expected a coil index in 0.." + std::to_string(coils - 1));
  dr.coil = static_cast<int>(c);
  if (d.has("waveform") && d.at("waveform").string() != "sine") d.at("waveform").fail("only \"sine\" is supported");
  dr.frequency = d.at("frequency").number();
  if (!(dr.frequency >= 0) || dr.frequency > 1e5) d.at("frequency").fail("expected 0 to 1e5 Hz");
  dr.phase = d.has("phase") ? d.at("phase").number() : 0.0;
  dr.amplitude = d.at("amplitude").number();
  if (std::abs(dr.amplitude) > 100) d.at("amplitude").fail("more than 100 A");
  dr.nominal_current = d.at("nominal_current").number();
  if (dr.nominal_current == 0 || std::abs(dr.nominal_current) > 100) d.at("nominal_current").fail("must be non-zero and at most 100 A");
  td.t_start = d.has("t_start") ? time_in(d.at("t_start"), sp.t_start, sp.t_stop) : sp.t_start;
  td.t_stop = d.has("t_stop") ? time_in(d.at("t_stop"), td.t_start, sp.t_stop) : sp.t_stop;
  if (d.has("code")) {
    const JsonCursor cc = d.at("code");
    if (cc.array_size() > 4096) cc.fail("more than 4096 chips");
    for (size_t q = 0; q < cc.array_size(); ++q) {
      const double v = cc.at(q).number();
      if (v != 1 && v != -1) cc.at(q).fail("a code chip is +1 or -1");
      dr.code.push_back(static_cast<int>(v));
    }
    td.chip = d.at("chip").positive_number();
  }
  return td;
}

}  // namespace

ScheduleFile parse_schedule(const Json& j, const std::string& file, const Layout& L) {
  const JsonCursor root(j, file);
  if (!j.is_object()) root.fail("expected a JSON object");
  if (root.at("format").string() != "opmloc.schedule/1") root.at("format").fail("expected \"opmloc.schedule/1\"");
  ScheduleFile s;
  const JsonCursor spans = root.at("spans");
  if (spans.array_size() == 0) spans.fail("no spans");
  for (size_t i = 0; i < spans.array_size(); ++i) {
    const JsonCursor c = spans.at(i);
    ScheduleFile::TimedSpan t;
    t.source = c.at("source").string();
    const auto ref = L.find(t.source);
    if (!ref) c.at("source").fail("unknown id \"" + t.source + "\"");
    const int m = L.element(*ref).model.m();
    if (m == 0) c.at("source").fail("\"" + t.source + "\" has no coils");
    t.t_start = time_in(c.at("t_start"), -1e6, 1e6);
    t.t_stop = time_in(c.at("t_stop"), t.t_start, 1e6);
    if (c.has("receivers")) {
      const JsonCursor r = c.at("receivers");
      for (size_t k = 0; k < r.array_size(); ++k) {
        const std::string id = r.at(k).string();
        const auto rr = L.find(id);
        if (!rr || !rr->is_sensor()) r.at(k).fail("\"" + id + "\" is not a sensor");
        t.receivers.push_back(id);
      }
    }
    if (c.has("off_slots")) {
      const JsonCursor o = c.at("off_slots");
      for (size_t k = 0; k < o.array_size(); ++k) {
        o.at(k).array_size(2, 2);
        const double a = time_in(o.at(k).at(0), t.t_start, t.t_stop);
        t.off_slots.emplace_back(a, time_in(o.at(k).at(1), a, t.t_stop));
      }
    }
    const JsonCursor dc = c.at("drives");
    if (dc.array_size() == 0) dc.fail("no drive");
    std::set<int> coils;
    for (size_t k = 0; k < dc.array_size(); ++k) {
      t.drives.push_back(parse_drive(dc.at(k), t, m));
      coils.insert(t.drives.back().drive.coil);
    }
    if (static_cast<int>(coils.size()) != m) dc.fail("every coil of the source must be driven");
    s.timed.push_back(std::move(t));
  }
  if (j.contains("plan") && j["plan"].is_object()) s.plan = j["plan"];
  return s;
}

ScheduleFile read_schedule(const std::string& path, const Layout& L) { return parse_schedule(read_json_file(path), path, L); }

void write_schedule(const std::string& path, const ScheduleFile& s) { write_json_file(path, schedule_to_json(s)); }

void check_carriers(const ScheduleFile& s, double fs, const std::string& what) {
  for (size_t i = 0; i < s.timed.size(); ++i)
    for (const auto& d : s.timed[i].drives)
      if (!(d.drive.frequency < 0.5 * fs))
        throw InputError(strformat("sample_rate: %g Hz cannot play %s: spans[%zu] drives a carrier at %.4g Hz, above "
                                   "the Nyquist frequency (%g Hz)",
                                   fs, what.c_str(), i, d.drive.frequency, 0.5 * fs));
}

std::vector<Span> to_recording_schedule(const ScheduleFile& s, const Layout& L, double fs, double t0,
                                        long samples, const std::string& what) {
  check_carriers(s, fs, what);
  std::vector<Span> out;
  auto at = [&](double t) { return std::clamp<long>(std::lround(t0 + t * fs), 0, samples); };
  for (size_t i = 0; i < s.timed.size(); ++i) {
    const auto& t = s.timed[i];
    Span sp;
    sp.source = t.source;
    sp.start = at(t.t_start);
    sp.stop = at(t.t_stop);
    if (sp.stop - sp.start < 16)
      throw InputError(what + ": spans[" + std::to_string(i) + "]: lies outside the recording (or is shorter than 16 samples)");
    sp.receivers = t.receivers;
    if (sp.receivers.empty())
      for (const auto& e : L.sensors())
        if (e.id != t.source && e.model.n() > 0) sp.receivers.push_back(e.id);
    for (const auto& [a, b] : t.off_slots) sp.off_slots.emplace_back(at(a), at(b));
    for (const auto& td : t.drives) {
      Drive d = td.drive;
      d.start = at(td.t_start);
      d.stop = at(td.t_stop);
      // The phase refers to the trigger: shift it to the recording's sample 0.
      d.phase -= 2.0 * kPi * d.frequency * (t0 / fs);
      if (!d.code.empty()) d.chip = std::max<long>(1, std::lround(td.chip * fs));
      sp.drives.push_back(d);
    }
    out.push_back(std::move(sp));
  }
  return out;
}

void write_waveforms(const std::string& dir, const ScheduleFile& s, double fs) {
  if (!(fs > 0) || fs > 1e6) throw InputError("waveform_rate: expected (0, 1e6] Hz");
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) throw InputError(dir + ": cannot create directory: " + ec.message());
  Json index = Json::array();
  for (const auto& t : s.timed)
    for (const auto& td : t.drives) {
      const long n0 = std::lround(td.t_start * fs), n1 = std::lround(td.t_stop * fs);
      std::vector<double> x(std::max<long>(0, n1 - n0));
      Drive d = td.drive;
      d.start = n0;
      d.stop = n1;
      if (!d.code.empty()) d.chip = std::max<long>(1, std::lround(td.chip * fs));
      for (long n = n0; n < n1; ++n) x[n - n0] = drive_value(d, static_cast<double>(n), fs) * d.nominal_current;
      const std::string name = t.source + "_coil" + std::to_string(d.coil) + "_" + format_number(td.t_start, "%.6f") + ".npy";
      write_npy(dir + "/" + name, x.data(), static_cast<long>(x.size()), 1);
      index.push_back({{"file", name}, {"source", t.source}, {"coil", d.coil}, {"t_start", td.t_start}, {"samples", x.size()}});
    }
  write_json_file(dir + "/waveforms.json",
                  Json{{"format", "opmloc.waveforms/1"}, {"sample_rate", fs}, {"units", "A"}, {"waveforms", index}});
}

}  // namespace opmloc
