#include "acquisition/recording_simulator.h"

#include <array>

#include "acquisition/faults.h"
#include "acquisition/span_check.h"

#include <cmath>
#include <limits>
#include <memory>
#include <random>
#include <sstream>

#include "acquisition/coupling_simulator.h"
#include "io/file_util.h"
#include "physics/closed_loop.h"
#include "physics/rotation.h"

namespace opmloc {

AmbientModel ambient_preset(const std::string& name) {
  AmbientModel a;
  if (name == "unshielded") {
    a.static_offset = 0.3e-9;  // what the sensors' field nulling leaves
    a.drift = 1.5e-9;
    a.drift_gradient = 5e-9;   // T/m
    a.line = 150e-12;
    a.line_gradient = 1e-9;    // T/m
  } else if (name == "shielded") {
    a.static_offset = 0.05e-9;
    a.drift = 15e-12;
    a.drift_gradient = 50e-12;
    a.line = 1.5e-12;
    a.line_gradient = 10e-12;
  } else if (name != "none") {
    throw InputError("ambient: expected shielded, unshielded or none, got \"" + name + "\"");
  }
  return a;
}

namespace {

// Walsh codes of length 4 orthogonal to each other and to the constant.
const int kWalsh[3][4] = {{1, -1, 1, -1}, {1, 1, -1, -1}, {1, -1, -1, 1}};
// Carrier plan (Hz): spread over 10-100 Hz, clear of the 50 Hz line, alternating per source.
const double kSpreadSets[2][3] = {{18.0, 42.0, 78.0}, {22.0, 54.0, 90.0}};
const double kCdmCarriers[6] = {18.0, 30.0, 42.0, 54.0, 78.0, 90.0};
constexpr double kMinSamplesPerSource = 64;
constexpr size_t kMaxSimultaneousSources = 1024;

}  // namespace

void RecordingSimOptions::validate() const {
  auto positive = [](double v, const char* name, double hi) {
    if (!(v > 0) || !(v <= hi)) throw InputError(std::string(name) + ": must be positive and at most " + format_number(hi, "%g"));
  };
  positive(sample_rate, "sample_rate", 1e6);
  positive(duration_per_source, "duration_per_source", 3600);
  if (!(noise_density >= 0) || noise_density > 1e-9) throw InputError("noise_density: must be in [0, 1e-9] T/sqrt(Hz)");
  if (!(corner_frequency >= 0) || corner_frequency > 1e3) throw InputError("corner_frequency: must be in [0, 1000] Hz");
  if (!(linear_range > 0) || !(saturation > linear_range) || saturation > 1e-3)
    throw InputError("linear_range/saturation: need 0 < linear range < saturation <= 1 mT");
  positive(zone_radius, "zone_radius", 10.0);
  if (!(duration >= 0) || duration > 3600 * 24) throw InputError("duration: must be in [0, 86400] s");
  for (double f : fdm_frequencies)
    if (!(f > 0) || f >= 0.5 * sample_rate) throw InputError("fdm_frequencies: every carrier must be in (0, sample_rate / 2)");
  if (!(carrier >= 0) || carrier >= 0.5 * sample_rate) throw InputError("carrier: must be in [0, sample_rate / 2)");
  if (!(bandwidth_lo >= 0) || !(bandwidth_hi >= bandwidth_lo) || bandwidth_hi > 0.5 * sample_rate)
    throw InputError("bandwidth_hz: expected 0 <= LO <= HI <= sample_rate / 2");
  if ((bandwidth_lo > 0) != (bandwidth_hi > 0)) throw InputError("bandwidth_hz: give both LO and HI, positive");
  if (!(delay >= 0) || delay > 1.0) throw InputError("delay: must be in [0, 1] s");
  if (!(motion_step > 0)) throw InputError("motion_step: must be positive");
  if (!(brain_field >= 0) || brain_field > 1e-6) throw InputError("brain_field: must be in [0, 1e-6] T");
  if (!(band_lo >= 0) || !(band_hi >= band_lo) || band_hi >= 0.5 * sample_rate)
    throw InputError("band: expected 0 <= LO <= HI < sample_rate / 2 Hz");
  for (double f : fdm_frequencies)
    if (in_band(f)) throw InputError("fdm_frequencies: " + format_number(f, "%g") + " Hz is inside the band");
  if (carrier > 0 && in_band(carrier)) throw InputError("carrier: " + format_number(carrier, "%g") + " Hz is inside the band");
}

namespace {

// ---------------------------------------------------------------------------------------
// Schedule

struct SchedulePlan {
  std::vector<Span> spans;
  long samples = 0;
};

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
  plan.samples = cursor;
  return plan;
}

// ---------------------------------------------------------------------------------------
// Ambient field: slow uniform drift and drifting gradient, line frequency and harmonics
// with gradients, a static offset per channel.

Mat3d random_traceless_symmetric(std::mt19937_64& rng, double scale) {
  std::normal_distribution<double> g;
  Mat3d G;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) G(i, j) = g(rng);
  G = 0.5 * (G + G.transpose());
  G -= (G.trace() / 3.0) * Mat3d::Identity();
  return G * (scale / G.norm());
}

