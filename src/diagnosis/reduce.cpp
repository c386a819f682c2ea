#include "diagnosis/reduce.h"

namespace opmloc {

LiveEntries live_entries(const Layout& L, const Measurement& m, const EntryMask& mask) {
  LiveEntries live;
  for (int i = 0; i < m.coupling.rows(); ++i)
    if (!mask.axis_dead(m.receiver_ref, i)) live.rows.push_back(i);
  for (int j = 0; j < m.coupling.cols(); ++j)
    if (!mask.coil_dead(m.source_ref, j)) live.cols.push_back(j);
  (void)L;
  return live;
}

Measurement restrict_measurement(const Measurement& m, const LiveEntries& live) {
  Measurement r = m;
  const int n = static_cast<int>(live.rows.size()), mm = static_cast<int>(live.cols.size());
  const int M = static_cast<int>(m.coupling.cols());
  r.coupling.resize(n, mm);
  if (m.quadrature.size()) r.quadrature.resize(n, mm);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < mm; ++j) {
      r.coupling(i, j) = m.coupling(live.rows[i], live.cols[j]);
      if (m.quadrature.size()) r.quadrature(i, j) = m.quadrature(live.rows[i], live.cols[j]);
    }
  if (!m.frequency.empty()) {
    r.frequency.clear();
    for (int j : live.cols) r.frequency.push_back(m.frequency[j]);
  }
  if (m.covariance.size()) {
    std::vector<int> idx;
    for (int i : live.rows)
      for (int j : live.cols) idx.push_back(i * M + j);
    r.covariance.resize(idx.size(), idx.size());
    for (size_t a = 0; a < idx.size(); ++a)
      for (size_t b = 0; b < idx.size(); ++b) r.covariance(a, b) = m.covariance(idx[a], idx[b]);
  }
  return r;
}

Layout reduced_layout(const Layout& L, const EntryMask& mask) {
  Layout R = L;
  for (int s = 0; s < L.num_sensors(); ++s) {
    const SensorIndex si(s);
    const EmitterRef ref = EmitterRef::of(si);
    const Element& e = L.sensors()[s];
    SensorModel model = e.model;
    std::vector<double> gains;
    model.measure_axes.clear();
    for (int a = 0; a < e.model.n(); ++a)
      if (!mask.axis_dead(si, a)) {
        model.measure_axes.push_back(e.model.measure_axes[a]);
        if (a < static_cast<int>(e.gains.size())) gains.push_back(e.gains[a]);
      }
    model.coils.clear();
    for (int c = 0; c < e.model.m(); ++c)
      if (!mask.coil_dead(ref, c)) model.coils.push_back(e.model.coils[c]);
    R.model_mut(ref) = model;
    R.gains_mut(si) = gains;
  }
  return R;
}

MeasurementGraph reduced_graph(const Layout& L, const MeasurementGraph& G, const EntryMask& mask) {
  std::vector<Measurement> ms = G.measurements();
  for (Measurement& m : ms) m = restrict_measurement(m, live_entries(L, m, mask));  // none live: no edge
  return G.with_measurements(std::move(ms), EntryMask{});
}

}  // namespace opmloc
