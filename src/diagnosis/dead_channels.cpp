#include "diagnosis/dead_channels.h"
#include "io/file_util.h"

#include <cmath>
#include <cstdio>

#include "math/statistics.h"
#include "physics/coupling.h"

namespace opmloc {

namespace {

struct Energy {
  double measured = 0, expected = 0;
  int dof = 0;
};

struct Energies {
  std::vector<std::vector<Energy>> axis, coil;  // [sensor][axis], [sensor][coil]
  bool unit_weights = false;
};

Energies channel_energies(const Layout& L, const MeasurementGraph& G) {
  Energies E;
  for (const auto& s : L.sensors()) {
    E.axis.emplace_back(s.model.n());
    E.coil.emplace_back(s.model.m());
  }
  for (const Edge& edge : G.edges()) {
    const Measurement& m = G.measurement(edge);
    const Element& src = L.element(m.source_ref);
    const Element& rcv = L.sensor(m.receiver_ref);
    const CouplingMatrix<double> h =
        coupling<double>(EmitterCoils::of(src.model), ReceiverAxes::of(rcv.model, rcv.gains), src.pose.position,
                         src.pose.R, rcv.pose.position, rcv.pose.R, FieldModel::kDipole);
    const int n = static_cast<int>(m.coupling.rows()), mm = static_cast<int>(m.coupling.cols());
    if (m.covariance.size() == 0) E.unit_weights = true;
    for (int i = 0; i < n; ++i)
      for (int j = 0; j < mm; ++j) {
        const double var = m.covariance.size() ? m.covariance(i * mm + j, i * mm + j) : 1.0;
        const double t = m.coupling(i, j) * m.coupling(i, j) / var, e = h(i, j) * h(i, j) / var;
        Energy& a = E.axis[m.receiver_ref.value][i];
        a.measured += t;
        a.expected += e;
        ++a.dof;
        if (!m.source_ref.is_sensor()) continue;
        Energy& c = E.coil[m.source_ref.index][j];
        c.measured += t;
        c.expected += e;
        ++c.dof;
      }
  }
  return E;
}

// Whether a channel is dead; fills the diagnostic's evidence.
bool dead(const Energy& e, bool unit, const DiagnosisOptions& o, Diagnostic* d) {
  if (e.dof == 0) return false;
  std::string buf;
  if (unit) {
    d->statistic = e.measured / std::max(e.expected, 1e-300);
    d->threshold = 1e-4;
    buf = strformat("energy %.3g of the %.3g expected (no sigma given: threshold 1e-4 of it)",
                  e.measured, e.expected);
    d->evidence = buf;
    return e.expected > 0 && d->statistic < d->threshold;
  }
  d->statistic = e.measured;
  d->threshold = chi2_quantile(1.0 - o.false_alarm, e.dof);
  buf = strformat("whitened energy %.1f over %d entries: noise only (below %.1f, the chi2 quantile at false alarm %.0e; "
                "the nominal layout expects %.3g)",
                e.measured, e.dof, d->threshold, o.false_alarm, e.expected);
  d->evidence = buf;
  return e.expected > o.min_expected_snr2 * e.dof && e.measured < d->threshold;
}

}  // namespace

DeadChannels find_dead_channels(const Layout& L, const MeasurementGraph& G, const DiagnosisOptions& o) {
  const Energies E = channel_energies(L, G);
  DeadChannels out;
  out.mask.dead_axis.resize(L.num_sensors());
  out.mask.dead_coil.resize(L.num_sensors());
  for (int s = 0; s < L.num_sensors(); ++s) {
    out.mask.dead_axis[s].assign(E.axis[s].size(), false);
    out.mask.dead_coil[s].assign(E.coil[s].size(), false);
    for (size_t k = 0; k < E.axis[s].size(); ++k) {
      Diagnostic d;
      d.kind = FaultKind::kDeadAxis;
      d.sensors = {L.sensors()[s].id};
      d.axis = static_cast<int>(k);
      if (!dead(E.axis[s][k], E.unit_weights, o, &d)) continue;
      out.mask.dead_axis[s][k] = true;
      out.found.push_back(d);
    }
    for (size_t j = 0; j < E.coil[s].size(); ++j) {
      Diagnostic d;
      d.kind = FaultKind::kDeadCoil;
      d.sensors = {L.sensors()[s].id};
      d.coil = static_cast<int>(j);
      if (!dead(E.coil[s][j], E.unit_weights, o, &d)) continue;
      out.mask.dead_coil[s][j] = true;
      out.found.push_back(d);
    }
  }
  return out;
}

}  // namespace opmloc
