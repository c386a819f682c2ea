#include "estimation/measurement_graph.h"

#include <cmath>

namespace opmloc {

Edge MeasurementGraph::make_edge(const Layout& layout, const Measurement& m, const EntryMask& mask) {
  Edge e;
  if (m.resolved()) {
    e.source = m.source_ref;
    e.receiver = m.receiver_ref;
  } else {
    e.source = layout.ref(m.source);
    const EmitterRef r = layout.ref(m.receiver);
    if (!r.is_sensor()) throw InputError("couplings: receiver \"" + m.receiver + "\" is not a sensor");
    e.receiver = r.sensor();
  }
  e.n = static_cast<int>(m.coupling.rows());
  e.m = static_cast<int>(m.coupling.cols());
  const int q = e.n * e.m;
  e.measured.resize(q);
  for (int i = 0; i < e.n; ++i)
    for (int j = 0; j < e.m; ++j) e.measured(i * e.m + j) = m.coupling(i, j);
  e.offset = SmallVector::Zero(q);
  std::vector<bool> used;
  for (int i = 0; i < e.n; ++i)
    for (int j = 0; j < e.m; ++j)
      if (mask.axis_dead(e.receiver, i) || mask.coil_dead(e.source, j)) {
        if (used.empty()) used.assign(q, true);
        used[i * e.m + j] = false;
      }
  e.noise = NoiseModel::from_covariance(m.covariance, q, used);
  return e;
}

MeasurementGraph MeasurementGraph::build(const Layout& layout, const CouplingSet& set,
                                         const EntryMask& mask, const std::vector<bool>& keep) {
  MeasurementGraph g;
  g.edges_.reserve(set.measurements.size());
  for (size_t k = 0; k < set.measurements.size(); ++k) {
    if (!keep.empty() && !keep[k]) continue;
    Edge e = make_edge(layout, set.measurements[k], mask);
    e.measurement = static_cast<int>(k);
    const auto& f = set.measurements[k].frequency;
    for (int j = 0; j < e.m && j < static_cast<int>(f.size()); ++j)
      if (f[j] > 0) {
        e.frequency[j] = f[j];
        g.frequency_index(f[j]);
      }
    if (e.residuals() == 0) continue;  // every entry masked
    g.add(std::move(e));
  }
  return g;
}

void MeasurementGraph::add(Edge e) {
  unit_weights_ = unit_weights_ || e.noise.unit_weights();
  edges_.push_back(std::move(e));
}

int MeasurementGraph::frequency_index(double f) {
  for (size_t k = 0; k < frequencies_.size(); ++k)
    if (std::abs(frequencies_[k] - f) <= 1e-9 * f) return static_cast<int>(k);
  frequencies_.push_back(f);
  return static_cast<int>(frequencies_.size()) - 1;
}

int MeasurementGraph::total_residuals() const {
  int r = 0;
  for (const auto& e : edges_) r += e.residuals();
  return r;
}

}  // namespace opmloc
