#include "acquisition/raw_input.h"
#include "io/layout_json.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <set>

#include "acquisition/schedule.h"
#include "io/fif_reader.h"
#include "io/fil_reader.h"
#include "io/couplings_check.h"
#include "io/file_util.h"
#include "math/stage_timer.h"

namespace opmloc {

namespace {

// Per channel, the runs of samples at or beyond the linear range ("nonlinear"), in one
// sample-major pass; per channel in time order, as a per-channel scan gives them.
std::vector<std::vector<SampleFlag>> flag_nonlinear(const std::vector<double>& y, long samples, size_t M, double range) {
  std::vector<long> open(M, -1);  // start of the run in progress, -1: none
  std::vector<std::vector<SampleFlag>> per(M);
  for (long n = 0; n < samples; ++n) {
    const double* row = y.data() + static_cast<size_t>(n) * M;
    for (size_t k = 0; k < M; ++k) {
      const bool bad = !(std::abs(row[k]) < range);
      if (bad && open[k] < 0) open[k] = n;
      else if (!bad && open[k] >= 0) {
        per[k].push_back({static_cast<int>(k), open[k], n, SampleFlagKind::kNonlinear});
        open[k] = -1;
      }
    }
  }
  for (size_t k = 0; k < M; ++k)
    if (open[k] >= 0) per[k].push_back({static_cast<int>(k), open[k], samples, SampleFlagKind::kNonlinear});
  return per;
}

std::string infer_protocol(const std::vector<Span>& spans) {
  for (const Span& s : spans)
    for (const Drive& d : s.drives)
      if (!d.code.empty()) return "cdm";
  for (const Span& s : spans)
    if (s.drives.size() > 1 && s.drives[0].start == s.drives[1].start) return "fdm";
  return "tdm";
}

double linear_range_of(const Layout& L, const RawInputOptions& o) {
  if (o.linear_range > 0) return o.linear_range;
  const auto r = L.sensors().empty() ? std::nullopt : L.sensors().front().model.linear_range;
  return r && *r > 0 ? *r : kDefaultLinearRange;
}

// Layout channels found in the file: (sensor, axis) -> column.
std::vector<std::pair<RecChannel, size_t>> match_channels(const VendorSamples& v, const Layout& L, const std::string& what,
                                                          std::vector<std::string>* warnings) {
  std::map<std::string, size_t> col;
  for (size_t c = 0; c < v.names.size(); ++c)
    if (!v.names[c].empty()) col.emplace(v.names[c], c);  // empty: a channel left out (status bad)
  std::vector<std::pair<RecChannel, size_t>> out;
  std::string missing;
  int n_missing = 0;
  for (int s = 0; s < L.num_sensors(); ++s)
    for (int a = 0; a < L.sensors()[s].model.n(); ++a) {
      const std::string name = L.channel_name(SensorIndex(s), a);
      const auto it = col.find(name);
      if (it == col.end()) {
        if (n_missing++ < 5) missing += (missing.empty() ? "" : ", ") + name;
        continue;
      }
      out.push_back({RecChannel{L.sensors()[s].id, a}, it->second});
    }
  if (out.empty())
    throw InputError(what + ": none of the layout's channels is in the file (first missing: " + missing +
                     "); give each sensor its \"channels\" names in the layout");
  if (n_missing > 0 && warnings)
    warnings->push_back(std::to_string(n_missing) + " layout channels are not in " + what + " (" + missing +
                        (n_missing > 5 ? ", ..." : "") + "): their sensors are measured on fewer axes");
  return out;
}

long time_zero(const VendorSamples& v, const RawInputOptions& o, const std::string& what) {
  if (std::isfinite(o.t0)) {
    if (o.t0 < 0) throw InputError("t0: must be non-negative");  // the CLI names the flag
    return std::lround(o.t0 * v.sample_rate);
  }
  if (o.trigger.empty()) throw InputError(what + ": trigger: give a trigger channel or t0 (s): where time 0 of the schedule is");
  const auto it = std::find(v.names.begin(), v.names.end(), o.trigger);
  if (it == v.names.end()) throw InputError("trigger: no channel \"" + o.trigger + "\" in " + what);
  return first_rising_edge(*v.data, v.samples, v.names.size(), static_cast<size_t>(it - v.names.begin()),
                           what + ": trigger " + o.trigger);
}

}  // namespace

long first_rising_edge(const std::vector<double>& d, long samples, size_t C, size_t c, const std::string& what) {
  double peak = 0;
  for (long n = 0; n < samples; ++n) peak = std::max(peak, std::abs(d[n * C + c]));
  if (!(peak > 0)) throw InputError(what + ": the channel is flat: no rising edge");
  const double thr = 0.5 * peak;
  for (long n = 1; n < samples; ++n)
    if (d[(n - 1) * C + c] < thr && d[n * C + c] >= thr) return n;
  throw InputError(what + ": no rising edge (the channel never goes from below to above half its peak)");
}

namespace {

// samples[n, k] = data[n, col[k]] (row by row: sample-major in and out, one pass over
// memory). In place when the buffer is consumable: row n's picks go through a row of
// scratch to row n of the compacted matrix, which ends before row n + 1 of the input
// begins (M <= C), so no row is overwritten before it is read.
void pick_columns(const VendorSamples& v, const std::vector<size_t>& col, std::vector<double>* samples) {
  const size_t C = v.names.size(), M = col.size(), N = static_cast<size_t>(v.samples);
  if (v.consumable && v.consumable == v.data && M <= C) {
    std::vector<double>& d = *v.consumable;
    std::vector<double> row(M);
    for (size_t n = 0; n < N; ++n) {
      const double* in = d.data() + n * C;
      for (size_t k = 0; k < M; ++k) row[k] = in[col[k]];
      std::copy(row.begin(), row.end(), d.data() + n * M);
    }
    d.resize(N * M);
    *samples = std::move(d);
    return;
  }
  resize_large(samples, N * M);
  for (size_t n = 0; n < N; ++n) {
    const double* in = v.data->data() + n * C;
    double* out = samples->data() + n * M;
    for (size_t k = 0; k < M; ++k) out[k] = in[col[k]];
  }
}

}  // namespace

RecordingInfo vendor_recording(const VendorSamples& v, const Layout& L, const std::string& schedule_path,
                               const RawInputOptions& o, const std::string& what, std::vector<double>* samples) {
  if (schedule_path.empty()) throw InputError(what + ": schedule: a vendor file needs the drive program (opmloc.schedule/1)");
  return vendor_recording(v, L, read_schedule(schedule_path, L), o, what, schedule_path, samples);
}

RecordingInfo vendor_recording(const VendorSamples& v, const Layout& L, const ScheduleFile& sched,
                               const RawInputOptions& o, const std::string& what, const std::string& schedule_path,
                               std::vector<double>* samples) {
  const auto matched = match_channels(v, L, what, o.warnings);
  for (const auto& m : matched)  // a typo naming a sensor's channel: its drive would pass for an edge
    if (!o.trigger.empty() && !std::isfinite(o.t0) && v.names[m.second] == o.trigger)
      throw InputError("trigger: \"" + o.trigger + "\" is one of the layout's sensor channels in " + what +
                       ", not a trigger; name the trigger (stim) channel");
  const long t0 = time_zero(v, o, what);
  RecordingInfo info;
  info.sample_rate = v.sample_rate;
  info.samples = v.samples;
  info.frame = L.frame;
  info.line_frequency = v.line_frequency;
  info.schedule = to_recording_schedule(sched, L, v.sample_rate, static_cast<double>(t0), v.samples, schedule_path);
  info.protocol = infer_protocol(info.schedule);
  const size_t M = matched.size();
  std::vector<size_t> col(M);
  for (size_t k = 0; k < M; ++k) {
    info.channels.push_back(matched[k].first);
    col[k] = matched[k].second;
  }
  // Row by row (sample-major in and out: one pass over memory, where a column at a time
  // strides through the whole file per channel; issue 25).
  pick_columns(v, col, samples);
  // At the range within float32's resolution (a vendor file's 4e-9 is 3.99999998e-9).
  const auto nonlinear = flag_nonlinear(*samples, v.samples, M, linear_range_of(L, o) * (1 - 1e-6));
  for (size_t k = 0; k < M; ++k) {
    const int ch = static_cast<int>(k);
    info.flags.insert(info.flags.end(), nonlinear[k].begin(), nonlinear[k].end());
    for (const auto& [a, b] : v.gaps) info.flags.push_back({ch, a, b, SampleFlagKind::kDead});
    for (const Span& s : info.schedule)  // an emitter does not measure while it emits
      if (s.source == info.channels[k].sensor) info.flags.push_back({ch, s.start, s.stop, SampleFlagKind::kBlind});
  }
  validate_recording(info, L, what);
  return info;
}

namespace {
// A measurement of a receiver that has rows only for `axes` (ascending, of n): its rows
// placed at those axes, the others no reading.
void complete_rows(Measurement* m, const std::vector<int>& axes, int n) {
  constexpr double kNoReadingSigma = 1e-2;  // T: the couplings format's largest sigma
  const int m_cols = static_cast<int>(m->coupling.cols()), k = static_cast<int>(axes.size());
  Eigen::MatrixXd c = Eigen::MatrixXd::Zero(n, m_cols), q = Eigen::MatrixXd::Zero(n, m_cols);
  Eigen::MatrixXd cov = Eigen::MatrixXd::Identity(n * m_cols, n * m_cols) * (kNoReadingSigma * kNoReadingSigma);
  for (int r = 0; r < k; ++r) {
    c.row(axes[r]) = m->coupling.row(r);
    if (m->quadrature.size() > 0) q.row(axes[r]) = m->quadrature.row(r);
    for (int r2 = 0; r2 < k && m->covariance.size() > 0; ++r2)
      cov.block(axes[r] * m_cols, axes[r2] * m_cols, m_cols, m_cols) =
          m->covariance.block(r * m_cols, r2 * m_cols, m_cols, m_cols);
  }
  m->coupling = c;
  if (m->quadrature.size() > 0) m->quadrature = q;
  if (m->covariance.size() > 0) m->covariance = cov;
}
}  // namespace

int conform_couplings(CouplingSet* set, const RecordingInfo& info, const Layout* L, std::vector<std::string>* warnings) {
  std::map<std::string, std::vector<int>> axes;  // receiver -> its recorded axes, in the demodulator's row order
  for (const RecChannel& ch : info.channels) axes[ch.sensor].push_back(ch.axis);
  std::vector<Measurement> kept;
  int dropped = 0;
  std::string first;
  std::set<std::pair<std::string, int>> no_reading;  // (receiver, axis) completed as no reading
  for (Measurement& m : set->measurements) {
    if (L) {
      const auto r = L->find(m.receiver);
      const auto it = axes.find(m.receiver);
      if (r && r->is_sensor() && it != axes.end()) {
        const int n = L->sensor(r->sensor()).model.n();
        std::vector<int> a = it->second;
        const bool ascending = std::is_sorted(a.begin(), a.end()) && std::adjacent_find(a.begin(), a.end()) == a.end();
        if (ascending && static_cast<int>(a.size()) == m.coupling.rows() && static_cast<int>(a.size()) < n &&
            !a.empty() && a.front() >= 0 && a.back() < n)
        {
          complete_rows(&m, a, n);
          for (int k = 0; k < n; ++k)
            if (!std::binary_search(a.begin(), a.end(), k)) no_reading.insert({m.receiver, k});
        }
      }
    }
    const std::string why = value_problem(m);
    if (why.empty()) {
      kept.push_back(std::move(m));
      continue;
    }
    if (dropped++ == 0) first = m.source + " -> " + m.receiver + ": " + why;
  }
  set->measurements = std::move(kept);
  for (const auto& [id, axis] : no_reading) {  // reported by localize with the poses
    Diagnostic d;
    d.kind = FaultKind::kDeadAxis;
    d.sensors = {id};
    d.axis = axis;
    d.repaired = true;
    d.evidence = "the channel is not in the recording: no reading, left out";
    set->diagnostics.push_back(std::move(d));
  }
  if (dropped > 0 && warnings)
    warnings->push_back(std::to_string(dropped) + " pairs left out: their values are no magnetometer's (first: " + first +
                        "); check the sample rate, the calibration factors and time 0 (the trigger, t0)");
  return dropped;
}

VendorSamples fil_vendor_samples(const FilRaw& B, const std::string& path, std::vector<std::string>* warnings) {
  VendorSamples v;
  v.names = B.names;
  std::string bad;  // status=bad in _channels.tsv: left out (no name the layout can pick)
  int n_bad = 0;
  for (size_t c = 0; c < v.names.size(); ++c)
    if (c < B.status.size() && B.status[c] == "bad") {
      if (n_bad++ < 5) bad += (bad.empty() ? "" : ", ") + v.names[c];
      v.names[c].clear();
    }
  if (n_bad > 0 && warnings)
    warnings->push_back(std::to_string(n_bad) + " channels marked bad in the _channels.tsv of " + path + " (" + bad +
                        (n_bad > 5 ? ", ..." : "") + "): left out");
  v.sample_rate = B.sample_rate;
  v.line_frequency = B.line_frequency;
  v.samples = B.samples;
  v.data = &B.data;
  return v;
}

void RawInputOptions::validate() const {
  if (!(linear_range >= 0 && linear_range <= 1)) throw InputError("linear_range: expected 0 (the layout's) to 1 T");
  if (!std::isnan(t0) && !(t0 >= 0 && t0 <= 1e6)) throw InputError("t0: expected 0 to 1e6 s");
  if (!std::isnan(t0) && !trigger.empty()) throw InputError("trigger: give a trigger channel or t0, not both");
}

RecordingInfo read_any_recording(const std::string& path, const RawInputOptions& o, std::vector<double>* samples) {
  o.validate();
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) {
    if (!o.schedule.empty() || !o.trigger.empty() || std::isfinite(o.t0))
      throw InputError("schedule: a recording directory carries its own schedule and time 0 (schedule, trigger and t0 are for vendor files)");
    RecordingInfo info = read_recording(path, samples);
    if (!o.layout.empty()) validate_recording(info, read_layout(o.layout), path + "/recording.json");
    return info;
  }
  const bool fif = ends_with(path, ".fif") || ends_with(path, ".fif.gz");
  const bool fil = ends_with(path, "_meg.bin");
  if (!fif && !fil) throw InputError(path + ": expected a recording directory, a .fif file or a FIL _meg.bin");
  if (o.layout.empty()) throw InputError(path + ": layout: a vendor file needs the layout (its channel names)");
  const Layout L = [&] {
    StageTimer t("read: layout");
    return read_layout(o.layout);
  }();
  VendorSamples v;
  FifRaw F;
  FilRaw B;
  if (fif) {
    if (ends_with(path, ".gz")) throw InputError(path + ": compressed FIF: decompress it first (gunzip)");
    StageTimer t("read: FIF file");
    F = read_fif_raw(path);
    for (const auto& c : F.channels) v.names.push_back(c.name);
    v.sample_rate = F.sample_rate;
    v.samples = F.samples;
    v.data = v.consumable = &F.data;
    v.gaps = F.skips;
  } else {
    B = read_fil_raw(path);
    v = fil_vendor_samples(B, path, o.warnings);
    v.consumable = &B.data;
  }
  StageTimer t("read: schedule, channels, flags");
  return vendor_recording(v, L, o.schedule, o, path, samples);
}

}  // namespace opmloc
