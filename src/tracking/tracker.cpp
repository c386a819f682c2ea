#include "tracking/tracker.h"
#include "io/option_checks.h"

#include <algorithm>
#include <charconv>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <set>

#include <Eigen/Geometry>

#include "estimation/closed_loop_terms.h"
#include "estimation/gauge.h"
#include "io/file_util.h"
#include "io/parallel.h"
#include "math/stage_timer.h"
#include "network/localize.h"
#include "tracking/head_tracker.h"
#include "tracking/motion_models.h"

namespace opmloc {

Evolution evolution_from_string(const std::string& s, const std::string& what) {
  if (s == "auto") return Evolution::kAuto;
  if (s == "cv") return Evolution::kConstantVelocity;
  if (s == "identity") return Evolution::kIdentity;
  throw InputError(what + ": expected cv, identity or auto, got \"" + s + "\"");
}

TrackInit track_init_from_string(const std::string& s, const std::string& what) {
  if (s == "auto") return TrackInit::kAuto;
  if (s == "nominal") return TrackInit::kNominal;
  if (s == "batch") return TrackInit::kBatch;
  throw InputError(what + ": expected nominal, batch or auto, got \"" + s + "\"");
}

void set_process_noise(TrackerOptions* t, double q_position, double q_rotation, const std::string& what) {
  if (!(q_position >= 0 && q_rotation >= 0 && q_position <= 1e3 && q_rotation <= 1e3))
    throw InputError(what + ": give both, in [0, 1000]");
  t->custom_noise = true;
  t->ekf.q_position = q_position;
  t->ekf.q_rotation = q_rotation;
}

void TrackerOptions::validate() const {
  check_range(window, 0.0, 3600.0, "window", LowBound::kOpen);
  check_range(hop, 0.0, 3600.0, "hop", LowBound::kOpen);
  ekf.validate();
  demod.validate();
}

namespace {

using Clock = std::chrono::steady_clock;
double since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

struct Window {
  long a, b;
  const std::vector<size_t>* group;
};

void validate(const Layout& L, const RecordingInfo& info, const TrackerOptions& o) {
  o.validate();
  validate_recording(info, L, "recording");
  const double duration = info.samples / info.sample_rate;
  if (o.window > duration)
    throw InputError(strformat("window: %g s is longer than the recording (%g s): one window would hold all of it; "
                               "give a window of a fraction of the motion's time scale (default 0.2 s)",
                               o.window, duration));
}

// Windows in time order: sliding inside each group of simultaneous spans.
std::vector<Window> make_windows(const RecordingInfo& info, const std::vector<std::vector<size_t>>& groups,
                                 long W, long H) {
  std::vector<Window> windows;
  for (const auto& g : groups) {
    const Span& s = info.schedule[g.front()];
    if (s.stop - s.start <= W) {
      windows.push_back({s.start, s.stop, &g});
    } else {
      for (long a = s.start; a + W <= s.stop; a += H) windows.push_back({a, a + W, &g});
    }
  }
  std::sort(windows.begin(), windows.end(), [](const Window& x, const Window& y) { return x.a + x.b < y.a + y.b; });
  return windows;
}

// The evolution model and its process noise for the mode (see TrackerOptions::evolution).
EkfOptions filter_options(const TrackerOptions& o, bool fixed_only) {
  EkfOptions eo = o.ekf;
  eo.constant_velocity =
      o.evolution == Evolution::kConstantVelocity || (o.evolution == Evolution::kAuto && fixed_only);
  if (o.custom_noise) return eo;
  if (eo.constant_velocity) {
    eo.q_position = 1e-3;  // m^2/s^3: head accelerations of a few cm/s^2
    eo.q_rotation = 1.0;   // rad^2/s^3
  } else if (fixed_only) {
    eo.q_position = 2.5e-3;  // m^2/s: (5 cm/s)^2 per s
    eo.q_rotation = 0.25;    // rad^2/s
  } else {
    // m^2/s, rad^2/s: slow flex, ~100 um and 1 mrad per sqrt(s). A tenth of that (which
    // was the default) lagged the flex of a drifting head by more than the filter
    // believed: the error after a rigid fit was 1.6-3.0 x the reported std and 15-40 %
    // larger (adult16/adult32 networks, drift and nod; docs/tracking.md).
    eo.q_position = 1e-8;
    eo.q_rotation = 1e-6;
  }
  return eo;
}

// A batch (joint maximum-likelihood) solve of the first windows: the first one with
// fixed sources, the first round of every source emitting once for a self-localizing
// network (whose shape the filter could otherwise only assemble slowly, pair by pair).
// The batch covariance is floored (10 um, 1 mrad) against an over-optimistic start.
void batch_start(const Layout& L, const RecordingInfo& info, const Demodulator& demod,
                 const std::vector<Window>& windows, bool fixed_only, std::vector<Pose>* poses,
                 std::vector<Mat6d>* prior_cov, std::vector<HeadCoilState>* head) {
  CouplingSet first;
  std::set<std::string> seen;
  for (const Window& w : windows) {
    bool fresh = false;
    for (size_t t : *w.group) fresh = seen.insert(info.schedule[t].source).second || fresh;
    if (!fresh) break;
    for (auto& m : demod.interval(w.a, w.b, *w.group)) first.measurements.push_back(std::move(m));
    if (fixed_only) break;
  }
  if (first.measurements.empty()) return;
  const PosesFile P = localize(L, first, LocalizeOptions{});
  head->clear();
  for (const HeadCoilEstimate& c : P.head_coils) {
    if (!c.ok()) {
      head->clear();
      break;
    }
    head->push_back(HeadCoilState{c.position, c.axis, 0.0});
  }
  prior_cov->assign(L.num_sensors(), Mat6d::Zero());
  for (int i = 0; i < L.num_sensors(); ++i) {
    if (!P.sensors[i].ok()) continue;
    (*poses)[i] = P.sensors[i].pose;
    Mat6d& C = (*prior_cov)[i];
    C = P.sensors[i].covariance;
    for (int k = 0; k < 3; ++k) {
      C(k, k) = std::max(C(k, k), 1e-10);
      C(k + 3, k + 3) = std::max(C(k + 3, k + 3), 1e-6);
    }
  }
}

// A row's status: never measured, a pose or covariance that is not finite, a position
// std beyond the reporting limit, else ok.
Status row_status(bool measured, const TrackRowOut& r) {
  if (!measured) return Status::kNoMeasurement;
  if (!r.covariance.allFinite() || !r.pose.position.allFinite() || !r.pose.R.allFinite() ||
      !(r.covariance.diagonal().minCoeff() >= 0))
    return Status::kNonFinite;
  return std::sqrt(r.covariance.block<3, 3>(0, 0).trace()) > kTrackUncertainStd ? Status::kUncertain : Status::kOk;
}

struct Filters {
  std::vector<PoseEkf> f;
  std::vector<MotionModels> mixed;  // instead of f: three motion models per sensor (motion_models.h)
  std::vector<int> of;  // per sensor: its filter
  // History for the smoother.
  std::vector<std::vector<PoseEkf::State>> xf, xp;
  std::vector<std::vector<Eigen::MatrixXd>> Pf, Pp;

