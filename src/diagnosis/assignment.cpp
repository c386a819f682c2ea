#include "diagnosis/assignment.h"
#include "io/file_util.h"

#include <algorithm>
#include <cstdio>
#include <limits>

#include "diagnosis/reduce.h"
#include "estimation/pair_estimator.h"

namespace opmloc {

// Shortest augmenting paths with potentials (the Jonker–Volgenant form of the
// Hungarian method), 1-based internally.
std::vector<int> min_cost_assignment(const Eigen::MatrixXd& a) {
  const int n = static_cast<int>(a.rows());
  const double inf = std::numeric_limits<double>::infinity();
  std::vector<double> u(n + 1, 0.0), v(n + 1, 0.0);
  std::vector<int> p(n + 1, 0), way(n + 1, 0);
  for (int i = 1; i <= n; ++i) {
    p[0] = i;
    int j0 = 0;
    std::vector<double> minv(n + 1, inf);
    std::vector<bool> used(n + 1, false);
    do {
      used[j0] = true;
      const int i0 = p[j0];
      double delta = inf;
      int j1 = 0;
      for (int j = 1; j <= n; ++j) {
        if (used[j]) continue;
        const double cur = a(i0 - 1, j - 1) - u[i0] - v[j];
        if (cur < minv[j]) {
          minv[j] = cur;
          way[j] = j0;
        }
        if (minv[j] < delta) {
          delta = minv[j];
          j1 = j;
        }
      }
      for (int j = 0; j <= n; ++j) {
        if (used[j]) {
          u[p[j]] += delta;
          v[j] -= delta;
        } else {
          minv[j] -= delta;
        }
      }
      j0 = j1;
    } while (p[j0] != 0);
    do {
      const int j1 = way[j0];
      p[j0] = p[j1];
      j0 = j1;
    } while (j0);
  }
  std::vector<int> row_to_col(n, -1);
  for (int j = 1; j <= n; ++j)
    if (p[j] > 0) row_to_col[p[j] - 1] = j - 1;
  return row_to_col;
}

namespace {

// The cycle through i of the permutation.
std::vector<int> cycle_of(const std::vector<int>& perm, int i) {
  std::vector<int> c{i};
  for (int j = perm[i]; j != i; j = perm[j]) c.push_back(j);
  return c;
}

Diagnostic swap_diagnostic(const Layout& L, const std::vector<PoseEstimate>& est, const std::vector<int>& cyc,
                           const std::vector<int>& perm, const DiagnosisOptions& o) {
  Diagnostic d;
  d.kind = FaultKind::kSwapped;
  std::string detail;
  double gain = 0;
  for (int i : cyc) {
    const Vec3d& p = est[i].pose.position;
    const double own = (p - L.sensors()[i].pose.position).norm(), there = (p - L.sensors()[perm[i]].pose.position).norm();
    gain += own * own - there * there;
    d.sensors.push_back(L.sensors()[i].id);
    std::string buf;
    buf = strformat("%s%s is %.1f mm from its place, %.1f mm from %s's", detail.empty() ? "" : "; ",
                  L.sensors()[i].id.c_str(), own * 1e3, there * 1e3, L.sensors()[perm[i]].id.c_str());
    detail += buf;
  }
  d.statistic = gain;
  d.threshold = o.min_swap_distance * o.min_swap_distance;
  d.evidence = detail + " (assignment of the estimates to the nominal places)";
  return d;
}

}  // namespace

Swaps find_swaps(const Layout& L, const std::vector<PoseEstimate>& est, const DiagnosisOptions& o) {
  const int N = L.num_sensors();
  Swaps out;
  out.place.resize(N);
  for (int i = 0; i < N; ++i) out.place[i] = i;
  std::vector<int> idx;  // the ok sensors
  for (int i = 0; i < N; ++i)
    if (est[i].ok()) idx.push_back(i);
  const int K = static_cast<int>(idx.size());
  if (K < 2) return out;
  Eigen::MatrixXd cost(K, K);
  for (int a = 0; a < K; ++a)
    for (int b = 0; b < K; ++b) cost(a, b) = (est[idx[a]].pose.position - L.sensors()[idx[b]].pose.position).squaredNorm();
  const std::vector<int> sub = min_cost_assignment(cost);
  std::vector<int> perm(N);
  for (int i = 0; i < N; ++i) perm[i] = i;
  for (int a = 0; a < K; ++a) perm[idx[a]] = idx[sub[a]];
  std::vector<bool> seen(N, false);
  for (int i = 0; i < N; ++i) {
    if (seen[i] || perm[i] == i) continue;
    const std::vector<int> cyc = cycle_of(perm, i);
    bool far = true;
    for (int k : cyc) {
      seen[k] = true;
      const Vec3d& p = est[k].pose.position;
      const double own = (p - L.sensors()[k].pose.position).norm(), there = (p - L.sensors()[perm[k]].pose.position).norm();
      far = far && own > o.min_swap_distance && there < own;
    }
    if (!far) continue;
    for (int k : cyc) out.place[k] = perm[k];
    out.found.push_back(swap_diagnostic(L, est, cyc, perm, o));
  }
  return out;
}

namespace {

// Per label pair (i, k): the measured distance (dipole closed form; averaged over both
// directions), or NaN.
Eigen::MatrixXd pair_distances(const Layout& L, const MeasurementGraph& G, const EntryMask& mask) {
  const int N = L.num_sensors();
  Eigen::MatrixXd sum = Eigen::MatrixXd::Zero(N, N), cnt = Eigen::MatrixXd::Zero(N, N);
  for (const Edge& e : G.edges()) {
    if (!e.source.is_sensor()) continue;
    const Measurement& m = G.measurement(e);
    const LiveEntries live = live_entries(L, m, mask);
    if (live.rows.size() != 3 || live.cols.size() != 3) continue;
    const PairProblem P = pair_problem(L, m);
    const auto g = closed_form_pair_guess(P);
    if (!g) continue;
    const int a = m.source_ref.index, b = m.receiver_ref.value;
    sum(a, b) += g->position.norm();
    sum(b, a) += g->position.norm();
    cnt(a, b) += 1;
    cnt(b, a) += 1;
  }
  Eigen::MatrixXd d = Eigen::MatrixXd::Constant(N, N, std::numeric_limits<double>::quiet_NaN());
  for (int a = 0; a < N; ++a)
    for (int b = 0; b < N; ++b)
      if (cnt(a, b) > 0) d(a, b) = sum(a, b) / cnt(a, b);
  return d;
}

// cost(i, j) of label i at place j, and the median mismatch of i at its own place.
Eigen::MatrixXd profile_costs(const Layout& L, const Eigen::MatrixXd& d, double cap, std::vector<double>* own_median) {
  const int N = L.num_sensors();
  Eigen::MatrixXd cost = Eigen::MatrixXd::Zero(N, N);
  own_median->assign(N, 0.0);
  for (int i = 0; i < N; ++i) {
    std::vector<double> own;
    for (int j = 0; j < N; ++j)
      for (int k = 0; k < N; ++k) {
        if (k == i || std::isnan(d(i, k))) continue;
        const double D = (L.sensors()[j].pose.position - L.sensors()[k].pose.position).norm();
        const double r = k == j ? cap : std::abs(d(i, k) - D);
        cost(i, j) += std::min(r * r, cap * cap);
        if (j == i) own.push_back(r);
      }
    if (own.empty()) continue;
    std::nth_element(own.begin(), own.begin() + own.size() / 2, own.end());
    (*own_median)[i] = own[own.size() / 2];
  }
  return cost;
}

}  // namespace

Swaps find_swaps_from_distances(const Layout& L, const MeasurementGraph& C, const EntryMask& mask,
                                const DiagnosisOptions& o) {
  const int N = L.num_sensors();
  Swaps out;
  out.place.resize(N);
  for (int i = 0; i < N; ++i) out.place[i] = i;
  if (N < 3) return out;
  const Eigen::MatrixXd d = pair_distances(L, C, mask);
  std::vector<double> own;
  const double cap = 2.0 * o.min_swap_distance;
  const Eigen::MatrixXd cost = profile_costs(L, d, cap, &own);
  const std::vector<int> perm = min_cost_assignment(cost);
  std::vector<bool> seen(N, false);
  for (int i = 0; i < N; ++i) {
    if (seen[i] || perm[i] == i) continue;
    const std::vector<int> cyc = cycle_of(perm, i);
    bool clear = true;
    double least = 1e300;
    std::string detail;
    for (int k : cyc) {
      seen[k] = true;
      clear = clear && own[k] > o.min_swap_distance && cost(k, perm[k]) < 0.25 * cost(k, k);
      least = std::min(least, own[k]);
      std::string buf;
      buf = strformat("%s%s's distances to its partners differ from its place's by %.1f mm (median), "
                    "fit %s's place", detail.empty() ? "" : "; ", L.sensors()[k].id.c_str(), own[k] * 1e3,
                    L.sensors()[perm[k]].id.c_str());
      detail += buf;
    }
    if (!clear) continue;
    Diagnostic dg;
    dg.kind = FaultKind::kSwapped;
    for (int k : cyc) {
      dg.sensors.push_back(L.sensors()[k].id);
      out.place[k] = perm[k];
    }
    dg.statistic = least;  // m: the smallest median mismatch of the cycle at its own places
    dg.threshold = o.min_swap_distance;
    dg.evidence = detail + " (assignment of the measured pair distances to the nominal places)";
    out.found.push_back(dg);
  }
  return out;
}

Layout with_places(const Layout& L, const std::vector<int>& place) {
  Layout out = L;
  for (int i = 0; i < L.num_sensors(); ++i)
    if (place[i] != i) out.set_pose(EmitterRef::of(SensorIndex(i)), L.sensors()[place[i]].pose);
  return out;
}

}  // namespace opmloc
