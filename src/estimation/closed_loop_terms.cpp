#include "estimation/closed_loop_terms.h"

#include <map>

#include "physics/closed_loop.h"

namespace opmloc {

bool any_closed_loop(const Layout& L) {
  for (const auto& e : L.sensors())
    if (e.model.feedback == Feedback::kClosedLoop) return true;
  return false;
}

double update_closed_loop_offsets(const Layout& L, const NetworkState& x, FieldModel model, MeasurementGraph* g) {
  const int N = L.num_sensors();
  std::vector<EmitterCoils> coils;
  std::vector<ReceiverAxes> axes;
  std::vector<bool> fb;
  for (int i = 0; i < N; ++i) {
    coils.push_back(emitter_view(L, x, EmitterRef::of(SensorIndex(i))));
    axes.push_back(receiver_view(L, x, SensorIndex(i)));
    fb.push_back(L.sensors()[i].model.feedback == Feedback::kClosedLoop);
  }
  const ClosedLoopNetwork net(coils, axes, x.pose, fb, model);
  std::map<EmitterRef, std::vector<int>> by_emitter;
  for (int k = 0; k < g->size(); ++k) by_emitter[g->edges()[k].source].push_back(k);
  const double curvature = x.chain.size() > 0 ? x.chain(0) : 0.0;
  double change = 0;
  for (const auto& [e, ks] : by_emitter) {
    const EmitterCoils ev = emitter_view(L, x, e);
    const Pose pe = emitter_pose(L, x, e);
    const auto z = closed_loop_readings(net, ev, pe, e.is_sensor() ? e.index : -1, axes, x.pose, model);
    for (int k : ks) {
      Edge& edge = g->mutable_edges()[k];
      const int r = edge.receiver.value;
      const Pose& pr = x.pose[r];
      const CouplingMatrix<double> open = coupling<double>(ev, axes[r], pe.position, pe.R, pr.position, pr.R, model);
      SmallVector off(edge.entries());
      for (int i = 0; i < edge.n; ++i)
        for (int j = 0; j < edge.m; ++j) {
          const double chain = 1.0 + curvature * edge.frequency[j] * edge.frequency[j];
          off(i * edge.m + j) = (z[r](i, j) - open(i, j)) * chain;
        }
      SmallVector d(edge.residuals());
      edge.noise.whiten(SmallVector(off - edge.offset), &d);
      // Without sigmas (unit weights, T): relative to the coupling, 1e-4 ~ 1e-12 of it.
      const double scale = edge.noise.unit_weights() ? 1e-8 * std::max(1e-300, edge.measured.cwiseAbs().maxCoeff()) : 1.0;
      change = std::max(change, d.cwiseAbs().maxCoeff() / scale);
      edge.offset = off;
    }
  }
  return change;
}

}  // namespace opmloc
