#include "estimation/gauge.h"

#include <queue>

#include "physics/rotation.h"

namespace opmloc {

std::string Gauge::describe(const Layout& L) const {
  switch (kind) {
    case GaugeKind::kFixedSources: return "fixed_sources";
    case GaugeKind::kReference: return "reference:" + L.sensor(held).id;
    case GaugeKind::kFitToNominal: return "rigid_fit_to_nominal";
  }
  return "";
}

SensorIndex anchor_sensor(const Layout& L, const MeasurementGraph& graph) {
  const int N = L.num_sensors();
  std::vector<int> degree(N, 0), emits(N, 0);
  for (const Edge& e : graph.edges()) {
    if (e.source.is_head_coil()) continue;
    ++degree[e.receiver.value];
    if (e.source.is_sensor()) {
      ++degree[e.source.index];
      emits[e.source.index] = 1;
    }
  }
  SensorIndex best;
  double best_score = 0;
  for (int i = 0; i < N; ++i) {
    const double score = degree[i] + 0.5 * emits[i];
    if (score > best_score) {
      best_score = score;
      best = SensorIndex(i);
    }
  }
  return best;
}

Gauge choose_gauge(const Layout& L, const MeasurementGraph& graph, std::optional<SensorIndex> reference) {
  Gauge g;
  if (reference) {
    g.kind = GaugeKind::kReference;
    g.held = *reference;
    return g;
  }
  for (const Edge& e : graph.edges())
    if (e.source.is_fixed()) {
      g.kind = GaugeKind::kFixedSources;
      return g;
    }
  g.held = anchor_sensor(L, graph);
  return g;
}

std::vector<bool> reachable_sensors(const Layout& L, const MeasurementGraph& graph, const Gauge& gauge) {
  const int N = L.num_sensors();
  std::vector<std::vector<int>> adj(N);
  std::vector<bool> from_fixed(N, false);
  for (const Edge& e : graph.edges()) {
    const int r = e.receiver.value;
    if (e.source.is_fixed()) {
      from_fixed[r] = true;
    } else if (e.source.is_sensor()) {
      adj[e.source.index].push_back(r);
      adj[r].push_back(e.source.index);
    }
  }
  std::vector<bool> seen(N, false);
  std::queue<int> q;
  if (gauge.kind == GaugeKind::kFixedSources) {
    for (int i = 0; i < N; ++i)
      if (from_fixed[i]) {
        seen[i] = true;
        q.push(i);
      }
  } else if (gauge.held.valid()) {
    const int a = gauge.held.value;
    if (!adj[a].empty() || gauge.kind == GaugeKind::kReference) {
      seen[a] = true;
      q.push(a);
    }
  }
  while (!q.empty()) {
    const int i = q.front();
    q.pop();
    for (int j : adj[i])
      if (!seen[j]) {
        seen[j] = true;
        q.push(j);
      }
  }
  return seen;
}

SE3 fit_rigid(const std::vector<Vec3d>& from, const std::vector<Vec3d>& to,
              const std::vector<double>& weights) {
  const size_t n = from.size();
  double W = 0;
  Vec3d cf = Vec3d::Zero(), ct = Vec3d::Zero();
  for (size_t k = 0; k < n; ++k) {
    const double w = weights.empty() ? 1.0 : weights[k];
    W += w;
    cf += w * from[k];
    ct += w * to[k];
  }
  SE3 T;
  if (!(W > 0)) return T;
  cf /= W;
  ct /= W;
  Mat3d H = Mat3d::Zero();
  for (size_t k = 0; k < n; ++k) {
    const double w = weights.empty() ? 1.0 : weights[k];
    H += w * (to[k] - ct) * (from[k] - cf).transpose();
  }
  T.R = project_to_so3(H);
  T.t = ct - T.R * cf;
  return T;
}

SE3 fit_to_layout(const std::vector<PoseEstimate>& est, const Layout& target, const std::vector<int>* place) {
  std::vector<Vec3d> from, to;
  for (size_t k = 0; k < est.size(); ++k) {
    if (!est[k].ok()) continue;
    int t = -1;
    if (place) {
      t = (*place)[k];
    } else if (const auto r = target.find(est[k].id); r && r->is_sensor()) {
      t = r->index;
    }
    if (t < 0) continue;
    from.push_back(est[k].pose.position);
    to.push_back(target.sensors()[t].pose.position);
  }
  if (from.size() < 3) return SE3{};
  return fit_rigid(from, to);
}

void transform_estimates(const SE3& T, std::vector<PoseEstimate>* est) {
  for (auto& e : *est) {
    if (!e.ok()) continue;
    e.pose = T.apply(e.pose);
    e.covariance = T.transform_covariance(e.covariance);
    if (e.calibration) {
      for (auto& a : e.calibration->sensing_axes) a = T.R * a;
      for (auto& m : e.calibration->coil_moments) m = T.R * m;
    }
  }
}

Mat3d average_rotations(const std::vector<Mat3d>& Rs, const std::vector<double>& weights) {
  Mat3d S = Mat3d::Zero();
  for (size_t k = 0; k < Rs.size(); ++k) S += (weights.empty() ? 1.0 : weights[k]) * Rs[k];
  return project_to_so3(S);
}

}  // namespace opmloc