  size_t size() const { return mixed.empty() ? f.size() : mixed.size(); }
  Pose pose(int i) const { return mixed.empty() ? f[of[i]].pose(SensorIndex(i)) : mixed[of[i]].pose(SensorIndex(i)); }
  Mat6d covariance(int i) const {
    return mixed.empty() ? f[of[i]].covariance(SensorIndex(i)) : mixed[of[i]].covariance(SensorIndex(i));
  }
  UpdateLog update(int i, const Edge& e, const std::vector<Pose>& poses) {
    return mixed.empty() ? f[of[i]].update(e, poses) : mixed[of[i]].update(e, poses);
  }
  void predict(size_t k, double dt) {
    if (mixed.empty()) f[k].predict(dt);
    else mixed[k].predict(dt);
  }
  void end_window() {
    for (auto& p : mixed) p.end_window();
  }
};

Filters make_filters(const Layout& L, const std::vector<Pose>& poses, const std::vector<Mat6d>& prior_cov,
                     const EkfOptions& eo, bool independent, bool several_models) {
  Filters F;
  const int N = L.num_sensors();
  if (independent) {
    for (int i = 0; i < N; ++i) {
      F.of.push_back(static_cast<int>(F.size()));
      if (several_models) F.mixed.emplace_back(L, std::vector<SensorIndex>{SensorIndex(i)}, poses, eo, MotionModelsOptions{});
      else F.f.emplace_back(L, std::vector<SensorIndex>{SensorIndex(i)}, poses, eo);
    }
  } else {
    std::vector<SensorIndex> all;
    for (int i = 0; i < N; ++i) all.push_back(SensorIndex(i));
    F.f.emplace_back(L, all, poses, eo);
    F.of.assign(N, 0);
  }
  for (int i = 0; i < N && !prior_cov.empty(); ++i) {
    if (!(prior_cov[i].trace() > 0)) continue;
    if (F.mixed.empty()) F.f[F.of[i]].set_prior(SensorIndex(i), prior_cov[i]);
    else F.mixed[F.of[i]].set_prior(SensorIndex(i), prior_cov[i]);
  }
  const size_t n = F.size();
  F.xf.resize(n);
  F.xp.resize(n);
  F.Pf.resize(n);
  F.Pp.resize(n);
  return F;
}

// Closed-loop sensors: the feedback terms of this window's edges at the filters' poses.
void closed_loop_offsets(const Layout& L, const Filters& F, std::vector<Edge>* edges) {
  MeasurementGraph g;
  for (Edge& e : *edges) g.add(std::move(e));
  NetworkState x = NetworkState::nominal(L);
  for (int i = 0; i < L.num_sensors(); ++i) x.pose[i] = F.pose(i);
  update_closed_loop_offsets(L, x, FieldModel::kExact, &g);
  *edges = g.edges();
}

// Fuses one window; appends one row per sensor.
// The updates of one window. With fixed sources only (every filter its own sensor's,
// every edge from a fixed emitter) the filters are independent: each runs its own edges,
// in their order, on its own thread, and the logs are kept in edge order; otherwise
// (sensors as sources: a filter reads another's pose) one after the other.
std::vector<UpdateLog> update_filters(const std::vector<Edge>& edges, bool independent, int jobs, Filters* F,
                                      std::vector<Pose>* poses) {
  std::vector<UpdateLog> logs(edges.size());
  std::vector<char> done(edges.size(), 0);
  if (independent) {
    std::vector<std::vector<size_t>> of_filter(F->size());
    for (size_t k = 0; k < edges.size(); ++k)
      if (!edges[k].source.is_head_coil() && !edges[k].source.is_sensor())
        of_filter[F->of[edges[k].receiver.value]].push_back(k);
    parallel_for(of_filter.size(), jobs, [&](size_t f) {
      for (size_t k : of_filter[f]) {
        logs[k] = F->update(edges[k].receiver.value, edges[k], *poses);
        done[k] = 1;
      }
    });
  }
  for (size_t k = 0; k < edges.size(); ++k) {
    const Edge& e = edges[k];
    if (done[k] || e.source.is_head_coil()) continue;  // head coils: the head tracker's
    const int ir = e.receiver.value;
    // The other end of the measurement, if a sensor tracked by another filter.
    if (e.source.is_sensor() && F->of[e.source.index] != F->of[ir])
      (*poses)[e.source.index] = F->pose(e.source.index);
    logs[k] = F->update(ir, e, *poses);
    done[k] = 1;
  }
  return logs;
}

// Fuses one window's measurements (demodulated beforehand); appends one row per sensor.
void fuse_window(const Layout& L, std::vector<Measurement> ms, double t, const TrackerOptions& o, bool independent,
                 Filters* F, std::vector<Pose>* poses, std::vector<bool>* ever, HeadTracker* head,
                 TrackResult* out) {
  const int N = L.num_sensors();
  std::vector<double> nis(N, 0.0);
  std::vector<int> dof(N, 0), acc(N, 0), rej(N, 0);
  std::vector<Edge> edges;
  for (const Measurement& m : ms) edges.push_back(MeasurementGraph::make_edge(L, m));
  if (any_closed_loop(L)) closed_loop_offsets(L, *F, &edges);
  std::vector<UpdateLog> logs = update_filters(edges, independent, o.demod.jobs, F, poses);
  for (size_t k = 0; k < edges.size(); ++k) {
    const Edge& e = edges[k];
    if (e.source.is_head_coil()) continue;
    const int ir = e.receiver.value;
    UpdateLog& u = logs[k];
    if (std::isfinite(u.nis)) nis[ir] += u.nis;  // (a non-finite innovation is gated out)
    dof[ir] += u.dof;
    (u.accepted ? acc : rej)[ir] += 1;
    if (u.accepted) (*ever)[ir] = true;
    if (e.source.is_sensor() && u.accepted) (*ever)[e.source.index] = true;
    out->updates.push_back(std::move(u));
  }
  std::vector<Pose> now(N);
  F->end_window();
  for (int i = 0; i < N; ++i) now[i] = F->pose(i);
  head->update(t, edges, now);
  for (int i = 0; i < N; ++i) {
    const SensorIndex s(i);
    TrackRowOut r;
    r.time = t;
    r.sensor = s;
    r.pose = F->pose(i);
    r.covariance = F->covariance(i);
    r.nis = nis[i];
    r.nis_dof = dof[i];
    r.accepted = acc[i];
    r.rejected = rej[i];
    r.status = row_status((*ever)[i], r);
    out->rows.push_back(r);
  }
}

// Every window demodulated first, on every core: a window's couplings do not depend on
// the filters. Overlapping windows share samples: the noise inflated so that the filter
// does not count the same information twice (W / H for a stationary sequence).
std::vector<std::vector<Measurement>> demodulate_windows(const Demodulator& demod, const std::vector<Window>& windows,
                                                         long hop, int jobs, TrackResult* out) {
  StageTimer timer("track: demodulate windows");
  const auto td = Clock::now();
  std::vector<std::vector<Measurement>> ms(windows.size());
  parallel_for(windows.size(), jobs, [&](size_t wi) {
    const Window& w = windows[wi];
    ms[wi] = demod.interval(w.a, w.b, *w.group);
    const double overlap = std::max(1.0, static_cast<double>(w.b - w.a) / hop);
    if (overlap > 1.0)
      for (auto& m : ms[wi]) m.covariance *= overlap;
  });
  out->demod_seconds += since(td);
  return ms;
}

void smooth(const Layout& L, Filters* F, const std::vector<double>& dts, TrackResult* out) {
  const int N = L.num_sensors();
  for (size_t f = 0; f < F->f.size(); ++f) {
    std::vector<PoseEkf::State> xs;
    std::vector<Eigen::MatrixXd> Ps;
    rts_smooth(F->f[f], F->xf[f], F->Pf[f], F->xp[f], F->Pp[f], dts, &xs, &Ps);
    for (size_t k = 0; k < xs.size(); ++k) {
      F->f[f].set(xs[k], Ps[k]);
      for (int i = 0; i < N; ++i) {
        if (F->of[i] != static_cast<int>(f)) continue;
        TrackRowOut& r = out->rows[k * N + i];
        r.pose = F->f[f].pose(SensorIndex(i));
        r.covariance = F->f[f].covariance(SensorIndex(i));
        if (r.status != Status::kNoMeasurement) r.status = row_status(true, r);
      }
    }
  }
}

}  // namespace

std::vector<SE3> fit_windows_to_layout(const Layout& L, TrackResult* out) {
  const int N = L.num_sensors();
  std::vector<SE3> fits;
  for (size_t k = 0; k < out->rows.size(); k += N) {
    std::vector<Vec3d> from, to;
    for (int i = 0; i < N; ++i) {
      from.push_back(out->rows[k + i].pose.position);
      to.push_back(L.sensors()[i].pose.position);
    }
    const SE3 T = fit_rigid(from, to);
    for (int i = 0; i < N; ++i) {
      TrackRowOut& r = out->rows[k + i];
      r.pose = T.apply(r.pose);
      r.covariance = T.transform_covariance(r.covariance);  // the covariance in the same frame
    }
    fits.push_back(T);
  }
  return fits;
}

TrackResult track_recording(const Layout& L, const RecordingInfo& info,
                            const std::vector<double>& samples, const TrackerOptions& o) {
  const auto t0 = Clock::now();
  validate(L, info, o);
  const double fs = info.sample_rate;
  const long W = std::max<long>(16, std::lround(o.window * fs));
  const long H = std::max<long>(1, std::lround(o.hop * fs));
  const auto groups = simultaneous_spans(info);
  const std::vector<Window> windows = make_windows(info, groups, W, H);
  bool fixed_only = true;
  for (const auto& s : info.schedule) fixed_only = fixed_only && !L.ref(s.source).is_sensor();
  const int N = L.num_sensors();
  TrackResult out;
  out.mode = fixed_only ? "independent" : "joint";
  out.duration = info.samples / fs;
  Demodulator demod(info, samples, o.demod, &L);
  {
    StageTimer timer("track: identification pass");
    demod.identify();
  }

  std::vector<Pose> poses;
  std::vector<Mat6d> prior_cov;
  for (const auto& e : L.sensors()) poses.push_back(e.pose);
  // Head coils: the batch start also gives their constellation, converged with the sensors.
  const bool batch =
      o.init == TrackInit::kBatch || (o.init == TrackInit::kAuto && (!fixed_only || L.num_head_coils() > 0));
  std::vector<HeadCoilState> head_start;
  if (batch && !windows.empty()) {
    StageTimer timer_start("track: start (batch solve)");
    batch_start(L, info, demod, windows, fixed_only, &poses, &prior_cov, &head_start);
  }
  const EkfOptions eo = filter_options(o, fixed_only);
  // Fixed sources: every sensor followed by a moving and a still model (the smoother
  // runs on one model, the moving one).
  const bool several_models = fixed_only && eo.constant_velocity && o.multiple_model && !o.smooth;
  Filters F = make_filters(L, poses, prior_cov, eo, fixed_only, several_models);
  std::vector<double> dts;
  std::vector<bool> ever(N, false);
  HeadTracker head(L);
  head.start(head_start);
  std::vector<std::vector<Measurement>> window_ms = demodulate_windows(demod, windows, H, o.demod.jobs, &out);
  StageTimer timer("track: filters");
  const bool independent = fixed_only && F.of.size() == F.size();
  double t_prev = windows.empty() ? 0.0 : 0.5 * (windows[0].a + windows[0].b) / fs;
  for (size_t wi = 0; wi < windows.size(); ++wi) {
    const Window& w = windows[wi];
    const double t = 0.5 * (w.a + w.b) / fs;
    dts.push_back(t - t_prev);
    t_prev = t;
    for (size_t f = 0; f < F.size(); ++f) {
      F.predict(f, dts.back());
      if (o.smooth) {  // the prediction alone: the gauge's pseudo-measurement is an update
        F.xp[f].push_back(F.f[f].state());
        F.Pp[f].push_back(F.f[f].P());
      }
      if (!fixed_only) F.f[f].anchor_rigid_motion();
    }
    fuse_window(L, std::move(window_ms[wi]), t, o, independent, &F, &poses, &ever, &head, &out);
    if (o.smooth)
      for (size_t f = 0; f < F.f.size(); ++f) {
        F.xf[f].push_back(F.f[f].state());
        F.Pf[f].push_back(F.f[f].P());
      }
    ++out.windows;
    if (o.progress) o.progress(static_cast<double>(wi + 1) / windows.size());
  }
  if (o.smooth && !windows.empty()) smooth(L, &F, dts, &out);
  const std::vector<SE3> to_layout = fixed_only ? std::vector<SE3>{} : fit_windows_to_layout(L, &out);
  head.refine();
  out.head = head.positions(to_layout);
  out.seconds = since(t0);
  return out;
}

}  // namespace opmloc
