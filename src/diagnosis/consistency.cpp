#include "diagnosis/consistency.h"
#include "io/file_util.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

#include "estimation/chart.h"
#include "estimation/edge_model.h"
#include "math/chart_solver.h"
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

// Levenberg–Marquardt on the pose of s alone over `edges` (in the chart at its start);
// chi2 at the optimum (NaN when the fit could not be evaluated: no split is then found).
double fit_pose(const Layout& L, NetworkState x, SensorIndex s, const std::vector<const Edge*>& edges, Pose* out) {
  const Pose start = x.pose[s.value];
  const int rows = residual_rows(edges);
  EdgeLinearization lin;
  const auto eval = [&](const Vec6d& d, double* r, double* J) {
    x.pose[s.value] = pose_plus(start, d);
    const Mat6d D = J_tangent_step_pose(d);
    StackedRows<6> stack(rows, r, J);
    for (const Edge* e : edges) {
      linearize_edge(L, x, *e, FieldModel::kExact, J ? EdgeJacobians::kPoses : EdgeJacobians::kNone, &lin);
      const auto& J_res_pose = e->receiver == s ? lin.J_rcv_pose : lin.J_src_geom;
      stack.add(lin.residual, J_res_pose, D);
    }
    return stack.complete();
  };
  const ChartSolution<6> sol = solve_in_chart<6>(rows, eval, LmOptions{30, 1e-10});
  *out = pose_plus(start, sol.step);
  return sol.ok ? sol.chi2 : std::numeric_limits<double>::quiet_NaN();
}

// A candidate split of the sensor's edges into two sets, with its first-order statistic.
struct Split {
  std::vector<bool> first;  // per sensor edge: in the first set
  double linear = 0, threshold = 0;
  std::string what;
  double ratio() const { return linear / threshold; }
};

// The candidates: emissions against receptions (threshold at false_alarm), and the best
// change point of the acquisition order (Bonferroni over the change points).
std::vector<Split> candidate_splits(const std::vector<SensorEdge>& E, double inflation, const DiagnosisOptions& o) {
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
  std::vector<Split> out;
  if (emissions >= 2 && n - emissions >= 2) {
    Split s;
    s.first.resize(n);
    for (int k = 0; k < n; ++k) s.first[k] = E[k].emits;
    s.linear = (reduction(Ae, be) + reduction(A - Ae, b - be) - whole) / inflation;
    s.threshold = chi2_quantile(1.0 - o.false_alarm, 6);
    s.what = "its emissions and receptions";
    out.push_back(s);
  }
  const int points = std::max(1, n - 3);
  const double cp_threshold = chi2_quantile(1.0 - o.false_alarm / points, 6);
  Mat6d Ap = Mat6d::Zero();
  Vec6d bp = Vec6d::Zero();
  Split best;
  for (int k = 0; o.change_points && k + 2 < n; ++k) {
    Ap += E[k].A;
    bp += E[k].b;
    if (k < 1) continue;
    const double D = (reduction(Ap, bp) + reduction(A - Ap, b - bp) - whole) / inflation;
    if (best.first.empty() || D > best.linear) {
      best.first.assign(n, false);
      for (int i = 0; i <= k; ++i) best.first[i] = true;
      best.linear = D;
      best.threshold = cp_threshold;
      best.what = "its couplings before and after the " + std::to_string(k + 1) + "th of " + std::to_string(n);
    }
  }
  if (!best.first.empty()) out.push_back(best);
  return out;
}

// chi2 of each of `edges` with the pose of s at p, the rest at x.
std::vector<double> edge_chi2(const Layout& L, NetworkState x, SensorIndex s, const Pose& p,
                              const std::vector<const Edge*>& edges) {
  x.pose[s.value] = p;
  EdgeLinearization lin;
  std::vector<double> out;
  for (const Edge* e : edges) {
    linearize_edge(L, x, *e, FieldModel::kExact, EdgeJacobians::kNone, &lin);
    out.push_back(lin.residual.squaredNorm());
  }
  return out;
}

// The exact likelihood ratio of a split (the three poses refitted), with the sides.
struct ExactSplit {
  double D = 0;
  double misfit = 0;  // chi2 of the two sides at their poses, inflation removed
  Pose one, two;
  std::vector<const Edge*> first, second;
};

ExactSplit exact_split(const Layout& L, const NetworkState& x, SensorIndex s, const std::vector<SensorEdge>& E,
                       const std::vector<bool>& first, double c_all, double inflation) {
  ExactSplit r;
  for (size_t k = 0; k < E.size(); ++k) (first[k] ? r.first : r.second).push_back(E[k].edge);
  const double c_one = fit_pose(L, x, s, r.first, &r.one);
  const double c_two = fit_pose(L, x, s, r.second, &r.two);
  r.D = (c_all - c_one - c_two) / inflation;
  r.misfit = (c_one + c_two) / inflation;
  return r;
}

