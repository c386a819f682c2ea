#include "estimation/measurement_graph.h"

#include <algorithm>
#include <cmath>
#include <optional>
#include <stdexcept>

namespace opmloc {

namespace {
// The demodulator counted its response uncertainty (c^2 f^4 sigma_curvature^2 per entry)
// in sigma; the joint problem estimates that curvature, so the edge keeps the noise only
// (never below kMinNoiseFraction of the given variance).
void remove_curvature_variance(Measurement* m, const std::vector<double>& prior) {
  constexpr double kMinNoiseFraction = 0.05;
  const int r = m->receiver_ref.value;
  if (r < 0 || r >= static_cast<int>(prior.size()) || prior[r] <= 0 || m->frequency.empty() || m->covariance.size() == 0)
    return;
  const int n = static_cast<int>(m->coupling.rows()), mm = static_cast<int>(m->coupling.cols());
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < mm && j < static_cast<int>(m->frequency.size()); ++j) {
      const double f2 = m->frequency[j] * m->frequency[j];
      const double resp = std::pow(m->coupling(i, j) * f2 * prior[r], 2);
      double& v = m->covariance(i * mm + j, i * mm + j);
      v = std::max(v - resp, kMinNoiseFraction * v);
    }
}

// The measurement with its ids resolved against the layout (InputError for a receiver that
// is not a sensor; an unknown id throws from Layout::ref).
Measurement resolved(const Layout& layout, Measurement m) {
  if (m.resolved()) return m;
  m.source_ref = layout.ref(m.source);
  const EmitterRef r = layout.ref(m.receiver);
  if (!r.is_sensor()) throw InputError("couplings: receiver \"" + m.receiver + "\" is not a sensor");
  m.receiver_ref = r.sensor();
  return m;
}

// One edge from a resolved measurement.
Edge edge_from_resolved(const Measurement& m, const EntryMask& mask) {
  Edge e;
  e.source = m.source_ref;
  e.receiver = m.receiver_ref;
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
}  // namespace

Edge MeasurementGraph::make_edge(const Layout& layout, const Measurement& m, const EntryMask& mask) {
  return m.resolved() ? edge_from_resolved(m, mask) : edge_from_resolved(resolved(layout, m), mask);
}

namespace {

// Median over the measurements with a covariance of their RMS sigma (T; 0: none).
double median_sigma(const CouplingSet& set) {
  std::vector<double> r;
  for (const auto& m : set.measurements) {
    if (m.covariance.size() == 0) continue;
    const double v = m.covariance.diagonal().mean();
    if (v > 0 && std::isfinite(v)) r.push_back(std::sqrt(v));
  }
  if (r.empty()) return 0;
  std::nth_element(r.begin(), r.begin() + r.size() / 2, r.end());
  return r[r.size() / 2];
}

}  // namespace

MeasurementGraph MeasurementGraph::build(const Layout& layout, const CouplingSet& set,
                                         const EntryMask& mask, const std::vector<bool>& keep) {
  MeasurementGraph g;
  auto ms = std::make_shared<std::vector<Measurement>>();
  ms->reserve(set.measurements.size());
  for (const Measurement& m : set.measurements) ms->push_back(resolved(layout, m));
  g.measurements_ = std::move(ms);
  g.mask_ = mask;
  // Measurements without sigma: unit weights scaled to a small fraction of the couplings'
  // RMS, so that the solvers' tolerances see residuals of order one (the covariance is
  // rescaled by chi^2 / dof anyway; kUnitWeightFraction sets no result).
  constexpr double kUnitWeightFraction = 1e-4;
  double ss = 0;
  long cnt = 0;
  for (const auto& m : set.measurements)
    if (m.covariance.size() == 0) {
      ss += m.coupling.squaredNorm();
      cnt += m.coupling.size();
    }
  const double unit_sigma = cnt > 0 ? std::max(1e-300, kUnitWeightFraction * std::sqrt(ss / cnt)) : 1.0;
  // Some with sigma, some without: those without get the median sigma of the others (the
  // sensors' noise floor, the same in T for near and far pairs of an acquisition), not a
  // weight of another scale that would make them outliers or drown the rest.
  const double typical = median_sigma(set);
  g.unit_sigma_ = typical > 0 ? typical : unit_sigma;
  // The curvature std the demodulator put into the couplings' variances, and the prior
  // of each receiver's curvature: that std, or the bound of a low-pass not detected.
  g.included_.assign(layout.num_sensors(), 0.0);
  g.curvature_prior_.assign(layout.num_sensors(), 0.0);
  const auto positive = [](double v) { return std::isfinite(v) && v > 0 ? v : 0.0; };
  for (const auto& [id, est] : set.receivers) {
    const auto r = layout.find(id);
    if (!r || !r->is_sensor()) continue;
    g.included_[r->index] = positive(est.gain_curvature_std);
    g.curvature_prior_[r->index] = std::max(g.included_[r->index], positive(est.gain_curvature_bound));
  }
  g.edges_.reserve(set.measurements.size());
  for (size_t k = 0; k < set.measurements.size(); ++k) {
    if (!keep.empty() && !keep[k]) continue;
    Edge e = g.edge_of(k, mask);
    if (e.residuals() == 0) continue;  // every entry masked
    g.add(std::move(e));
  }
  return g;
}

Edge MeasurementGraph::edge_of(size_t k, const EntryMask& mask) const {
  const Measurement& given = (*measurements_)[k];
  Measurement m = given;
  const bool unit = m.covariance.size() == 0;
  if (unit) m.covariance = Eigen::MatrixXd::Identity(m.coupling.size(), m.coupling.size()) * (unit_sigma_ * unit_sigma_);
  remove_curvature_variance(&m, included_);
  Edge e = edge_from_resolved(m, mask);
  e.measurement = static_cast<int>(k);
  e.unit_weight = unit;
  for (int j = 0; j < e.m && j < static_cast<int>(given.frequency.size()); ++j)
    if (given.frequency[j] > 0) e.frequency[j] = given.frequency[j];
  return e;
}

MeasurementGraph MeasurementGraph::empty_like() const {
  MeasurementGraph g;
  g.curvature_prior_ = curvature_prior_;
  g.measurements_ = measurements_;
  g.mask_ = mask_;
  g.unit_sigma_ = unit_sigma_;
  g.included_ = included_;
  return g;
}

MeasurementGraph MeasurementGraph::masked(const EntryMask& mask) const {
  if (!measurements_) throw std::logic_error("MeasurementGraph::masked: a graph not built from measurements");
  return with_measurements(*measurements_, mask);
}

MeasurementGraph MeasurementGraph::with_measurements(std::vector<Measurement> ms, const EntryMask& mask) const {
  if (!measurements_ || ms.size() != measurements_->size())
    throw std::logic_error("MeasurementGraph::with_measurements: not the graph's measurement count");
  MeasurementGraph g = empty_like();
  g.measurements_ = std::make_shared<const std::vector<Measurement>>(std::move(ms));
  g.mask_ = mask;
  g.edges_.reserve(edges_.size());
  for (const Edge& old : edges_) {
    if (old.measurement < 0) continue;
    Edge e = g.edge_of(static_cast<size_t>(old.measurement), mask);
    if (e.residuals() == 0) continue;  // every entry masked
    g.add(std::move(e));
  }
  return g;
}

MeasurementGraph MeasurementGraph::subset(const std::vector<bool>& keep) const {
  MeasurementGraph g = empty_like();
  g.edges_.reserve(edges_.size());
  for (const Edge& e : edges_) {
    const bool known = e.measurement >= 0 && e.measurement < static_cast<int>(keep.size());
    if (known && !keep[e.measurement]) continue;
    g.add(e);
  }
  return g;
}

// The graph's unit weights and frequencies follow the edges it holds.
void MeasurementGraph::add(Edge e) {
  unit_weights_ = unit_weights_ || e.unit_weight || e.noise.unit_weights();
  for (int j = 0; j < e.m; ++j)
    if (e.frequency[j] > 0) frequency_index(e.frequency[j]);
  edges_.push_back(std::move(e));
}

void MeasurementGraph::set_unit_weights(bool u) { unit_weights_ = u; }

int MeasurementGraph::frequency_index(double f) {
  for (size_t k = 0; k < frequencies_.size(); ++k)
    if (std::abs(frequencies_[k] - f) <= 1e-9 * f) return static_cast<int>(k);
  frequencies_.push_back(f);
  return static_cast<int>(frequencies_.size()) - 1;
}

int residual_rows(const std::vector<const Edge*>& edges) {
  int r = 0;
  for (const Edge* e : edges) r += e->residuals();
  return r;
}

int MeasurementGraph::total_residuals() const {
  int r = 0;
  for (const auto& e : edges_) r += e.residuals();
  return r;
}

}  // namespace opmloc
