// opmloc/acquisition/emission_plan.cpp — the spans of a simulated acquisition (emission_plan.h).
#include "acquisition/emission_plan.h"

#include <cmath>

#include "acquisition/schedule.h"
#include "io/file_util.h"

namespace opmloc {

namespace {

// Walsh codes of length 4 orthogonal to each other and to the constant.
const int kWalsh[3][4] = {{1, -1, 1, -1}, {1, 1, -1, -1}, {1, -1, -1, 1}};
// Carrier plan (Hz): spread over 10-100 Hz, clear of the 50 Hz line, alternating per source.
const double kSpreadSets[2][3] = {{18.0, 42.0, 78.0}, {22.0, 54.0, 90.0}};
const double kCdmCarriers[6] = {18.0, 30.0, 42.0, 54.0, 78.0, 90.0};
constexpr double kMinSamplesPerSource = 64;

std::vector<std::string> source_order(const Layout& L, const RecordingSimOptions& o) {
  std::vector<std::string> order = o.source_order;
  if (order.empty()) {
    for (const auto& e : L.sensors())
      if (e.model.m() > 0) order.push_back(e.id);
    for (const auto& e : L.sources()) order.push_back(e.id);
    for (const auto& e : L.head_coils()) order.push_back(e.id);
  }
  for (const auto& id : order) {
    if (!L.contains(id)) throw InputError("source_order: unknown id \"" + id + "\"");
    if (L.element(L.ref(id)).model.m() == 0) throw InputError("source_order: \"" + id + "\" has no coils");
  }
  return order;
}

constexpr double kLine = 50.0;

// Carriers outside the band: `step` multiples from `lo` up to `hi`, 2 Hz clear of the band
// and 3 Hz of the line harmonics.
std::vector<double> carriers_outside_band(const RecordingSimOptions& o, double lo, double hi, double step) {
  std::vector<double> out;
  for (double f = lo; f <= hi + 1e-9; f += step) {
    const double line = std::abs(f - kLine * std::round(f / kLine));
    if (line >= 3.0 && !(f >= o.band_lo - 2.0 && f <= o.band_hi + 2.0)) out.push_back(f);
  }
  return out;
}

// Six carriers spread over what the band leaves (the two spread sets interleaved).
std::vector<double> spread_outside_band(const RecordingSimOptions& o) {
  const std::vector<double> a = carriers_outside_band(o, 10.0, std::min(0.1 * o.sample_rate, 200.0), 2.0);
  if (a.size() < 6) throw InputError("band: leaves fewer than 6 carriers between 10 and min(fs / 10, 200) Hz");
  std::vector<double> six;
  for (int i = 0; i < 6; ++i) six.push_back(a[static_cast<size_t>(std::lround((i + 0.5) / 6.0 * (a.size() - 1)))]);
  return six;
}

// The carriers of the k-th span's coils.
std::vector<double> carriers_for(const RecordingSimOptions& o, int m, size_t k) {
  std::vector<double> c(m);
  const bool band = o.has_band();
  const std::vector<double> six = band ? spread_outside_band(o) : std::vector<double>{};
  for (int j = 0; j < m; ++j) {
    if (o.protocol == Protocol::kCdm) {
      c[j] = o.carrier > 0 ? o.carrier : band ? six[k % 6] : kCdmCarriers[k % 6];
    } else if (o.protocol == Protocol::kFdm && !o.fdm_frequencies.empty()) {
      if (static_cast<int>(o.fdm_frequencies.size()) < m) throw InputError("fdm_frequencies: need one carrier per coil");
      c[j] = o.fdm_frequencies[j];
    } else if (o.protocol == Protocol::kTdm && o.carrier > 0) {
      c[j] = o.carrier;
    } else if (band) {
      c[j] = six[(k % 2) + 2 * (j % 3)];
    } else {
      c[j] = kSpreadSets[k % 2][j];
    }
  }
  return c;
}

Span make_span(const Layout& L, const RecordingSimOptions& o, const std::string& id, long start, long stop,
               const std::vector<double>& carriers, bool continuous) {
  const Element& src = L.element(L.ref(id));
  const int m = src.model.m();
  if (o.protocol == Protocol::kCdm && m > 3) throw InputError("protocol: cdm takes at most 3 coils per source");
  const long Ls = stop - start;
  Span sp;
  sp.source = id;
  sp.start = start;
  sp.stop = stop;
  // The emission zone applies to sensors as sources; a fixed source (a large coil set
  // meant for the whole array) is received by every sensor.
  for (const auto& r : L.sensors())
    if (r.id != id && r.model.n() > 0 &&
        (src.kind == ElementKind::kFixedSource || (r.pose.position - src.pose.position).norm() <= o.zone_radius))
      sp.receivers.push_back(r.id);
  for (int j = 0; j < m; ++j) {
    Drive d;
    d.coil = j;
    d.amplitude = src.model.coils[j].current;
    d.nominal_current = src.model.coils[j].current;
    d.start = start;
    d.stop = stop;
    d.frequency = carriers[j];
    if (!continuous && o.protocol == Protocol::kCdm) {
      d.code.assign(kWalsh[j], kWalsh[j] + 4);
      d.chip = Ls / 4;
    } else if (!continuous && o.protocol == Protocol::kTdm) {  // slot 0 off, slot j + 1 coil j
      const long slot = Ls / (m + 1);
      d.start = start + (j + 1) * slot;
      d.stop = j == m - 1 ? stop : start + (j + 2) * slot;
    }
    sp.drives.push_back(d);
  }
  if (!continuous && o.protocol == Protocol::kTdm) sp.off_slots.emplace_back(start, start + Ls / (m + 1));
  return sp;
}

// Every fixed source and head coil emits for the whole duration, each coil on its own
// carrier (multiples of 5 Hz in 15..95 Hz, line harmonics skipped): orthogonal over any
// window of a multiple of 0.2 s.
SchedulePlan continuous_schedule(const Layout& L, const RecordingSimOptions& o, long total) {
  if (total <= 0) throw InputError("duration: needed for continuous emission");
  std::vector<double> pool;
  if (o.has_band()) {
    pool = carriers_outside_band(o, 15.0, std::min(0.2 * o.sample_rate, 400.0), 5.0);
  } else {
    for (double f = 15; f < 100; f += 5)
      if (std::fmod(f, 50.0) != 0) pool.push_back(f);
  }
  SchedulePlan plan;
  size_t next = 0;
  std::vector<const Element*> emitters;
  for (const auto& e : L.sources()) emitters.push_back(&e);
  for (const auto& e : L.head_coils()) emitters.push_back(&e);
  for (const Element* e : emitters) {
    std::vector<double> carriers;
    for (int j = 0; j < e->model.m(); ++j) {
      if (next >= pool.size()) throw InputError("sources: more than 16 coils emitting at once");
      carriers.push_back(pool[next++]);
    }
    plan.spans.push_back(make_span(L, o, e->id, 0, total, carriers, true));
  }
  plan.samples = total;
  return plan;
}

// A given program: its spans in samples from time 0, the recording as long as the last.
SchedulePlan program_schedule(const Layout& L, const RecordingSimOptions& o) {
  double end = 0;
  for (const auto& t : o.program->timed) {
    if (t.t_start < 0) throw InputError("schedule: a span starts before time 0 (the recording's first sample)");
    end = std::max(end, t.t_stop);
  }
  SchedulePlan plan;
  plan.samples = std::lround(end * o.sample_rate);
  plan.spans = to_recording_schedule(*o.program, L, o.sample_rate, 0.0, plan.samples, "schedule");
  return plan;
}

}  // namespace

SchedulePlan build_schedule(const Layout& L, const RecordingSimOptions& o) {
  if (o.program) return program_schedule(L, o);
  const double fs = o.sample_rate;
  const long Ns = std::lround(o.duration_per_source * fs);
  if (Ns < kMinSamplesPerSource) throw InputError("duration_per_source: fewer than 64 samples per source");
  const long total = o.duration > 0 ? std::lround(o.duration * fs) : 0;
  if (o.continuous_fixed_sources && (L.num_sources() > 0 || L.num_head_coils() > 0))
    return continuous_schedule(L, o, total);
  const std::vector<std::string> order = source_order(L, o);
  SchedulePlan plan;
  long cursor = 0;
  do {
    for (const auto& id : order) {
      if (total > 0 && cursor + Ns > total) break;
      const int m = L.element(L.ref(id)).model.m();
      plan.spans.push_back(make_span(L, o, id, cursor, cursor + Ns, carriers_for(o, m, plan.spans.size()), false));
      cursor += Ns;
    }
  } while (total > 0 && cursor + Ns <= total);
  if (plan.spans.empty()) throw InputError("duration: shorter than one source span");
  if (!o.layout_at && plan.spans.size() < order.size())  // moving: the rotation runs on for as long as asked
    throw InputError(strformat("duration: %g s holds the spans of %zu of the %zu sources (%g s each): the other %zu "
                               "would never emit; give at least %g s, or a shorter duration_per_source",
                               o.duration, plan.spans.size(), order.size(), o.duration_per_source,
                               order.size() - plan.spans.size(), static_cast<double>(order.size() * Ns) / fs));
  plan.samples = cursor;
  return plan;
}

}  // namespace opmloc