class AmbientField {
 public:
  AmbientField(const AmbientModel& amb, const Layout& L, int channels, std::mt19937_64& rng) {
    std::normal_distribution<double> g;
    std::uniform_real_distribution<double> uphase(0.0, 2.0 * kPi);
    for (double P : {17.0, 43.0, 101.0}) {
      const Vec3d v(g(rng), g(rng), g(rng));
      const Mat3d G = random_traceless_symmetric(rng, amb.drift_gradient / std::sqrt(3.0));
      slow_.push_back({v.normalized() * (amb.drift / std::sqrt(3.0)), G, P, uphase(rng)});
    }
    const double harm[5] = {1.0, 0.3, 0.45, 0.1, 0.15};
    for (int h = 0; h < 5; ++h) {
      const Vec3d v(g(rng), g(rng), g(rng));
      const Mat3d G = random_traceless_symmetric(rng, amb.line_gradient * harm[h]);
      lines_.push_back({v.normalized() * (amb.line * harm[h]), G, amb.line_frequency * (h + 1), uphase(rng)});
    }
    offset_.resize(channels);
    for (auto& v : offset_) v = amb.static_offset * g(rng);
    centre_ = Vec3d::Zero();
    for (const auto& e : L.sensors()) centre_ += e.pose.position;
    centre_ /= std::max(1, L.num_sensors());
  }
  /// Uniform field and gradient (outer frame) at time t (s).
  void at(double t, Vec3d* B, Mat3d* G) const {
    *B = Vec3d::Zero();
    *G = Mat3d::Zero();
    for (const auto& s : slow_) {
      const double v = std::sin(2.0 * kPi * t / s.period + s.phase);
      *B += v * s.amp;
      *G += v * s.grad;
    }
    for (const auto& l : lines_) {
      const double v = std::cos(2.0 * kPi * l.freq * t + l.phase);
      *B += v * l.amp;
      *G += v * l.grad;
    }
  }
  double offset(int c) const { return offset_[c]; }
  const Vec3d& centre() const { return centre_; }

 private:
  struct Slow { Vec3d amp; Mat3d grad; double period, phase; };
  struct Line { Vec3d amp; Mat3d grad; double freq, phase; };
  std::vector<Slow> slow_;
  std::vector<Line> lines_;
  std::vector<double> offset_;
  Vec3d centre_;
};

