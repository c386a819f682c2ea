#include "tracking/head_tracker.h"

#include <cmath>

#include "estimation/edge_model.h"
#include "estimation/head_coils.h"

namespace opmloc {

namespace {

constexpr int kMaxIterations = 20;
constexpr double kStepTolerance = 1e-9;  // m (and rad)

struct Normal {
  Eigen::Matrix<double, 5, 5> JtJ = Eigen::Matrix<double, 5, 5>::Zero();
  Eigen::Matrix<double, 5, 1> Jtr = Eigen::Matrix<double, 5, 1>::Zero();
  double cost = 0, residual_energy = 0, signal_energy = 0;
};

Normal normal_equations(const Layout& L, const NetworkState& x, const std::vector<const Edge*>& edges, bool jac) {
  Normal n;
  EdgeLinearization lin;
  for (const Edge* e : edges) {
    linearize_edge(L, x, *e, FieldModel::kExact, jac ? EdgeJacobians::kPoses : EdgeJacobians::kNone, &lin);
    n.cost += lin.residual.squaredNorm();
    n.residual_energy += (lin.predicted - e->measured).squaredNorm();
    n.signal_energy += (e->measured - e->offset).squaredNorm();
    if (!jac) continue;
    n.JtJ += lin.J_src_geom.transpose() * lin.J_src_geom;
    n.Jtr += lin.J_src_geom.transpose() * lin.residual;
  }
  return n;
}

HeadCoilState stepped(const HeadCoilState& s, const Eigen::Matrix<double, 5, 1>& d) {
  HeadCoilState t = s;
  t.position += d.head<3>();
  t.axis = direction_exp(s.axis, d.tail<2>());
  return t;
}

}  // namespace

HeadCoilFit fit_head_coil(const Layout& L, const NetworkState& x0, HeadCoilIndex h,
                          const std::vector<const Edge*>& edges) {
  NetworkState x = x0;
  HeadCoilState& s = x.head[h.value];
  Normal n = normal_equations(L, x, edges, true);
  double lambda = 1e-6;
  for (int it = 0; it < kMaxIterations; ++it) {
    Eigen::Matrix<double, 5, 5> A = n.JtJ;
    A.diagonal() *= 1.0 + lambda;
    const Eigen::Matrix<double, 5, 1> d = -A.ldlt().solve(n.Jtr);
    if (!d.allFinite()) break;
    const HeadCoilState old = s;
    s = stepped(old, d);
    const Normal trial = normal_equations(L, x, edges, false);
    if (trial.cost < n.cost) {
      n = normal_equations(L, x, edges, true);
      lambda = std::max(1e-9, lambda / 10);
      if (d.cwiseAbs().maxCoeff() < kStepTolerance) break;
    } else {
      s = old;
      lambda *= 10;
      if (lambda > 1e8) break;
    }
  }
  HeadCoilFit fit;
  fit.state = s;
  const Eigen::Matrix<double, 5, 5> C = n.JtJ.ldlt().solve(Eigen::Matrix<double, 5, 5>::Identity());
  fit.position_covariance = C.topLeftCorner<3, 3>();
  fit.goodness = n.signal_energy > 0 ? 1.0 - n.residual_energy / n.signal_energy : 0.0;
  fit.ok = fit.position_covariance.allFinite() && fit.position_covariance.trace() > 0 &&
           std::sqrt(fit.position_covariance.trace()) < 1e-2;
  return fit;
}

HeadTracker::HeadTracker(const Layout& L)
    : L_(L), state_(NetworkState::nominal(L)), known_(L.num_head_coils(), false),
      variance_(L.num_head_coils(), 0.0), goodness_(L.num_head_coils(), 0.0) {
  for (int h = 0; h < L.num_head_coils(); ++h) {
    const Fiducial f = L.head_coils()[h].label;
    if (f == Fiducial::kNasion) nas_ = h;
    if (f == Fiducial::kLpa) lpa_ = h;
    if (f == Fiducial::kRpa) rpa_ = h;
  }
}

void HeadTracker::update(double t, const std::vector<Edge>& edges, const std::vector<Pose>& poses) {
  if (!active()) return;
  state_.pose = poses;
  std::vector<std::vector<const Edge*>> of(L_.num_head_coils());
  MeasurementGraph fresh;  // edges of coils fitted for the first time: the grid search's input
  for (const Edge& e : edges) {
    if (!e.source.is_head_coil()) continue;
    of[e.source.index].push_back(&e);
    if (!known_[e.source.index]) fresh.add(e);
  }
  if (!fresh.empty()) {
    const std::vector<HeadCoilState> start = initial_head_coils(L_, fresh, poses);
    for (int h = 0; h < L_.num_head_coils(); ++h)
      if (!known_[h] && !of[h].empty()) state_.head[h] = start[h];
  }
  for (int h = 0; h < L_.num_head_coils(); ++h) {
    if (of[h].size() < 2) continue;
    const HeadCoilFit f = fit_head_coil(L_, state_, HeadCoilIndex(h), of[h]);
    if (!f.ok) continue;
    state_.head[h] = f.state;
    variance_[h] = f.position_covariance.trace();
    goodness_[h] = f.goodness;
    known_[h] = true;
  }
  Snapshot s;
  s.time = t;
  for (const auto& c : state_.head) s.position.push_back(c.position);
  s.variance = variance_;
  s.goodness = goodness_;
  s.known = known_;
  history_.push_back(std::move(s));
}

std::vector<HeadPositionRow> HeadTracker::positions(const std::vector<SE3>& to_output) const {
  std::vector<HeadPositionRow> rows;
  if (nas_ < 0 || lpa_ < 0 || rpa_ < 0) return rows;
  for (size_t k = 0; k < history_.size(); ++k) {
    const Snapshot& s = history_[k];
    if (!s.known[nas_] || !s.known[lpa_] || !s.known[rpa_]) continue;
    const SE3 T = k < to_output.size() ? to_output[k] : SE3{};
    const auto D = head_frame(T.apply(s.position[nas_]), T.apply(s.position[lpa_]), T.apply(s.position[rpa_]));
    if (!D) continue;
    HeadPositionRow r;
    r.time = s.time;
    r.device_to_head = *D;
    double var = 0, good = 0;
    for (int h : {nas_, lpa_, rpa_}) {
      var += s.variance[h];
      good += s.goodness[h];
    }
    r.error = std::sqrt(var / 3);
    r.goodness = good / 3;
    rows.push_back(r);
  }
  fill_velocities(&rows);
  return rows;
}

}  // namespace opmloc