// A split one coupling carries is an outlier, not a move: the split refitted without the
// coupling that contributes most to D (its chi2 at the common pose less at its side's).
double without_the_largest(const Layout& L, const NetworkState& x, SensorIndex s, const Pose& all,
                           const ExactSplit& r, double inflation, int* largest) {
  std::vector<const Edge*> edges = r.first;
  edges.insert(edges.end(), r.second.begin(), r.second.end());
  const std::vector<double> at_all = edge_chi2(L, x, s, all, edges), one = edge_chi2(L, x, s, r.one, r.first),
                            two = edge_chi2(L, x, s, r.two, r.second);
  size_t worst = 0;
  double most = -HUGE_VAL;
  for (size_t k = 0; k < edges.size(); ++k) {
    const double gain = at_all[k] - (k < r.first.size() ? one[k] : two[k - r.first.size()]);
    if (gain > most) most = gain, worst = k;
  }
  *largest = edges[worst]->measurement;
  std::vector<const Edge*> rest, a = r.first, b = r.second;
  for (size_t k = 0; k < edges.size(); ++k)
    if (k != worst) rest.push_back(edges[k]);
  (worst < r.first.size() ? a : b).erase((worst < r.first.size() ? a.begin() + worst : b.begin() + (worst - r.first.size())));
  if (a.size() < 2 || b.size() < 2) return 0;  // one side was little more than that coupling
  Pose p;
  const double c_rest = fit_pose(L, x, s, rest, &p), c_a = fit_pose(L, x, s, a, &p), c_b = fit_pose(L, x, s, b, &p);
  return (c_rest - c_a - c_b) / inflation;
}

}  // namespace

SplitTest split_test(const Layout& L, const MeasurementGraph& G, const NetworkState& x, SensorIndex s,
                     double inflation, const DiagnosisOptions& o) {
  SplitTest t;
  inflation = std::max(1.0, inflation);
  const std::vector<SensorEdge> E = sensor_edges(L, G, x, s);
  for (const auto& e : E) ++(e.emits ? t.emissions : t.receptions);
  const std::vector<Split> splits = candidate_splits(E, inflation, o);
  if (splits.empty()) return t;
  const Split* sp = &splits[0];
  for (const Split& c : splits)
    if (c.ratio() > sp->ratio()) sp = &c;
  t.threshold = sp->threshold;
  t.statistic = sp->linear;
  t.what = sp->what;
  if (!(sp->ratio() > 0.5)) return t;  // first order suffices
  // Near or beyond its threshold: each candidate refitted exactly (a move of millimetres
  // is not linear, and the first order may rank an impure split first), the best kept.
  std::vector<const Edge*> all;
  for (const auto& e : E) all.push_back(e.edge);
  const double c_all = fit_pose(L, x, s, all, &t.all);
  ExactSplit best;
  bool have = false;
  for (const Split& c : splits) {
    if (!(c.ratio() > 0.5)) continue;
    ExactSplit r = exact_split(L, x, s, E, c.first, c_all, inflation);
    // The larger likelihood ratio: the purer split (a move's exact change point).
    if (have && !(r.D > t.statistic)) continue;
    have = true;
    t.statistic = r.D, t.threshold = c.threshold, t.what = c.what;
    best = std::move(r);
  }
  if (o.robust_split && t.statistic > t.threshold) t.statistic = std::min(t.statistic, without_the_largest(L, x, s, t.all, best, inflation, &t.largest));
  t.emit = best.one, t.receive = best.two;
  t.misfit = best.misfit;
  for (const auto& e : E) t.dof += e.edge->residuals();
  t.dof -= 12;
  t.separation = (t.emit.position - t.receive.position).norm();
  for (const Edge* e : best.first) t.first.push_back(e->measurement);
  for (const Edge* e : best.second) t.second.push_back(e->measurement);
  return t;
}

std::vector<SplitTest> split_tests(const Layout& L, const MeasurementGraph& G, const NetworkState& x, double inflation,
                                   const std::vector<bool>& skip, const DiagnosisOptions& o) {
  std::vector<SplitTest> tests(L.num_sensors());
  // One split test per sensor, independent of the others: on both cores.
  parallel_for(static_cast<size_t>(L.num_sensors()), 0, [&](size_t k) {
    const int s = static_cast<int>(k);
    if (skip.empty() || !skip[s]) tests[s] = split_test(L, G, x, SensorIndex(s), inflation, o);
  });
  return tests;
}

bool split_passes(const SplitTest& t, const DiagnosisOptions& o) {
  // A move explains most of the sensor's misfit; several bad couplings split it too, and
  // their two poses leave most of theirs.
  const bool explains = t.dof <= 0 || t.misfit - t.dof <= o.max_unexplained * t.statistic;
  return t.statistic > t.threshold && t.separation > o.min_move_distance && explains;
}