// 1/f noise: a bank of AR(1) processes whose Lorentzians sum to rho^2 fc / f, plus white.
class SensorNoise {
 public:
  SensorNoise(double rho, double fc, double fs, int channels, std::mt19937_64& rng) : white_(rho * std::sqrt(fs / 2.0)) {
    std::normal_distribution<double> g;
    if (fc > 0) {
      std::vector<double> fk;
      for (double f = 0.01; f < std::min(200.0, fs / 4); f *= std::sqrt(10.0)) fk.push_back(f);
      double S = 0;
      for (double f : fk) S += 1.0 / (f * (1.0 + (fc / f) * (fc / f)));
      const double c = rho * rho / S;  // S(fc) = rho^2
      for (double f : fk) {
        const double a = std::exp(-2.0 * kPi * f / fs);
        alpha_.push_back(a);
        beta_.push_back((1.0 - a) * std::sqrt((c / f) * fs / 2.0));
      }
    }
    const size_t P = alpha_.size();
    state_.resize(static_cast<size_t>(channels) * P);
    for (int ch = 0; ch < channels; ++ch)
      for (size_t k = 0; k < P; ++k)
        state_[ch * P + k] = g(rng) * beta_[k] / std::sqrt(1.0 - alpha_[k] * alpha_[k]);
  }
  double next(int ch, std::mt19937_64& rng) {
    double noise = white_ * g_(rng);
    const size_t P = alpha_.size();
    for (size_t k = 0; k < P; ++k) {
      double& st = state_[ch * P + k];
      st = alpha_[k] * st + beta_[k] * g_(rng);
      noise += st;
    }
    return noise;
  }

 private:
  double white_;
  std::vector<double> alpha_, beta_, state_;
  std::normal_distribution<double> g_;
};

// First-order low-pass, bilinear transform prewarped at the cut-off; fc 0: flat.
struct LowPass {
  double k = 0;  // 1 / tan(pi fc / fs)
  double x1 = 0, y1 = 0;
  bool primed = false;
  double step(double x) {
    if (k == 0) return x;
    if (!primed) {  // start in the steady state of the first input
      x1 = y1 = x;
      primed = true;
    }
    const double y = (x + x1 - (1.0 - k) * y1) / (1.0 + k);
    x1 = x;
    y1 = y;
    return y;
  }
};

// Couplings (per span of a group, per sensor: n x m) of the physical array, closed loop
// included: the feedback of every closed-loop sensor, the emitter excluded.
struct GroupCouplings {
  std::vector<std::vector<CouplingMatrix<double>>> C;  // [span in group][sensor]
};

GroupCouplings group_couplings(const Layout& P, const std::vector<const Span*>& spans, FieldModel model) {
  GroupCouplings out;
  const int N = P.num_sensors();
  const std::unique_ptr<ClosedLoopNetwork> net = closed_loop_network(P, model);
  std::vector<ReceiverAxes> axes;
  std::vector<Pose> poses;
  for (const auto& e : P.sensors()) {
    axes.push_back(ReceiverAxes::physical(e.model, e.gains));
    poses.push_back(e.pose);
  }
  for (const Span* sp : spans) {
    const EmitterRef ref = P.ref(sp->source);
    const Element& src = P.element(ref);
    std::vector<CouplingMatrix<double>> C(N);
    if (net) {  // closed loop: the readings of the whole network for this emitter
      const Pose pe = ref.is_head_coil() ? Pose{src.pose.position, Mat3d::Identity()} : src.pose;
      const auto z = closed_loop_readings(*net, EmitterCoils::of(src.model), pe, ref.is_sensor() ? ref.index : -1, axes,
                                          poses, model);
      for (int r = 0; r < N; ++r)
        if (z[r].size() > 0) C[r] = z[r];
    } else {
      for (int r = 0; r < N; ++r)
        if (!(ref.is_sensor() && ref.index == r) && P.sensors()[r].model.n() > 0)
          C[r] = element_coupling(src, P.sensors()[r], model);
    }
    out.C.push_back(std::move(C));
  }
  return out;
}

// ---------------------------------------------------------------------------------------
// The sample loop.

struct Channels {
  std::vector<int> base;  // first channel of each sensor
  int count = 0;
};

Channels make_channels(const Layout& L, RecordingInfo* info) {
  Channels c;
  for (int i = 0; i < L.num_sensors(); ++i) {
    c.base.push_back(static_cast<int>(info->channels.size()));
    for (int a = 0; a < L.sensors()[i].model.n(); ++a) info->channels.push_back({L.sensors()[i].id, a});
  }
  c.count = static_cast<int>(info->channels.size());
  return c;
}

