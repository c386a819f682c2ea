// opmloc/network/patent_method.h — the patent's localization of a whole array (EP 3343240,
// claims 8–11): the source role rotated through the array; every receiver inside the
// source's emission zone localized in that source's frame (pair estimator); the frames
// expressed in one frame b by weighted rigid fits (Kabsch) over the sensors seen in both,
// chained through overlapping zones from the reference; the estimates of each sensor
// averaged in b (claim 9); finally b mapped to the layout frame (reference sensor's
// nominal pose, fixed sources, or a rigid fit of the constellation to the nominal layout).
//
// Covariance: the pair estimates are independent (each uses its own measurement), but
// the chaining correlates them: the same frame fits and averages carry every error into
// many sensors. With `propagation_draws` > 0 the covariance is the actual propagation of
// the pair covariances through the whole chain (frame b, chaining, refinement, the
// frame of the layout), by Monte-Carlo: the chain re-run on pair estimates drawn from
// their Gaussian, about the estimate. Without it (the joint solver's start), the
// information-weighted combination of the pair covariances, which ignores those
// correlations and is optimistic by construction.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "estimation/loss.h"
#include "estimation/measurement_graph.h"
#include "io/layout.h"
#include "io/poses.h"
#include "io/run_summary.h"
#include "physics/coupling.h"

namespace opmloc {

/// Draws of the covariance propagation when the patent estimate is the result: the
/// standard deviations are then known to about 1 / sqrt(2 x 32) = 12.5 %.
inline constexpr int kPatentPropagationDraws = 32;

struct PatentOptions {
  double zone_radius = 0.20;  ///< m: receivers within this nominal distance of the source
  int zone_hops = 0;          ///< > 0: zone = receivers within k hops (nearest-neighbour graph)
  std::string reference;      ///< frame b's sensor (empty: the best-connected one)
  FieldModel model = FieldModel::kExact;
  Loss loss;                  ///< robust loss of each pair's coupling (pair_estimator.h)
  int refine_passes = 2;      ///< re-fit every frame to the averaged constellation
  int propagation_draws = 0;  ///< > 0: the covariance propagated through the chain (see above)
  std::uint64_t seed = 1;     ///< of the propagation draws
  /// Throws InputError "field: expected ..." for a value outside its meaning.
  void validate() const;
};

struct PatentResult {
  std::vector<PoseEstimate> sensors;  ///< layout.sensors order
  PatentSummary summary;
};

/// The measurements of `graph` (as given, MeasurementGraph::measurement) against `layout`.
PatentResult localize_patent(const Layout& layout, const MeasurementGraph& graph, const PatentOptions& options = {});

/// Emission zones by hops: zone[s][r] is true when sensor r is within k hops of sensor s
/// in the nominal nearest-neighbour graph.
std::vector<std::vector<bool>> hop_zones(const Layout& layout, int hops);

}  // namespace opmloc
