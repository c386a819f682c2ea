// opmloc/diagnosis/assignment.h — swapped cables, found as the assignment of the
// estimated sensors to the nominal places.
//
// With the network localized (its shape needs no labels), each estimated sensor i, in
// the layout frame, is assigned a nominal place sigma(i) minimizing the total squared
// distance (the Hungarian algorithm, O(N^3): every permutation at once, not pairs tried
// blindly). Every cycle of sigma whose members all sit farther than min_swap_distance
// from their own place (and nearer their assigned one) is a diagnosis `swapped` of the
// cycle's sensors: the channels labelled A are wired to the sensor at B's place. Its
// statistic is the assignment's gain in total squared distance (m^2).
#pragma once

#include <vector>

#include <Eigen/Core>

#include "diagnosis/options.h"
#include "estimation/measurement_graph.h"
#include "io/coupling_set.h"
#include "io/layout.h"
#include "io/poses.h"

namespace opmloc {

/// Minimum-cost perfect assignment of rows to columns of a square matrix: result[i] is
/// the column of row i.
std::vector<int> min_cost_assignment(const Eigen::MatrixXd& cost);

struct Swaps {
  std::vector<int> place;         ///< per sensor: the layout sensor whose nominal place it occupies
  std::vector<Diagnostic> found;  ///< one per cycle
};

/// `estimates` in the layout frame (layout order); sensors not ok keep their own place.
Swaps find_swaps(const Layout& layout, const std::vector<PoseEstimate>& estimates, const DiagnosisOptions& options);

/// The same assignment before any network estimate, from the pair distances alone (the
/// dipole closed form of every tri-axial pair: |p| needs no hemisphere): label i's
/// measured distances d_ik to its partners k against the nominal distances D_jk from
/// place j, cost(i, j) = sum_k min((d_ik - D_jk)^2, cap^2) with cap = 2 min_swap_distance
/// (a few swapped partners cannot dominate). A cycle is kept when each member's median
/// |d_ik - D_ik| exceeds min_swap_distance and its assigned place halves it. What the
/// robust start needs: the layout the patent method and the joint solve then start from
/// has each label at the place it was found to occupy.
Swaps find_swaps_from_distances(const Layout& layout, const MeasurementGraph& graph, const EntryMask& mask,
                                const DiagnosisOptions& options);

/// The layout with each sensor's nominal pose replaced by that of place[i].
Layout with_places(const Layout& layout, const std::vector<int>& place);

}  // namespace opmloc
