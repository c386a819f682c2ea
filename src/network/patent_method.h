// opmloc/network/patent_method.h — the patent's localization of a whole array (EP 3343240,
// claims 8–11): the source role rotated through the array; every receiver inside the
// source's emission zone localized in that source's frame (pair estimator); the frames
// expressed in one frame b by weighted rigid fits (Kabsch) over the sensors seen in both,
// chained through overlapping zones from the reference; the estimates of each sensor
// averaged in b (claim 9); finally b mapped to the layout frame (reference sensor's
// nominal pose, fixed sources, or a rigid fit of the constellation to the nominal layout).
//
// Covariance of an averaged estimate: the information-weighted combination of its pair
// covariances, rotated into b; correlations between pair estimates through shared
// frames are ignored, so it is optimistic by construction (the joint solver's is not).
#pragma once

#include <string>
#include <vector>

#include "io/couplings_io.h"
#include "io/layout.h"
#include "io/poses_io.h"
#include "physics/coupling.h"

namespace opmloc {

struct PatentOptions {
  double zone_radius = 0.20;  ///< m: receivers within this nominal distance of the source
  int zone_hops = 0;          ///< > 0: zone = receivers within k hops (nearest-neighbour graph)
  std::string reference;      ///< frame b's sensor (empty: the best-connected one)
  FieldModel model = FieldModel::kExact;
  int refine_passes = 2;      ///< re-fit every frame to the averaged constellation
};

struct PatentSummary {
  int pairs_ok = 0, pairs_ambiguous = 0, pairs_underdetermined = 0, pairs_failed = 0;
  int frames_placed = 0, frames_total = 0;
  std::string reference;
  double seconds = 0;
};

struct PatentResult {
  std::vector<PoseEstimate> sensors;  ///< layout.sensors order
  PatentSummary summary;
};

/// `couplings` must be resolved against `layout` (parse_couplings or resolve()).
PatentResult localize_patent(const Layout& layout, const CouplingSet& couplings,
                             const PatentOptions& options = {});

/// Emission zones by hops: zone[s][r] is true when sensor r is within k hops of sensor s
/// in the nominal nearest-neighbour graph.
std::vector<std::vector<bool>> hop_zones(const Layout& layout, int hops);

}  // namespace opmloc