bool stands_out(double statistic, const std::vector<const SplitTest*>& others, const DiagnosisOptions& o,
                double* typical) {
  std::vector<double> sorted = {statistic};
  int passing = 1;
  for (const SplitTest* t : others) {
    sorted.push_back(t->statistic);
    passing += split_passes(*t, o);
  }
  std::sort(sorted.begin(), sorted.end(), std::greater<double>());
  *typical = sorted[sorted.size() / 2];
  const size_t k = std::min(sorted.size() - 1, static_cast<size_t>(std::max(3.0, o.systematic_fraction * sorted.size())));
  // A model error of the whole array splits many sensors alike: the one blamed must
  // stand out against the sensors' median and against the top of the others.
  if (passing > 1 && !(statistic > o.relative_factor * std::max(*typical, sorted[k]))) return false;
  return statistic > o.relative_factor * *typical;
}

MovedCandidate moved_candidate(const Layout& L, const MeasurementGraph& G, const NetworkState& x, double inflation,
                               const std::vector<bool>& skip, const DiagnosisOptions& o) {
  const std::vector<SplitTest> tests = split_tests(L, G, x, inflation, skip, o);
  MovedCandidate c;
  for (int s = 0; s < L.num_sensors(); ++s) {
    if ((!skip.empty() && skip[s]) || !split_passes(tests[s], o)) continue;
    if (c.sensor < 0 || tests[s].statistic > tests[c.sensor].statistic) c.sensor = s;
  }
  if (c.sensor < 0) return c;
  c.test = tests[c.sensor];
  std::vector<const SplitTest*> others;
  for (int s = 0; s < L.num_sensors(); ++s)
    if (s != c.sensor && (skip.empty() || !skip[s])) others.push_back(&tests[s]);
  c.stands_out = stands_out(c.test.statistic, others, o, &c.typical);
  if (!(c.test.statistic > o.relative_factor * c.typical)) c.sensor = -1;  // not even against the median
  return c;
}

Diagnostic moved_diagnostic(const Layout& L, const MovedCandidate& c, const DiagnosisOptions& o) {
  Diagnostic d;
  d.kind = FaultKind::kMoved;
  d.sensors = {L.sensors()[c.sensor].id};
  d.statistic = c.test.statistic;
  d.threshold = c.test.threshold;
  d.evidence = strformat("%s place it at poses %.2f mm apart (likelihood ratio %.1f, threshold %.1f for chi2(6) at "
                         "false alarm %.0e; sensors' median %.1f; chi2 %.0f over %d left at the two poses)",
                         c.test.what.c_str(), c.test.separation * 1e3, c.test.statistic, c.test.threshold,
                         o.false_alarm, c.typical, c.test.misfit, c.test.dof);
  return d;
}

bool find_moved(const Layout& L, const MeasurementGraph& G, const NetworkState& x, double inflation,
                const std::vector<bool>& skip, const DiagnosisOptions& o, Diagnostic* found, SplitTest* best) {
  const MovedCandidate c = moved_candidate(L, G, x, inflation, skip, o);
  if (c.sensor < 0 || !c.stands_out) return false;
  *best = c.test;
  *found = moved_diagnostic(L, c, o);
  return true;
}

static Diagnostic outlier_diagnostic(const Layout& L, const Edge& e, double r2, double threshold) {
  Diagnostic d;
  d.kind = FaultKind::kOutlier;
  d.sensors = {L.element(e.source).id, L.sensor(e.receiver).id};
  d.statistic = r2;
  d.threshold = threshold;
  d.evidence = strformat("coupling %s -> %s: whitened residual norm^2 %.1f over %d entries (threshold %.1f)",
                         d.sensors[0].c_str(), d.sensors[1].c_str(), r2, e.residuals(), threshold);
  return d;
}

Diagnostic outlier_diagnostic(const Layout& L, const MeasurementGraph& G, const NetworkState& x, int measurement,
                              double inflation, const DiagnosisOptions& o) {
  int per_sensor = 0;
  const Edge* edge = nullptr;
  for (const Edge& e : G.edges()) {
    if (e.measurement == measurement) edge = &e;
  }
  if (!edge) return {};
  for (const Edge& e : G.edges()) per_sensor += e.receiver == edge->receiver;
  EdgeLinearization lin;
  linearize_edge(L, x, *edge, FieldModel::kExact, EdgeJacobians::kNone, &lin);
  return outlier_diagnostic(L, *edge, lin.residual.squaredNorm() / std::max(1.0, inflation),
                            chi2_quantile(1.0 - o.false_alarm / std::max(1, per_sensor), edge->residuals()));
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
    found->push_back(outlier_diagnostic(L, e, r2, q));
  }
  if (static_cast<int>(out.size()) > std::max(10, static_cast<int>(o.systematic_fraction * G.size()))) {
    found->resize(found->size() - out.size());  // the whole array misfits: a model error, not outliers
    out.clear();
  }
  return out;
}

}  // namespace opmloc
