#include "tracking/head_tracker.h"

#include <cmath>
#include <limits>

#include "estimation/chart.h"
#include "estimation/edge_model.h"
#include "estimation/head_coils.h"
#include "math/chart_solver.h"
#include "physics/rotation.h"

namespace opmloc {

namespace {

constexpr LmOptions kLm{20, 1e-9};  // iterations; relative step tolerance (m and rad)
/// Windows whose couplings are kept for refine(): past it, the constellation is refined
/// there and then, and the later windows use it (memory stays bounded: the refit of one
/// coil holds its stacked Jacobian, 600 windows x ~400 rows x 5, ~10 MB).
constexpr size_t kRefineWindows = 600;
constexpr double kMaxPositionStd = 1e-2;  // m: a fit less certain than this is not ok

template <int K>
struct Normal {
  Eigen::Matrix<double, K, K> JtJ = Eigen::Matrix<double, K, K>::Zero();
  Eigen::Matrix<double, K, 1> Jtr = Eigen::Matrix<double, K, 1>::Zero();
  double cost = 0, residual_energy = 0, signal_energy = 0;
  void add(const EdgeLinearization& lin, const Edge& e) {
    cost += lin.residual.squaredNorm();
    residual_energy += (lin.predicted - e.measured).squaredNorm();
    signal_energy += (e.measured - e.offset).squaredNorm();
  }
  /// With the edge's Jacobian J (residuals x K) in the unknowns' tangent.
  template <class Jac>
  void add(const EdgeLinearization& lin, const Edge& e, const Jac& J) {
    add(lin, e);
    JtJ += J.transpose() * J;
    Jtr += J.transpose() * lin.residual;
  }
  double goodness() const { return signal_energy > 0 ? 1.0 - residual_energy / signal_energy : 0.0; }
};

using Vec5d = Eigen::Matrix<double, 5, 1>;
using Mat5d = Eigen::Matrix<double, 5, 5>;

// The normal equations of the last evaluation made with Jacobians, and its step: those of
// the solution when TinySolver ended on a step it had linearized (it usually does), so the
// covariance and goodness need no evaluation of their own.
template <int K>
struct LastNormal {
  Normal<K> n;
  Eigen::Matrix<double, K, 1> at = Eigen::Matrix<double, K, 1>::Constant(std::numeric_limits<double>::quiet_NaN());
  void start(const Eigen::Matrix<double, K, 1>& d) {
    n = Normal<K>();
    at = d;
  }
  bool holds(const Eigen::Matrix<double, K, 1>& d) const { return at == d; }
};

// Every edge at x: sink(linearization, edge), its Jacobians formed when `jac`.
template <class Sink>
void visit_edges(const Layout& L, const NetworkState& x, const std::vector<const Edge*>& edges, bool jac,
                 Sink&& sink) {
  EdgeLinearization lin;
  for (const Edge* e : edges) {
    linearize_edge(L, x, *e, FieldModel::kExact, jac ? EdgeJacobians::kPoses : EdgeJacobians::kNone, &lin);
    sink(lin, *e);
  }
}

HeadCoilState stepped(const HeadCoilState& s, const Vec5d& d) {
  HeadCoilState t = s;
  t.position += d.head<3>();
  t.axis = direction_exp(s.axis, d.tail<2>());
  return t;
}

Vec3d centroid(const std::vector<HeadCoilState>& coils) {
  Vec3d c = Vec3d::Zero();
  for (const auto& k : coils) c += k.position;
  return coils.empty() ? c : Vec3d(c / static_cast<double>(coils.size()));
}

// The constellation moved by M into x.head.
void place(const std::vector<HeadCoilState>& coils, const SE3& M, NetworkState* x) {
  for (size_t h = 0; h < coils.size(); ++h) {
    x->head[h].position = M.apply(coils[h].position);
    x->head[h].axis = (M.R * coils[h].axis).normalized();
    x->head[h].moment_error = coils[h].moment_error;
  }
}

// d(coil position, axis tangent) / d(translation, rotation about c) of a coil at (q, a).
Eigen::Matrix<double, 5, 6> J_coil_motion(const Vec3d& q, const Vec3d& a, const Vec3d& c) {
  Eigen::Matrix<double, 5, 6> G = Eigen::Matrix<double, 5, 6>::Zero();
  G.topLeftCorner<3, 3>().setIdentity();
  G.block<3, 3>(0, 3) = -hat(Vec3d(q - c));
  G.block<2, 3>(3, 3) = tangent_basis(a).transpose();  // the axis turns with the head
  return G;
}

// M followed by the step d: a translation d_p and a rotation Exp(d_w) about the
// constellation's centroid c_head where M puts it (the chart of fit_head_motion).
SE3 moved(const SE3& M, const Vec3d& c_head, const Vec6d& d) {
  const Vec3d c = M.apply(c_head);
  const Mat3d dR = exp_so3(Vec3d(d.tail<3>()));
  SE3 out;
  out.R = dR * M.R;
  out.t = dR * (M.t - c) + c + d.head<3>();
  return out;
}

// Every edge of the constellation moved by M into x: sink(linearization, edge, J) with J
// (residuals x 6) in the motion's tangent at M, formed when `jac`.
template <class Sink>
void visit_motion(const Layout& L, const std::vector<HeadCoilState>& coils,
                  const std::vector<std::vector<const Edge*>>& of, const SE3& M, const Vec3d& c_head, bool jac,
                  NetworkState* x, Sink&& sink) {
  place(coils, M, x);
  const Vec3d c = M.apply(c_head);
  Eigen::MatrixXd J;
  for (size_t h = 0; h < of.size(); ++h) {
    const Eigen::Matrix<double, 5, 6> G = J_coil_motion(x->head[h].position, x->head[h].axis, c);
    visit_edges(L, *x, of[h], jac, [&](const EdgeLinearization& lin, const Edge& e) {
      if (jac) J.noalias() = lin.J_src_geom * G;
      sink(lin, e, J);
    });
  }
}

}  // namespace

HeadCoilFit fit_head_coil(const Layout& L, const NetworkState& x0, HeadCoilIndex h,
                          const std::vector<const Edge*>& edges) {
  NetworkState x = x0;
  HeadCoilState& s = x.head[h.value];
  const HeadCoilState start = s;
  const int rows = residual_rows(edges);
  LastNormal<5> last;
  const auto eval = [&](const Vec5d& d, double* r, double* J) {
    s = stepped(start, d);
    const Mat5d D = J_tangent_step_coil(start.axis, d);
    StackedRows<5> stack(rows, r, J);
    if (J) last.start(d);
    visit_edges(L, x, edges, J != nullptr, [&](const EdgeLinearization& lin, const Edge& e) {
      stack.add(lin.residual, lin.J_src_geom, D);
      if (J) last.n.add(lin, e, lin.J_src_geom);
    });
    return stack.complete();
  };
  const ChartSolution<5> sol = solve_in_chart<5>(rows, eval, kLm);
  s = stepped(start, sol.step);
  Normal<5> n = last.n;
  if (!last.holds(sol.step)) {
    n = Normal<5>();
    visit_edges(L, x, edges, true, [&](const EdgeLinearization& lin, const Edge& e) { n.add(lin, e, lin.J_src_geom); });
  }
  HeadCoilFit fit;
  fit.state = s;
  const Eigen::Matrix<double, 5, 5> C = n.JtJ.ldlt().solve(Eigen::Matrix<double, 5, 5>::Identity());
  fit.position_covariance = C.topLeftCorner<3, 3>();
  fit.goodness = n.goodness();
  fit.ok = sol.ok && fit.position_covariance.allFinite() && fit.position_covariance.trace() > 0 &&
           std::sqrt(fit.position_covariance.trace()) < kMaxPositionStd;
  return fit;
}

HeadMotionFit fit_head_motion(const Layout& L, const NetworkState& x0, const std::vector<HeadCoilState>& coils,
                              const std::vector<std::vector<const Edge*>>& of, const SE3& start) {
  NetworkState x = x0;
  const Vec3d c_head = centroid(coils);
  int rows = 0;
  for (const auto& edges : of) rows += residual_rows(edges);
  LastNormal<6> last;
  const auto eval = [&](const Vec6d& d, double* r, double* J) {
    const Mat6d D = J_tangent_step_pose(d);  // the centroid moves with d_p: as for a pose
    StackedRows<6> stack(rows, r, J);
    if (J) last.start(d);
    visit_motion(L, coils, of, moved(start, c_head, d), c_head, J != nullptr, &x,
                 [&](const EdgeLinearization& lin, const Edge& e, const Eigen::MatrixXd& Jm) {
                   stack.add(lin.residual, Jm, D);
                   if (J) last.n.add(lin, e, Jm);
                 });
    return stack.complete();
  };
  const ChartSolution<6> sol = solve_in_chart<6>(rows, eval, kLm);
  const SE3 M = moved(start, c_head, sol.step);
  Normal<6> n = last.n;
  if (!last.holds(sol.step)) {
    n = Normal<6>();
    visit_motion(L, coils, of, M, c_head, true, &x,
                 [&](const EdgeLinearization& lin, const Edge& e, const Eigen::MatrixXd& Jm) { n.add(lin, e, Jm); });
  }
  HeadMotionFit fit;
  fit.motion = M;
  fit.covariance = n.JtJ.ldlt().solve(Mat6d::Identity());
  fit.goodness = n.goodness();
  const double sp = std::sqrt(fit.covariance.topLeftCorner<3, 3>().trace());
  fit.ok = sol.ok && fit.covariance.allFinite() && sp > 0 && sp < kMaxPositionStd;
  return fit;
}

HeadTracker::HeadTracker(const Layout& L) : L_(L), state_(NetworkState::nominal(L)) {
  for (int h = 0; h < L.num_head_coils(); ++h) {
    const Fiducial f = L.head_coils()[h].label;
    if (f == Fiducial::kNasion) nas_ = h;
    if (f == Fiducial::kLpa) lpa_ = h;
    if (f == Fiducial::kRpa) rpa_ = h;
  }
}

void HeadTracker::start(const std::vector<HeadCoilState>& coils) {
  if (static_cast<int>(coils.size()) == L_.num_head_coils() && !coils.empty()) coils_ = coils;
}

std::vector<std::vector<const Edge*>> HeadTracker::edges_of(const Window& w) const {
  std::vector<std::vector<const Edge*>> of(L_.num_head_coils());
  for (const Edge& e : w.edges) of[e.source.index].push_back(&e);
  return of;
}

NetworkState HeadTracker::state_at(const Window& w) const {
  NetworkState x = state_;
  x.pose = w.sensors;
  return x;
}

// Without a batch start: every coil fitted alone (grid-search start); the constellation
// is known once nasion, LPA and RPA (and every other measured coil) fit.
bool HeadTracker::constellation_from_single_fits(const std::vector<std::vector<const Edge*>>& of) {
  MeasurementGraph fresh;
  for (const auto& edges : of)
    for (const Edge* e : edges) fresh.add(*e);
  if (fresh.empty()) return false;
  const std::vector<HeadCoilState> guess = initial_head_coils(L_, fresh, state_.pose);
  NetworkState x = state_;
  for (int h = 0; h < L_.num_head_coils(); ++h) {
    if (of[h].size() < 2) return false;
    x.head[h] = guess[h];
    const HeadCoilFit f = fit_head_coil(L_, x, HeadCoilIndex(h), of[h]);
    if (!f.ok) return false;
    x.head[h] = f.state;
  }
  coils_ = x.head;
  return true;
}

void HeadTracker::fit_window(Window* w, const SE3& start) const {
  const auto of = edges_of(*w);
  NetworkState x = state_at(*w);
  w->fit = fit_head_motion(L_, x, coils_, of, start);
  place(coils_, w->fit.motion, &x);
  // Each coil fitted alone from where the rigid motion puts it: their distance is the
  // error column (how well the coils agree with one rigid head).
  double sum = 0;
  int n = 0;
  for (int h = 0; h < L_.num_head_coils(); ++h) {
    if (of[h].size() < 2) continue;
    const HeadCoilFit f = fit_head_coil(L_, x, HeadCoilIndex(h), of[h]);
    if (!f.ok) continue;
    sum += (f.state.position - x.head[h].position).squaredNorm();
    ++n;
  }
  w->error = n > 0 ? std::sqrt(sum / n) : std::sqrt(w->fit.covariance.topLeftCorner<3, 3>().trace() / 3);
}

void HeadTracker::update(double t, const std::vector<Edge>& edges, const std::vector<Pose>& poses) {
  if (!active()) return;
  state_.pose = poses;
  Window w;
  w.time = t;
  w.sensors = poses;
  for (const Edge& e : edges)
    if (e.source.is_head_coil()) w.edges.push_back(e);
  const auto of = edges_of(w);
  if (coils_.empty() && !constellation_from_single_fits(of)) {
    windows_.push_back(std::move(w));
    return;
  }
  SE3 start;
  for (auto it = windows_.rbegin(); it != windows_.rend(); ++it)
    if (it->fit.ok) {
      start = it->fit.motion;
      break;
    }
  if (!w.edges.empty()) fit_window(&w, start);
  windows_.push_back(std::move(w));
  size_t stored = 0;
  for (const auto& k : windows_) stored += !k.edges.empty();
  if (stored >= kRefineWindows) refine();
}

// The constellation's coil h (head frame) from every stored window, the motions held.
void HeadTracker::refine_coil(int h) {
  const HeadCoilState start = coils_[h];
  std::vector<const Window*> used;
  int rows = 0;
  for (const Window& w : windows_) {
    if (!w.fit.ok || w.edges.empty()) continue;
    used.push_back(&w);
    for (const Edge& e : w.edges) rows += e.source.index == h ? e.residuals() : 0;
  }
  const auto eval = [&](const Vec5d& d, double* r, double* J) {
    const HeadCoilState s = stepped(start, d);
    const Mat5d D = J_tangent_step_coil(start.axis, d);
    StackedRows<5> stack(rows, r, J);
    EdgeLinearization lin;
    for (const Window* w : used) {
      NetworkState x = state_at(*w);
      const SE3& M = w->fit.motion;
      x.head[h] = HeadCoilState{M.apply(s.position), (M.R * s.axis).normalized(), s.moment_error};
      // d(device position, device axis tangent) / d(head position, head axis tangent)
      Mat5d G = Mat5d::Zero();
      G.topLeftCorner<3, 3>() = M.R;
      G.bottomRightCorner<2, 2>() = tangent_basis(x.head[h].axis).transpose() * M.R * tangent_basis(s.axis);
      const Mat5d GD = G * D;
      for (const Edge& e : w->edges) {
        if (e.source.index != h) continue;
        linearize_edge(L_, x, e, FieldModel::kExact, J ? EdgeJacobians::kPoses : EdgeJacobians::kNone, &lin);
        stack.add(lin.residual, lin.J_src_geom, GD);
      }
    }
    return stack.complete();
  };
  coils_[h] = stepped(start, solve_in_chart<5>(rows, eval, kLm).step);
}

void HeadTracker::refine() {
  if (coils_.empty()) return;
  for (int h = 0; h < L_.num_head_coils(); ++h) refine_coil(h);
  for (Window& w : windows_) {
    if (w.edges.empty()) continue;
    fit_window(&w, w.fit.ok ? w.fit.motion : SE3{});
    w.edges.clear();
    w.edges.shrink_to_fit();
  }
}

std::vector<HeadPositionRow> HeadTracker::positions(const std::vector<SE3>& to_output) const {
  std::vector<HeadPositionRow> rows;
  if (nas_ < 0 || lpa_ < 0 || rpa_ < 0 || coils_.empty()) return rows;
  for (size_t k = 0; k < windows_.size(); ++k) {
    const Window& w = windows_[k];
    if (!w.fit.ok) continue;
    const SE3 T = (k < to_output.size() ? to_output[k] : SE3{}).compose(w.fit.motion);
    const auto D = head_frame(T.apply(coils_[nas_].position), T.apply(coils_[lpa_].position),
                              T.apply(coils_[rpa_].position));
    if (!D) continue;
    HeadPositionRow r;
    r.time = w.time;
    r.device_to_head = *D;
    r.error = w.error;
    r.goodness = w.fit.goodness;
    rows.push_back(r);
  }
  fill_velocities(&rows);
  return rows;
}

}  // namespace opmloc