class SampleLoop {
 public:
  SampleLoop(const Layout& truth, const RecordingSimOptions& o, RecordingInfo* info, const Channels& ch,
             std::vector<double>* samples)
      : T_(truth), o_(o), info_(*info), ch_(ch), y_(*samples), rng_(o.seed), amb_(ambient_preset(o.ambient), truth, ch.count, rng_),
        noise_(o.noise_density, o.corner_frequency, o.sample_rate, ch.count, rng_) {
    groups_ = simultaneous_spans(info_);
    flag_.assign(ch.count, std::vector<char>(info_.samples, 0));
    lp_.resize(ch.count);
    if (o.bandwidth_hi > 0) {
      std::mt19937_64 r2(o.seed ^ 0x62616e64ULL);
      std::uniform_real_distribution<double> u(o.bandwidth_lo, o.bandwidth_hi);
      for (int i = 0; i < truth.num_sensors(); ++i) {
        const double fc = u(r2);
        bandwidth_.push_back(fc);
        for (int a = 0; a < truth.sensors()[i].model.n(); ++a)
          lp_[ch.base[i] + a].k = 1.0 / std::tan(kPi * fc / o.sample_rate);
      }
    }
    for (auto& m : moves_ = o.faults.moves) {
      if (m.time == FaultSpec::Move::kAfterEmission)  // right after its last emission
        for (const Span& s : info_.schedule)
          if (s.source == m.id) m.time = std::max(m.time, s.stop / o.sample_rate);
      if (m.time < 0) m.time = 0.5 * info_.samples / o.sample_rate;
    }
    std::vector<std::pair<std::string, int>> names;
    for (const RecChannel& c : info_.channels) names.emplace_back(c.sensor, c.axis);
    recorder_ = channel_faults(o.faults, names);
  }

  void run();
  const std::vector<double>& bandwidths() const { return bandwidth_; }
  const std::vector<FaultSpec::Move>& moves() const { return moves_; }
  void write_flags();

 private:
  int group_at(double n) {  // the group emitting at (fractional) sample n, or -1
    while (gcur_ + 1 < static_cast<int>(groups_.size()) && info_.schedule[groups_[gcur_ + 1].front()].start <= n) ++gcur_;
    if (gcur_ < 0 && !groups_.empty() && info_.schedule[groups_[0].front()].start <= n) gcur_ = 0;
    if (gcur_ < 0) return -1;
    const Span& s = info_.schedule[groups_[gcur_].front()];
    return (n >= s.start && n < s.stop) ? gcur_ : -1;
  }
  long epoch_at(double t) const {
    if (o_.layout_at) return static_cast<long>(std::floor(t / o_.motion_step));
    long e = 0;
    for (const auto& m : moves_) e += t >= m.time;
    return e;
  }
  Layout physical_at(double t) const {
    FaultSpec f = o_.faults;
    f.moves = moves_;
    const Layout base = o_.layout_at ? o_.layout_at(t) : T_;
    return f.empty() ? base : apply_faults(base, f, t, o_.seed);
  }
  void sample(long n);
  // The brain source's time course (1 at its peak component) and its dipole field per
  // unit of it at point p (outer frame).
  static double brain_waveform(double t) {
    return std::sin(2.0 * kPi * 6.0 * t + 0.3) + 0.7 * std::sin(2.0 * kPi * 11.0 * t + 1.1);
  }
  Vec3d brain_dipole_field(const Vec3d& p) const {
    constexpr double kMu0Over4Pi = 1e-7, kRef = 0.07;
    const Vec3d m = o_.brain_axis.normalized() * (o_.brain_field * kRef * kRef * kRef / (2.0 * kMu0Over4Pi));
    const Vec3d d = p - (amb_.centre() + o_.brain_offset);
    const double r = d.norm();
    if (!(r > 1e-3)) return Vec3d::Zero();
    const Vec3d u = d / r;
    return kMu0Over4Pi * (3.0 * u * u.dot(m) - m) / (r * r * r);
  }

