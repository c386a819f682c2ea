#include "diagnosis/polarity.h"
#include "io/file_util.h"

#include <algorithm>
#include <cstdio>
#include <map>

#include "diagnosis/reduce.h"
#include "estimation/pair_estimator.h"
#include "io/parallel.h"

namespace opmloc {

namespace {

struct PairFit {
  double chi2 = -1;      // per dof (-1: no fit)
  double from_prior = 0; // m, between the fitted and the nominal relative position
};

// One pair fit with the measurement's entries negated by `sign` (n x m of +-1).
PairFit pair_fit(const Layout& L, const Measurement& m, const EntryMask& mask, const Eigen::MatrixXd& sign) {
  Measurement s = m;
  s.coupling = m.coupling.cwiseProduct(sign);
  if (s.covariance.size()) {
    const Eigen::VectorXd d = flatten_row_major(sign);
    s.covariance = d.asDiagonal() * m.covariance * d.asDiagonal();
  }
  const LiveEntries live = live_entries(L, m, mask);
  const Measurement r = restrict_measurement(s, live);
  const Element& src = L.element(m.source_ref);
  const Element& rcv = L.sensor(m.receiver_ref);
  SensorModel sm = src.model, rm = rcv.model;
  sm.coils.clear();
  for (int j : live.cols) sm.coils.push_back(src.model.coils[j]);
  rm.measure_axes.clear();
  std::vector<double> gains;
  for (int i : live.rows) {
    rm.measure_axes.push_back(rcv.model.measure_axes[i]);
    if (i < static_cast<int>(rcv.gains.size())) gains.push_back(rcv.gains[i]);
  }
  PairProblem P;
  P.src = &sm;
  P.rcv = &rm;
  P.gains = gains;
  P.couplings = {r.coupling};
  if (r.covariance.size()) P.covariances = {r.covariance};
  PairOptions po;
  po.prior_position = src.pose.R.transpose() * (rcv.pose.position - src.pose.position);
  po.prior_rotation = src.pose.R.transpose() * rcv.pose.R;
  const PairResult res = estimate_pair(P, po);
  // A fit that did not converge counts with its cost: a pair no pose explains.
  const bool fitted = res.status == PairStatus::kOk || res.status == PairStatus::kAmbiguous || res.status == PairStatus::kFailed;
  if (res.dof <= 0 || !fitted) return {};
  return {2.0 * res.chosen.cost / res.dof, (res.chosen.pose.position - *po.prior_position).norm()};
}

double median(std::vector<double> v) {
  v.erase(std::remove_if(v.begin(), v.end(), [](double x) { return x < 0; }), v.end());
  if (v.empty()) return -1.0;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

// The measurements of each sensor as source and as receiver, nearest first, at most k.
struct Neighbourhood {
  std::vector<std::vector<int>> as_source, as_receiver;
};

// Indices into the graph's edges.
Neighbourhood neighbourhoods(const Layout& L, const MeasurementGraph& G, int k) {
  Neighbourhood nb;
  nb.as_source.resize(L.num_sensors());
  nb.as_receiver.resize(L.num_sensors());
  const std::vector<Edge>& edges = G.edges();
  for (int i = 0; i < static_cast<int>(edges.size()); ++i) {
    nb.as_receiver[edges[i].receiver.value].push_back(i);
    if (edges[i].source.is_sensor()) nb.as_source[edges[i].source.index].push_back(i);
  }
  auto dist = [&](int i) {
    return (L.element(edges[i].source).pose.position - L.sensor(edges[i].receiver).pose.position).norm();
  };
  for (auto* lists : {&nb.as_source, &nb.as_receiver})
    for (auto& v : *lists) {
      std::sort(v.begin(), v.end(), [&](int a, int b) { return dist(a) < dist(b); });
      if (static_cast<int>(v.size()) > k) v.resize(k);
    }
  return nb;
}

// Sign matrix of a pattern (bit b set: entry b reversed) over columns (coils) or rows.
Eigen::MatrixXd sign_matrix(const Measurement& m, unsigned pattern, bool columns) {
  Eigen::MatrixXd s = Eigen::MatrixXd::Ones(m.coupling.rows(), m.coupling.cols());
  for (int b = 0; b < (columns ? s.cols() : s.rows()); ++b)
    if (pattern & (1u << b)) {
      if (columns) s.col(b) *= -1.0;
      else s.row(b) *= -1.0;
    }
  return s;
}

// Median chi2/dof and median distance from the prior of a sensor's pairs under a sign
// pattern of its coils (columns) or axes (rows).
PairFit pattern_fit(const Layout& L, const MeasurementGraph& G, const EntryMask& mask, const std::vector<int>& edges,
                    unsigned pattern, bool columns) {
  std::vector<double> chi2, dist;
  for (int i : edges) {
    const Measurement& m = G.measurement(G.edges()[i]);
    const PairFit f = pair_fit(L, m, mask, sign_matrix(m, pattern, columns));
    chi2.push_back(f.chi2);
    if (f.chi2 >= 0) dist.push_back(f.from_prior);
  }
  return {median(chi2), median(dist)};
}

// Tests one sensor's coils (columns) or axes (rows); appends the diagnoses. Sign
// patterns that differ by a rotation of pi about one coil axis (two coils flipped) fit
// the pairs equally well, each with the partners turned about the sensor: the one whose
// pair positions lie nearest the nominal geometry is the wiring.
void test_sensor(const Layout& L, const MeasurementGraph& C, const EntryMask& mask, const std::vector<int>& edges,
                 bool columns, int sensor, double before, const DiagnosisOptions& o, std::vector<Diagnostic>* out) {
  const Element& e = L.sensors()[sensor];
  const int channels = columns ? e.model.m() : e.model.n();
  PairFit best;
  unsigned best_pattern = 0;
  for (unsigned p = 1; p < (1u << channels); ++p) {
    const PairFit f = pattern_fit(L, C, mask, edges, p, columns);
    if (!(f.chi2 >= 0 && f.chi2 < o.suspect_pair_chi2 && f.chi2 < 0.1 * before)) continue;
    if (best_pattern == 0 || f.from_prior < best.from_prior) {
      best = f;
      best_pattern = p;
    }
  }
  if (best_pattern == 0) return;
  for (int b = 0; b < channels; ++b) {
    if (!(best_pattern & (1u << b))) continue;
    Diagnostic d;
    d.kind = columns ? FaultKind::kCoilPolarity : FaultKind::kAxisPolarity;
    d.sensors = {e.id};
    (columns ? d.coil : d.axis) = b;
    d.statistic = before;
    d.threshold = o.suspect_pair_chi2;
    std::string buf;
    buf = strformat("median pair chi2/dof %.1f over %zu pairs (threshold %.1f), %.2f with %s %d reversed",
                  before, edges.size(), o.suspect_pair_chi2, best.chi2, columns ? "coil" : "axis", b);
    d.evidence = buf;
    out->push_back(d);
  }
}

}  // namespace

ReversedChannels find_reversed_channels(const Layout& L, const MeasurementGraph& C, const EntryMask& mask,
                                        const DiagnosisOptions& o) {
  const Neighbourhood nb = neighbourhoods(L, C, o.pairs_per_sensor);
  ReversedChannels out;
  const int N = L.num_sensors();
  std::vector<double> as_source(N, -1), as_receiver(N, -1);
  parallel_for(static_cast<size_t>(N), 0, [&](size_t s) {  // each sensor its own slots
    if (!nb.as_source[s].empty()) as_source[s] = pattern_fit(L, C, mask, nb.as_source[s], 0, true).chi2;
    if (!nb.as_receiver[s].empty()) as_receiver[s] = pattern_fit(L, C, mask, nb.as_receiver[s], 0, false).chi2;
  });
  int suspects = 0;
  for (int s = 0; s < N; ++s) suspects += (as_source[s] > o.suspect_pair_chi2) + (as_receiver[s] > o.suspect_pair_chi2);
  // Most pairs misfit: a model error of the whole array (calibration), not wiring.
  if (suspects > std::max(2, static_cast<int>(o.systematic_fraction * 2 * N))) return out;
  for (int s = 0; s < N; ++s) {
    if (as_source[s] > o.suspect_pair_chi2) test_sensor(L, C, mask, nb.as_source[s], true, s, as_source[s], o, &out.found);
    if (as_receiver[s] > o.suspect_pair_chi2)
      test_sensor(L, C, mask, nb.as_receiver[s], false, s, as_receiver[s], o, &out.found);
  }
  return out;
}

void undo_reversals(const std::vector<Diagnostic>& reversed, const Layout& L, MeasurementGraph* G) {
  if (reversed.empty()) return;
  std::vector<Measurement> ms = G->measurements();
  for (const Diagnostic& d : reversed) {
    const EmitterRef who = L.ref(d.sensors.at(0));
    const bool coil = d.kind == FaultKind::kCoilPolarity;
    for (Measurement& m : ms) {
      const bool hit = coil ? m.source_ref == who : (who.is_sensor() && m.receiver_ref == who.sensor());
      if (!hit) continue;
      const Eigen::MatrixXd s = sign_matrix(m, 1u << (coil ? d.coil : d.axis), coil);
      m.coupling = m.coupling.cwiseProduct(s);
      if (m.quadrature.size()) m.quadrature = m.quadrature.cwiseProduct(s);
      if (m.covariance.size()) {  // the entries' sign flips: D Sigma D
        const Eigen::VectorXd v = flatten_row_major(s);
        m.covariance = v.asDiagonal() * m.covariance * v.asDiagonal();
      }
    }
  }
  *G = G->with_measurements(std::move(ms), G->mask());
}

}  // namespace opmloc
