// opmloc/acquisition/recording_simulator.cpp — the sample loop of a simulated
// acquisition and its entry points. The emission plan is in emission_plan.cpp, the
// ambient field in ambient_field.h, the sensors' noise and response in sensor_chain.h.
#include "acquisition/recording_simulator.h"

#include <array>
#include <cmath>
#include <limits>
#include <memory>
#include <random>
#include <sstream>

#include "acquisition/ambient_field.h"
#include "acquisition/coupling_simulator.h"
#include "acquisition/emission_plan.h"
#include "acquisition/faults.h"
#include "acquisition/sensor_chain.h"
#include "acquisition/span_check.h"
#include "io/file_util.h"
#include "physics/closed_loop.h"
#include "physics/rotation.h"

namespace opmloc {

namespace {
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
  for (size_t i = 0; i < fdm_frequencies.size(); ++i)  // two coils on one carrier cannot be told apart
    for (size_t j = 0; j < i; ++j)
      if (fdm_frequencies[i] == fdm_frequencies[j])
        throw InputError(strformat("fdm_frequencies: the carriers must be distinct (%g Hz twice)", fdm_frequencies[i]));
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
      const bool after_emission = m.time == FaultSpec::Move::kAfterEmission;
      if (after_emission)  // right after its last emission
        for (const Span& s : info_.schedule)
          if (s.source == m.id) m.time = std::max(m.time, s.stop / o.sample_rate);
      if (m.time < 0) m.time = 0.5 * info_.samples / o.sample_rate;
      const double end = info_.samples / o.sample_rate;
      if (m.time >= end)
        throw InputError(strformat("faults: move:%s at %g s: the recording ends at %g s, so the sensor would never "
                                   "move; %s",
                                   m.id.c_str(), m.time, end,
                                   after_emission ? "it emits last: give a time instead of @emitted"
                                                  : "give a time before the end"));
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
  info.simulation = simulation_json(o, amb, loop, truth, out.acquisition_time).dump();
  out.moves = loop.moves();
  out.move_seed = o.seed;
  info.linear_range = o.linear_range;
  info.line_frequency = amb.line_frequency;
  return out;
}

}  // namespace opmloc