  const Layout& T_;
  const RecordingSimOptions& o_;
  RecordingInfo& info_;
  const Channels& ch_;
  std::vector<double>& y_;
  std::mt19937_64 rng_;
  AmbientField amb_;
  SensorNoise noise_;
  std::vector<std::vector<size_t>> groups_;
  std::vector<std::vector<char>> flag_;  // 0 ok, 1 blind, 2 nonlinear, 3 saturated
  std::vector<LowPass> lp_;
  std::vector<double> bandwidth_;
  std::vector<FaultSpec::Move> moves_;
  std::vector<ChannelFault> recorder_;  // per channel: flat-axis, clip (in the samples only)
  int gcur_ = -1;
  // Cache of the couplings for (group, epoch).
  int cached_group_ = -2;
  long cached_epoch_ = -1;
  Layout physical_;
  GroupCouplings couplings_;
  std::vector<const Span*> spans_;
  std::vector<std::array<double, 3>> drive_now_;  // per span of the group: each coil's drive at this sample
};

void SampleLoop::sample(long n) {
  const double fs = o_.sample_rate;
  const double nd = n - o_.delay * fs;  // the chain's delay: the field at t - delay
  const double td = nd / fs;
  const int g = group_at(nd);
  const long epoch = epoch_at(td);
  if (g != cached_group_ || epoch != cached_epoch_ || cached_group_ == -2) {
    // The layout of a motion step at its middle (the track is sampled there too).
    physical_ = physical_at(o_.layout_at ? (epoch + 0.5) * o_.motion_step : td);
    spans_.clear();
    if (g >= 0)
      for (size_t si : groups_[g]) spans_.push_back(&info_.schedule[si]);
    couplings_ = group_couplings(physical_, spans_, o_.model);
    cached_group_ = g;
    cached_epoch_ = epoch;
  }
  Vec3d Bu;
  Mat3d Gr;
  amb_.at(td, &Bu, &Gr);
  const double brain_s = brain_waveform(td);
  std::vector<std::array<double, 3>>& w = drive_now_;
  w.resize(spans_.size());
  std::vector<bool> blind(T_.num_sensors(), false);
  for (size_t ai = 0; ai < spans_.size(); ++ai) {
    w[ai][0] = w[ai][1] = w[ai][2] = 0.0;
    for (const auto& d : spans_[ai]->drives) w[ai][d.coil] = drive_value(d, nd, fs);
    const EmitterRef r = physical_.ref(spans_[ai]->source);
    if (r.is_sensor()) blind[r.index] = true;
  }
  double* row = &y_[static_cast<size_t>(n) * ch_.count];
  for (int r = 0; r < physical_.num_sensors(); ++r) {
    const Element& e = physical_.sensors()[r];
    const int nr = e.model.n();
    if (nr == 0) continue;
    Vec3d Bamb = Bu + Gr * (e.pose.position - amb_.centre());
    if (o_.brain_field > 0) Bamb += brain_s * brain_dipole_field(e.pose.position);
    Bamb = e.pose.R.transpose() * Bamb;
    for (int a = 0; a < nr; ++a) {
      const int c = ch_.base[r] + a;
      double x = amb_.offset(c) + e.gains[a] * e.model.measure_axes[a].dot(Bamb);
      if (blind[r] && !o_.render_drives) {  // the twin: the same random stream, no emission
        row[c] = x;
        continue;
      }
      if (blind[r]) {  // the emitter is blind while it emits
        row[c] = std::numeric_limits<double>::quiet_NaN();
        flag_[c][n] = 1;
        continue;
      }
      for (size_t ai = 0; ai < spans_.size() && o_.render_drives; ++ai)
        for (int j = 0; j < static_cast<int>(spans_[ai]->drives.size()); ++j) {
          const int coil = spans_[ai]->drives[j].coil;
          x += couplings_.C[ai][r](a, coil) * w[ai][coil];
        }
      x = lp_[c].step(x) + noise_.next(c, rng_);
      const double ax = std::abs(x);
      if (ax > o_.linear_range) {
        const double span = o_.saturation - o_.linear_range;
        const double y = o_.linear_range + span * std::tanh((ax - o_.linear_range) / span);
        flag_[c][n] = ax >= o_.saturation ? 3 : 2;
        x = x > 0 ? y : -y;
      }
      row[c] = recorder_[c].apply(x);
    }
  }
}

