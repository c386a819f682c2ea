#include "network/patent_method.h"
#include "io/option_checks.h"

#include <algorithm>
#include <chrono>
#include <map>
#include <queue>
#include <random>

#include <Eigen/LU>

#include "estimation/gauge.h"
#include "estimation/pair_estimator.h"
#include "io/parallel.h"
#include "physics/rotation.h"

namespace opmloc {

void PatentOptions::validate() const {
  check_range(zone_radius, 0.0, 10.0, "zone_radius", LowBound::kOpen);
  check_count(zone_hops, 0, 1000, "zone_hops");
  loss.validate();
  check_count(refine_passes, 0, 1000, "refine_passes");
  check_count(propagation_draws, 0, 1000000, "propagation_draws");
}

namespace {

// Hop graph: sensors closer than kHopLinkFactor x the median nearest-neighbour distance
// are neighbours.
constexpr double kHopLinkFactor = 1.5;

struct Obs {
  int sensor;
  Pose pose;  // in the frame of the source
  Mat6d cov;
  // Its inverses, once: a frame's transform rotates them (the adjoint is blockdiag(R, R),
  // orthogonal), so the averages that chaining repeats for every frame placed need no
  // inversion (they were most of --method patent's time on 128 sensors).
  Mat6d info;
  Mat3d info_pp;  // of the position block
  Obs(int s, const Pose& p, const Mat6d& c)
      : sensor(s), pose(p), cov(c), info(c.inverse()), info_pp(c.topLeftCorner<3, 3>().inverse()) {}
};

using Frames = std::map<EmitterRef, std::vector<Obs>>;

}  // namespace

std::vector<std::vector<bool>> hop_zones(const Layout& L, int hops) {
  const int N = L.num_sensors();
  auto pos = [&](int i) { return L.sensors()[i].pose.position; };
  std::vector<double> nn(N, 1e300);
  for (int i = 0; i < N; ++i)
    for (int j = 0; j < N; ++j)
      if (i != j) nn[i] = std::min(nn[i], (pos(i) - pos(j)).norm());
  std::vector<double> sorted = nn;
  std::sort(sorted.begin(), sorted.end());
  const double link = kHopLinkFactor * sorted[N / 2];
  std::vector<std::vector<int>> adj(N);
  for (int i = 0; i < N; ++i)
    for (int j = 0; j < N; ++j)
      if (i != j && (pos(i) - pos(j)).norm() <= link) adj[i].push_back(j);
  std::vector<std::vector<bool>> zone(N, std::vector<bool>(N, false));
  for (int s = 0; s < N; ++s) {
    std::vector<int> depth(N, -1);
    std::queue<int> q;
    depth[s] = 0;
    q.push(s);
    while (!q.empty()) {
      const int i = q.front();
      q.pop();
      zone[s][i] = true;
      if (depth[i] == hops) continue;
      for (int j : adj[i])
        if (depth[j] < 0) {
          depth[j] = depth[i] + 1;
          q.push(j);
        }
    }
  }
  return zone;
}

namespace {

bool in_zone(const Layout& L, const PatentOptions& opt, const std::vector<std::vector<bool>>& zone,
             const Measurement& m) {
  if (!m.source_ref.is_sensor()) return true;  // a fixed source is received by all
  if (opt.zone_hops > 0) return zone[m.source_ref.index][m.receiver_ref.value];
  const Vec3d d = L.sensor(m.receiver_ref).pose.position - L.element(m.source_ref).pose.position;
  return d.norm() <= opt.zone_radius;
}

PairResult solve_in_source_frame(const Layout& L, const Measurement& m, const PatentOptions& opt) {
  const Element& src = L.element(m.source_ref);
  const Element& rcv = L.sensor(m.receiver_ref);
  PairProblem P = pair_problem(L, m);
  P.model = opt.model;
  PairOptions po;
  po.loss = opt.loss;
  po.prior_position = src.pose.R.transpose() * (rcv.pose.position - src.pose.position);
  po.prior_rotation = src.pose.R.transpose() * rcv.pose.R;
  return estimate_pair(P, po);
}

// Step 1: every receiver in the source's zone localized in the source's frame. The
// pairs are independent: solved on OPMLOC_JOBS threads (else 2), gathered in file order.
Frames pair_estimates(const Layout& L, const MeasurementGraph& graph, const PatentOptions& opt,
                      PatentSummary* sum) {
  std::vector<std::vector<bool>> zone;
  if (opt.zone_hops > 0) zone = hop_zones(L, opt.zone_hops);
  std::vector<const Measurement*> todo;
  for (const Edge& e : graph.edges()) {
    const Measurement& m = graph.measurement(e);
    if (!m.source_ref.is_head_coil() && in_zone(L, opt, zone, m)) todo.push_back(&m);
  }
  std::vector<PairResult> results(todo.size());
  parallel_for(todo.size(), 0, [&](size_t k) { results[k] = solve_in_source_frame(L, *todo[k], opt); });
  Frames frames;
  for (size_t k = 0; k < todo.size(); ++k) {
    const PairResult& r = results[k];
    switch (r.status) {
      case PairStatus::kOk: ++sum->pairs_ok; break;
      case PairStatus::kAmbiguous: ++sum->pairs_ambiguous; break;
      case PairStatus::kUnderdetermined: ++sum->pairs_underdetermined; break;
      default: ++sum->pairs_failed; break;
    }
    if (r.status != PairStatus::kOk) continue;
    frames[todo[k]->source_ref].push_back(Obs{todo[k]->receiver_ref.value, r.chosen.pose, r.chosen.covariance});
  }
  // A sensor frame sees its own sensor exactly at the origin; weight it like its best
  // neighbour (the frame's pose is known no better than its best-measured point).
  for (auto& [fi, obs] : frames) {
    if (!fi.is_sensor() || obs.empty()) continue;
    Mat6d best = obs.front().cov;
    for (const auto& o : obs)
      if (o.cov.trace() < best.trace()) best = o.cov;
    obs.push_back(Obs{fi.index, Pose{}, best});
  }
  sum->frames_total = static_cast<int>(frames.size());
  return frames;
}

// The state of the chaining: frames placed in b, and the averaged estimates.
struct Chain {
  const Frames& frames;
  std::map<EmitterRef, SE3> T_b;  // frame -> its pose in b
  std::vector<PoseEstimate> est;
  std::vector<bool> have;
  std::vector<std::vector<std::pair<EmitterRef, const Obs*>>> of_sensor;  // every estimate of a sensor

