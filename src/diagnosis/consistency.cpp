#include "diagnosis/consistency.h"
#include "io/file_util.h"

#include <algorithm>
#include <cstdio>

#include "estimation/edge_model.h"
#include "io/parallel.h"
#include "math/statistics.h"

namespace opmloc {

namespace {

// One edge of the tested sensor, linearized at x: its normal-equation terms.
struct SensorEdge {
  const Edge* edge;
  bool emits;
  Mat6d A;
  Vec6d b;
};

// The sensor's edges in acquisition order (the couplings' order: the schedule's).
std::vector<SensorEdge> sensor_edges(const Layout& L, const MeasurementGraph& G, const NetworkState& x, SensorIndex s) {
  std::vector<SensorEdge> out;
  EdgeLinearization lin;
  for (const Edge& e : G.edges()) {
    const bool emits = e.source.is_sensor() && e.source.index == s.value;
    if (!emits && e.receiver != s) continue;
    linearize_edge(L, x, e, FieldModel::kExact, EdgeJacobians::kPoses, &lin);
    const auto& J = emits ? lin.J_src_geom : lin.J_rcv_pose;
    out.push_back({&e, emits, J.transpose().lazyProduct(J), J.transpose() * lin.residual});
  }
  std::stable_sort(out.begin(), out.end(),
                   [](const SensorEdge& a, const SensorEdge& b) { return a.edge->measurement < b.edge->measurement; });
  return out;
}

double reduction(const Mat6d& A, const Vec6d& b) { return b.dot(A.ldlt().solve(b)); }

// Gauss–Newton (Levenberg-damped) on the pose of s alone over `edges`; chi2 at the optimum.
double fit_pose(const Layout& L, NetworkState x, SensorIndex s, const std::vector<const Edge*>& edges, Pose* out) {
  EdgeLinearization lin;
  auto eval = [&](bool jac, Mat6d* A, Vec6d* b) {
    double chi2 = 0;
    if (A) A->setZero();
    if (b) b->setZero();
    for (const Edge* e : edges) {
      linearize_edge(L, x, *e, FieldModel::kExact, jac ? EdgeJacobians::kPoses : EdgeJacobians::kNone, &lin);
      chi2 += lin.residual.squaredNorm();
      if (!jac) continue;
      const auto& J = e->receiver == s ? lin.J_rcv_pose : lin.J_src_geom;
      *A += J.transpose().lazyProduct(J);
      *b += J.transpose() * lin.residual;
    }
    return chi2;
  };
  Mat6d A;
  Vec6d b;
  double chi2 = eval(true, &A, &b), lambda = 1e-6;
  for (int it = 0; it < 30 && !edges.empty(); ++it) {
    Mat6d D = A;
    D.diagonal() *= 1.0 + lambda;
    const Vec6d d = -D.ldlt().solve(b);
    const Pose old = x.pose[s.value];
    x.pose[s.value] = pose_plus(old, d);
    const double trial = eval(false, nullptr, nullptr);
    if (trial < chi2) {
      chi2 = eval(true, &A, &b);
      lambda = std::max(1e-9, lambda / 10);
      if (d.cwiseAbs().maxCoeff() < 1e-10) break;
    } else {
      x.pose[s.value] = old;
      if ((lambda *= 10) > 1e8) break;
    }
  }
  *out = x.pose[s.value];
  return chi2;
}

// A candidate split of the sensor's edges into two sets, with its first-order statistic.
struct Split {
  std::vector<bool> first;  // per sensor edge: in the first set
  double linear = 0, threshold = 0;
  std::string what;
};

// The best of: emissions against receptions (threshold at false_alarm), and every
// change point of the acquisition order (Bonferroni over the change points).
Split best_split(const std::vector<SensorEdge>& E, double inflation, const DiagnosisOptions& o) {
  const int n = static_cast<int>(E.size());
  Mat6d A = Mat6d::Zero(), Ae = Mat6d::Zero();
  Vec6d b = Vec6d::Zero(), be = Vec6d::Zero();
  int emissions = 0;
  for (const auto& e : E) {
    A += e.A;
    b += e.b;
    if (e.emits) {
      Ae += e.A;
      be += e.b;
      ++emissions;
    }
  }
  const double whole = reduction(A, b);
  Split best;
  if (emissions >= 2 && n - emissions >= 2) {
    best.first.resize(n);
    for (int k = 0; k < n; ++k) best.first[k] = E[k].emits;
    best.linear = (reduction(Ae, be) + reduction(A - Ae, b - be) - whole) / inflation;
    best.threshold = chi2_quantile(1.0 - o.false_alarm, 6);
    best.what = "its emissions and receptions";
  }
  const int points = std::max(1, n - 3);
  const double cp_threshold = chi2_quantile(1.0 - o.false_alarm / points, 6);
  Mat6d Ap = Mat6d::Zero();
  Vec6d bp = Vec6d::Zero();
  for (int k = 0; o.change_points && k + 2 < n; ++k) {
    Ap += E[k].A;
    bp += E[k].b;
    if (k < 1) continue;
    const double D = (reduction(Ap, bp) + reduction(A - Ap, b - bp) - whole) / inflation;
    if (best.first.empty() || D / cp_threshold > best.linear / best.threshold) {
      best.first.assign(n, false);
      for (int i = 0; i <= k; ++i) best.first[i] = true;
      best.linear = D;
      best.threshold = cp_threshold;
      best.what = "its couplings before and after the " + std::to_string(k + 1) + "th of " + std::to_string(n);
    }
  }
  return best;
}

}  // namespace

SplitTest split_test(const Layout& L, const MeasurementGraph& G, const NetworkState& x, SensorIndex s,
                     double inflation, const DiagnosisOptions& o) {
  SplitTest t;
  const std::vector<SensorEdge> E = sensor_edges(L, G, x, s);
  for (const auto& e : E) ++(e.emits ? t.emissions : t.receptions);
  const Split sp = best_split(E, std::max(1.0, inflation), o);
  t.threshold = sp.threshold;
  t.statistic = sp.linear;
  t.what = sp.what;
  if (sp.first.empty() || !(sp.linear > 0.5 * sp.threshold)) return t;  // first order suffices
  std::vector<const Edge*> all, one, two;
  for (size_t k = 0; k < E.size(); ++k) {
    all.push_back(E[k].edge);
    (sp.first[k] ? one : two).push_back(E[k].edge);
  }
  const double c_all = fit_pose(L, x, s, all, &t.all);
  const double c_one = fit_pose(L, x, s, one, &t.emit);
  const double c_two = fit_pose(L, x, s, two, &t.receive);
  t.statistic = (c_all - c_one - c_two) / std::max(1.0, inflation);
  t.separation = (t.emit.position - t.receive.position).norm();
  return t;
}

bool find_moved(const Layout& L, const MeasurementGraph& G, const NetworkState& x, double inflation,
                const std::vector<bool>& skip, const DiagnosisOptions& o, Diagnostic* found, SplitTest* best) {
  std::vector<SplitTest> tests(L.num_sensors());
  // One split test per sensor, independent of the others: on both cores.
  parallel_for(static_cast<size_t>(L.num_sensors()), 0, [&](size_t k) {
    const int s = static_cast<int>(k);
    if (skip.empty() || !skip[s]) tests[s] = split_test(L, G, x, SensorIndex(s), inflation, o);
  });
  std::vector<double> all;
  int who = -1, passing = 0;
  for (int s = 0; s < L.num_sensors(); ++s) {
    if (!skip.empty() && skip[s]) continue;
    const SplitTest& t = tests[s];
    all.push_back(t.statistic);
    if (!(t.statistic > t.threshold && t.separation > o.min_move_distance)) continue;
    ++passing;
    if (who < 0 || t.statistic > tests[who].statistic) who = s;
  }
  if (who < 0 || all.empty()) return false;
  std::vector<double> sorted = all;
  std::sort(sorted.begin(), sorted.end(), std::greater<double>());
  const double typical = sorted[sorted.size() / 2];
  const size_t k = std::min(sorted.size() - 1, static_cast<size_t>(std::max(3.0, o.systematic_fraction * sorted.size())));
  // A model error of the whole array splits many sensors alike: the one blamed must
  // stand out against the sensors' median and against the top of the others.
  const double stat = tests[who].statistic;
  if (passing > 1 && !(stat > o.relative_factor * std::max(typical, sorted[k]))) return false;
  if (!(stat > o.relative_factor * typical)) return false;
  *best = tests[who];
  found->kind = FaultKind::kMoved;
  found->sensors = {L.sensors()[who].id};
  found->statistic = best->statistic;
  found->threshold = best->threshold;
  std::string buf;
  buf = strformat("%s place it at poses %.2f mm apart (likelihood ratio %.1f, threshold %.1f for chi2(6) at false alarm "
                "%.0e; sensors' median %.1f)",
                best->what.c_str(), best->separation * 1e3, best->statistic, best->threshold, o.false_alarm, typical);
  found->evidence = buf;
  return true;
}

std::vector<int> find_outliers(const Layout& L, const MeasurementGraph& G, const NetworkState& x, double inflation,
                               const DiagnosisOptions& o, std::vector<Diagnostic>* found) {
  std::vector<int> per_sensor(L.num_sensors(), 0);
  for (const Edge& e : G.edges()) ++per_sensor[e.receiver.value];
  std::vector<int> out;
  EdgeLinearization lin;
  for (int k = 0; k < G.size(); ++k) {
    const Edge& e = G.edges()[k];
    if (e.residuals() == 0) continue;
    linearize_edge(L, x, e, FieldModel::kExact, EdgeJacobians::kNone, &lin);
    const double r2 = lin.residual.squaredNorm() / std::max(1.0, inflation);
    const double q = chi2_quantile(1.0 - o.false_alarm / std::max(1, per_sensor[e.receiver.value]), e.residuals());
    if (!(r2 > q)) continue;
    out.push_back(k);
    Diagnostic d;
    d.kind = FaultKind::kOutlier;
    d.sensors = {L.element(e.source).id, L.sensor(e.receiver).id};
    d.statistic = r2;
    d.threshold = q;
    std::string buf;
    buf = strformat("coupling %s -> %s: whitened residual norm^2 %.1f over %d entries (threshold %.1f)",
                  d.sensors[0].c_str(), d.sensors[1].c_str(), r2, e.residuals(), q);
    d.evidence = buf;
    found->push_back(d);
  }
  if (static_cast<int>(out.size()) > std::max(10, static_cast<int>(o.systematic_fraction * G.size()))) {
    found->resize(found->size() - out.size());  // the whole array misfits: a model error, not outliers
    out.clear();
  }
  return out;
}

}  // namespace opmloc