void SampleLoop::run() {
  const long N = info_.samples;
  const long report = std::max<long>(1, N / 100);
  for (long n = 0; n < N; ++n) {
    sample(n);
    if (o_.progress && (n % report == 0 || n == N - 1)) o_.progress(static_cast<double>(n + 1) / N);
  }
}

void SampleLoop::write_flags() {
  const SampleFlagKind kinds[4] = {SampleFlagKind::kOther, SampleFlagKind::kBlind, SampleFlagKind::kNonlinear,
                                   SampleFlagKind::kSaturated};
  const long N = info_.samples;
  for (int c = 0; c < ch_.count; ++c) {
    long n = 0;
    while (n < N) {
      if (!flag_[c][n]) { ++n; continue; }
      const char k = flag_[c][n];
      long e = n;
      while (e < N && flag_[c][e] == k) ++e;
      info_.flags.push_back({c, n, e, kinds[static_cast<int>(k)]});
      n = e;
    }
  }
}

Json simulation_json(const RecordingSimOptions& o, const AmbientModel& amb, const SampleLoop& loop,
                     const Layout& truth, double acquisition_time) {
  Json j{{"noise_density", o.noise_density},
         {"corner_frequency", o.corner_frequency},
         {"ambient", o.ambient},
         {"line_frequency", amb.line_frequency},
         {"linear_range", o.linear_range},
         {"saturation", o.saturation},
         {"duration_per_source", o.duration_per_source},
         {"zone_radius", o.zone_radius},
         {"seed", o.seed},
         {"acquisition_time", acquisition_time}};
  if (o.delay > 0 || !loop.bandwidths().empty()) {
    Json bw = Json::object();
    for (size_t i = 0; i < loop.bandwidths().size(); ++i) bw[truth.sensors()[i].id] = loop.bandwidths()[i];
    j["response"] = Json{{"delay_s", o.delay}, {"bandwidth_hz", bw}};
  }
  if (!o.faults.empty()) {
    FaultSpec f = o.faults;
    f.moves = loop.moves();
    j["faults"] = faults_to_json(f);
  }
  return j;
}

}  // namespace

RecordingInfo plan_acquisition(const Layout& truth, const RecordingSimOptions& o) {
  o.validate();
  RecordingInfo info;
  info.sample_rate = o.sample_rate;
  info.protocol = to_string(o.protocol);
  info.frame = truth.frame;
  Channels ch = make_channels(truth, &info);
  SchedulePlan plan = build_schedule(truth, o);
  if (static_cast<double>(plan.samples) * std::max(1, ch.count) > kMaxSimulatedValues)
    throw InputError("duration: the recording would hold more than 2e9 values; shorten it");
  info.schedule = std::move(plan.spans);
  info.samples = plan.samples;
  for (const auto& g : simultaneous_spans(info))
    if (g.size() > kMaxSimultaneousSources)
      throw InputError("schedule: more than " + std::to_string(kMaxSimultaneousSources) + " sources emitting at the same time");
  info.line_frequency = ambient_preset(o.ambient).line_frequency;
  if (const std::string why = o.allow_short_spans ? "" : short_drive(info); !why.empty())
    throw InputError("duration_per_source: " + why);
  return info;
}

SimulatedRecording simulate_recording(const Layout& truth, const RecordingSimOptions& o) {
  SimulatedRecording out;
  out.info = plan_acquisition(truth, o);
  RecordingInfo& info = out.info;
  info.channels.clear();
  const Channels ch = make_channels(truth, &info);
  out.acquisition_time = info.samples / o.sample_rate;
  out.samples.assign(static_cast<size_t>(info.samples) * ch.count, 0.0);
  SampleLoop loop(truth, o, &info, ch, &out.samples);
  loop.run();
  loop.write_flags();
  const AmbientModel amb = ambient_preset(o.ambient);
  info.simulation = simulation_json(o, amb, loop, truth, out.acquisition_time);
  info.line_frequency = amb.line_frequency;
  return out;
}

}  // namespace opmloc