  Chain(const Frames& f, int N) : frames(f), est(N), have(N, false), of_sensor(N) {
    for (const auto& [fi, obs] : frames)
      for (const auto& o : obs) of_sensor[o.sensor].push_back({fi, &o});
  }

  // Claim 9: the information-weighted average of every estimate of sensor s in b.
  void average(int s) {
    Mat6d info = Mat6d::Zero();
    Mat3d Ipp = Mat3d::Zero();
    Vec3d acc = Vec3d::Zero();
    std::vector<Mat3d> Rs;
    std::vector<double> wr;
    for (const auto& [fi, op] : of_sensor[s]) {
      const auto placed = T_b.find(fi);
      if (placed == T_b.end()) continue;
      const SE3& T = placed->second;
      const Obs& o = *op;
      const Pose q = T.apply(o.pose);
      info += T.transform_covariance(o.info);  // (A C A^T)^-1 = A C^-1 A^T for A orthogonal
      const Mat3d Ipk = T.R * o.info_pp * T.R.transpose();
      Ipp += Ipk;
      acc += Ipk * q.position;
      Rs.push_back(q.R);
      wr.push_back(1.0 / std::max(o.cov.block<3, 3>(3, 3).trace(), 1e-30));  // a trace is rotation-invariant
    }
    if (Rs.empty()) return;
    est[s].pose.position = Ipp.inverse() * acc;
    est[s].pose.R = average_rotations(Rs, wr);
    est[s].covariance = info.inverse();  // also the weights of the frame fits
    have[s] = true;
  }

