// opmloc/estimation/measurement_graph.h — the measurements of one acquisition as the
// estimators see them, built once from a CouplingSet: every edge names its ends by
// resolved index (an emitter and a receiving sensor), carries the measured entries and
// a precomputed noise model (square-root information, possibly with masked entries), and
// an additive offset of the prediction (the closed-loop secondary terms, zero otherwise).
#pragma once

#include <array>
#include <memory>
#include <vector>

#include "estimation/noise_model.h"
#include "io/coupling_set.h"
#include "io/layout.h"

namespace opmloc {

struct Edge {
  EmitterRef source;
  SensorIndex receiver;
  int n = 0, m = 0;       ///< receiver axes (rows), source coils (columns)
  SmallVector measured;   ///< n m entries, row-major (T)
  SmallVector offset;     ///< n m entries added to the prediction (T); zero by default
  NoiseModel noise;
  int measurement = -1;   ///< index in the CouplingSet it came from
  bool unit_weight = false;  ///< the measurement carried no covariance (MeasurementGraph::unit_weights)
  /// Per coil: its drive frequency (Hz; 0: unknown), for the chain's response.
  std::array<double, 3> frequency{0.0, 0.0, 0.0};
  int entries() const { return n * m; }
  int residuals() const { return noise.residuals(); }
};

/// Entries left out of every edge: dead measure axes (per sensor) and undriven coils
/// (per emitter). Empty vectors: nothing left out.
struct EntryMask {
  std::vector<std::vector<bool>> dead_axis;  ///< [sensor][axis]
  std::vector<std::vector<bool>> dead_coil;  ///< [sensor][coil] (sensors as emitters)
  bool axis_dead(SensorIndex s, int a) const {
    return s.value < static_cast<int>(dead_axis.size()) && a < static_cast<int>(dead_axis[s.value].size()) &&
           dead_axis[s.value][a];
  }
  bool coil_dead(EmitterRef e, int c) const {
    return e.is_sensor() && e.index < static_cast<int>(dead_coil.size()) &&
           c < static_cast<int>(dead_coil[e.index].size()) && dead_coil[e.index][c];
  }
};

/// The whitened residuals of these edges, in all.
int residual_rows(const std::vector<const Edge*>& edges);

/// The graph is the one input of every estimator and test after the couplings are read:
/// the diagnosis (diagnosis/*.h), the patent method, the joint solver, the fault loop and
/// the filter. Besides its edges it holds the measurements they came from, as given
/// (`measurement(edge)`: ids resolved, the covariance before the graph's unit weights and
/// curvature share), which the diagnosis and the patent method read; repairs make a new
/// graph (`masked`, `with_measurements`) whose edges are built by the same rules.
class MeasurementGraph {
 public:
  /// Resolves ids (measurements not yet resolved are resolved through the layout; an
  /// unknown id throws InputError) and builds every edge's noise model. `keep[k]` false
  /// leaves measurement k out.
  static MeasurementGraph build(const Layout& layout, const CouplingSet& couplings,
                                const EntryMask& mask = {}, const std::vector<bool>& keep = {});
  /// The edges of the measurements `keep` names (indexed like the CouplingSet the graph
  /// was built from; an edge without a measurement index is kept): the same graph as
  /// build() with that `keep`, without building any edge again.
  MeasurementGraph subset(const std::vector<bool>& keep) const;
  /// One edge from one resolved measurement.
  static Edge make_edge(const Layout& layout, const Measurement& m, const EntryMask& mask = {});

  /// The measurement edge `e` came from, as given (e.measurement >= 0: a built edge).
  const Measurement& measurement(const Edge& e) const { return (*measurements_)[e.measurement]; }
  /// The measurements of the CouplingSet the graph was built from (resolved; also those
  /// no edge holds), in its order.
  const std::vector<Measurement>& measurements() const { return *measurements_; }
  int measurement_count() const { return measurements_ ? static_cast<int>(measurements_->size()) : 0; }
  /// The entries left out of every edge.
  const EntryMask& mask() const { return mask_; }
  /// The same graph with `mask`'s entries left out (instead of its own mask): every edge's
  /// noise built again; an edge left with no entry is dropped.
  MeasurementGraph masked(const EntryMask& mask) const;
  /// The measurements replaced (same count and order: e.g. reversed channels negated
  /// back, or restricted to their live entries), each edge the graph holds built again
  /// from its new measurement with `mask` (an edge left with no entry is dropped).
  MeasurementGraph with_measurements(std::vector<Measurement> measurements, const EntryMask& mask) const;

  const std::vector<Edge>& edges() const { return edges_; }
  std::vector<Edge>& mutable_edges() { return edges_; }
  int size() const { return static_cast<int>(edges_.size()); }
  bool empty() const { return edges_.empty(); }
  /// True when some measurement carried no covariance: their weights are equal (scaled
  /// to the couplings' size) and the covariance is rescaled by chi^2 / dof.
  bool unit_weights() const { return unit_weights_; }
  int total_residuals() const;
  void add(Edge e);
  void set_unit_weights(bool u);
  /// The distinct drive frequencies (Hz) the edges' coils were demodulated at (of the edges
  /// the graph holds; only whether there are any decides the chain curvature block).
  const std::vector<double>& frequencies() const { return frequencies_; }
  /// Per sensor: the prior std (Hz^-2) of its gain curvature from the demodulator's
  /// response fit (couplings "receivers.<id>.gain_curvature_std", or where no low-pass was
  /// detected "gain_curvature_bound"; 0: none). The edges' noise excludes the part the
  /// couplings' variances hold (gain_curvature_std): the joint problem estimates it instead.
  const std::vector<double>& receiver_curvature_prior() const { return curvature_prior_; }
  int frequency_index(double f);  ///< adds it when new

 private:
  /// The edge of measurement k under mask (unit weights and curvature share as at build).
  Edge edge_of(size_t k, const EntryMask& mask) const;
  /// A graph of the same measurements and build rules, without edges.
  MeasurementGraph empty_like() const;

  std::vector<Edge> edges_;
  std::vector<double> frequencies_;
  std::vector<double> curvature_prior_;
  bool unit_weights_ = false;
  std::shared_ptr<const std::vector<Measurement>> measurements_;
  EntryMask mask_;
  double unit_sigma_ = 1.0;         // T: the sigma of a measurement given without one
  std::vector<double> included_;    // per sensor: the curvature std counted in the variances
};

}  // namespace opmloc