  // The rigid transform of frame fi into b from the sensors it shares with the estimate
  // (weighted Kabsch), or from its own sensor's pose; returns how many points it used.
  int fit_frame(EmitterRef fi, SE3* T) const {
    std::vector<Vec3d> from, to;
    std::vector<double> w;
    const Obs* self = nullptr;
    for (const auto& o : frames.at(fi)) {
      if (fi.is_sensor() && o.sensor == fi.index) self = &o;
      if (!have[o.sensor]) continue;
      from.push_back(o.pose.position);
      to.push_back(est[o.sensor].pose.position);
      w.push_back(1.0 / (o.cov.block<3, 3>(0, 0).trace() + est[o.sensor].covariance.block<3, 3>(0, 0).trace()));
    }
    if (from.size() >= 3) {
      *T = fit_rigid(from, to, w);
      return static_cast<int>(from.size());
    }
    if (self && have[fi.index]) {  // one full pose in common: the frame's own sensor
      *T = SE3::from_pose(est[fi.index].pose);
      return 1;
    }
    return 0;
  }
};

// Step 2: frame b (fixed sources, the reference, or the anchor sensor).
EmitterRef choose_frame_b(const Layout& L, const MeasurementGraph& graph, const Frames& frames,
                          const PatentOptions& opt, Chain* c) {
  for (const auto& [fi, obs] : frames)
    if (fi.is_fixed()) c->T_b[fi] = SE3::from_pose(L.source(SourceIndex(fi.index)).pose);
  if (!c->T_b.empty()) return EmitterRef{ElementKind::kFixedSource, -1};
  SensorIndex ref;
  if (!opt.reference.empty()) {
    ref = L.sensor_index(opt.reference, "reference");
  } else {
    ref = anchor_sensor(L, graph);
    if (!ref.valid() || !frames.count(EmitterRef::of(ref))) {  // no usable frame there
      size_t best = 0;
      for (const auto& [fi, obs] : frames)
        if (fi.is_sensor() && obs.size() > best) {
          best = obs.size();
          ref = fi.sensor();
        }
    }
  }
  if (ref.valid() && frames.count(EmitterRef::of(ref))) c->T_b[EmitterRef::of(ref)] = SE3{};
  return EmitterRef::of(ref);
}

// Step 3: chain the frames through their overlaps, greedily (most shared sensors first),
// then refine (claim 9): re-fit each frame to the averaged constellation, re-average.
void chain_frames(Chain* c, EmitterRef b, int refine_passes) {
  const int N = static_cast<int>(c->est.size());
  for (int s = 0; s < N; ++s) c->average(s);
  while (true) {
    int best = 0;
    EmitterRef best_fi;
    SE3 bestT;
    for (const auto& [fi, obs] : c->frames) {
      if (c->T_b.count(fi)) continue;
      SE3 T;
      const int k = c->fit_frame(fi, &T);
      if (k > best) {
        best = k;
        best_fi = fi;
        bestT = T;
      }
    }
    if (best == 0) break;
    c->T_b[best_fi] = bestT;
    for (const auto& o : c->frames.at(best_fi)) c->average(o.sensor);
  }
  for (int pass = 0; pass < refine_passes; ++pass) {
    for (auto& [fi, T] : c->T_b) {
      if (fi.is_fixed() || fi == b) continue;
      SE3 Tn;
      if (c->fit_frame(fi, &Tn) > 0) T = Tn;
    }
    for (int s = 0; s < N; ++s) c->average(s);
  }
}

// Step 4: into the layout frame: by the fixed sources (already), the reference's layout
// pose (also when a single pair leaves fewer than 3 sensors to fit), or a rigid fit to
// the nominal layout.
void to_layout_frame(const Layout& L, const PatentOptions& opt, EmitterRef b, std::vector<PoseEstimate>* est) {
  if (b.is_fixed()) return;
  int n_ok = 0;
  for (const auto& e : *est) n_ok += e.ok();
  if (b.index >= 0 && (!opt.reference.empty() || n_ok < 3)) {
    const Pose& p = L.sensor(b.sensor()).pose;
    transform_estimates(SE3::from_pose(p), est);
    PoseEstimate& r = (*est)[b.index];
    if (r.ok()) {  // the reference's layout pose is taken as exact
      r.pose = p;
      r.covariance.setZero();
    }
    return;
  }
  transform_estimates(fit_to_layout(*est, L), est);
}

// A pose drawn about `o` from its covariance (rotation about the outer frame's axes).
Obs drawn(const Obs& o, std::mt19937_64& rng) {
  std::normal_distribution<double> z;
  Eigen::LLT<Mat6d> llt(o.cov);
  if (llt.info() != Eigen::Success) return o;
  Vec6d u;
  for (int k = 0; k < 6; ++k) u(k) = z(rng);
  const Vec6d d = llt.matrixL() * u;
  Obs out = o;
  out.pose.position += d.head<3>();
  out.pose.R = exp_so3(Vec3d(d.tail<3>())) * o.pose.R;
  return out;
}

// The whole chain (frame b, chaining, refinement, layout frame) from pair estimates.
std::vector<PoseEstimate> run_chain(const Layout& L, const MeasurementGraph& graph, const Frames& frames,
                                    const PatentOptions& opt, EmitterRef* b_out, int* placed) {
  const int N = L.num_sensors();
  Chain c(frames, N);
  const EmitterRef b = choose_frame_b(L, graph, frames, opt, &c);
  chain_frames(&c, b, opt.refine_passes);
  for (int s = 0; s < N; ++s) {
    c.est[s].id = L.sensors()[s].id;
    c.est[s].channels = L.sensors()[s].channels;
    c.est[s].status = c.have[s] ? Status::kOk : Status::kUnreachable;
  }
  to_layout_frame(L, opt, b, &c.est);
  if (b_out) *b_out = b;
  if (placed) *placed = static_cast<int>(c.T_b.size());
  return c.est;
}

// The covariance of every estimate propagated through the chain by Monte-Carlo (header).
void propagate_covariance(const Layout& L, const MeasurementGraph& graph, const Frames& frames,
                          const PatentOptions& opt, std::vector<PoseEstimate>* est) {
  const int N = L.num_sensors(), K = opt.propagation_draws;
  std::mt19937_64 rng(opt.seed);
  std::vector<Mat6d> acc(N, Mat6d::Zero());
  std::vector<int> n(N, 0);
  for (int k = 0; k < K; ++k) {
    Frames fk = frames;
    for (auto& [fi, obs] : fk)
      for (auto& o : obs)
        if (!(fi.is_sensor() && o.sensor == fi.index)) o = drawn(o, rng);  // a frame's own sensor is exact
    const std::vector<PoseEstimate> ek = run_chain(L, graph, fk, opt, nullptr, nullptr);
    for (int s = 0; s < N; ++s) {
      if (!ek[s].ok() || !(*est)[s].ok()) continue;
      Vec6d d;
      d.head<3>() = ek[s].pose.position - (*est)[s].pose.position;
      d.tail<3>() = log_so3(Mat3d(ek[s].pose.R * (*est)[s].pose.R.transpose()));
      acc[s] += d * d.transpose();
      ++n[s];
    }
  }
  for (int s = 0; s < N; ++s)
    if ((*est)[s].ok() && n[s] >= K / 2) (*est)[s].covariance = acc[s] / n[s];
}

}  // namespace

PatentResult localize_patent(const Layout& L, const MeasurementGraph& graph, const PatentOptions& opt) {
  const auto t0 = std::chrono::steady_clock::now();
  opt.validate();
  PatentResult out;
  const Frames frames = pair_estimates(L, graph, opt, &out.summary);
  EmitterRef b;
  out.sensors = run_chain(L, graph, frames, opt, &b, &out.summary.frames_placed);
  out.summary.reference = b.is_fixed() ? "fixed_sources" : (b.index >= 0 ? L.sensor(b.sensor()).id : "");
  if (opt.propagation_draws > 0) propagate_covariance(L, graph, frames, opt, &out.sensors);
  out.summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return out;
}

}  // namespace opmloc
