// opmloc/network/faults.h — the joint localization with its faults found and repaired
// (the tests are in diagnosis/*.h; this is their order and what each repair does):
//
//   1. dead axes and undriven coils: masked (left out of every coupling);
//   2. reversed coils and axes: their couplings' columns / rows negated back;
//   3. swapped cables, from the pair distances: the start layout has each label at the
//      place it occupies (each channel is then reported where its sensor really is);
//   4. the patent method's start on the reduced data, then the joint solve;
//   5. moved sensors, one at a time, largest first. A candidate that does not stand out
//      against the others as they are (the joint solve, and a calibration, spread a move
//      over its neighbours, which split too) is asked again with its couplings left out
//      of the solve; a split one coupling carries (solved without it, no split) is that
//      coupling's outlier instead. A moved sensor keeps the larger side of its split
//      when that side fits one pose (reported there, status "moved"); else all its
//      couplings are left out (reported at its pose before exclusion);
//   6. outlier couplings: left out, re-solved once (with a robust loss, estimation/loss.h:
//      named and kept, the loss down-weights them);
//   7. swaps the distances missed, from the estimated positions: the output frame
//      refitted with the assignment.
// With repair off, the same diagnostics are reported, and the estimate is the joint
// solve of the raw data.
#pragma once

#include <vector>

#include "diagnosis/options.h"
#include "estimation/joint_solver.h"
#include "estimation/measurement_graph.h"
#include "io/layout.h"
#include "io/poses.h"
#include "network/patent_method.h"

namespace opmloc {

/// What steps 1–3 found, and the data with them undone.
struct ChannelRepair {
  MeasurementGraph graph;  ///< reversals undone, dead channels masked (graph.mask())
  EntryMask mask;          ///< dead channels
  std::vector<int> place;  ///< per sensor: the nominal place it occupies
  Layout start;            ///< the layout with each sensor at that place
  std::vector<Diagnostic> diagnostics;
};
/// From the graph of the couplings as read (MeasurementGraph::build(layout, couplings)).
ChannelRepair repair_channels(const Layout& layout, const MeasurementGraph& graph, const DiagnosisOptions& options);

/// The patent method on the repaired data (dead channels removed).
PatentResult patent_start(const ChannelRepair& repair, const PatentOptions& options);

/// Steps 4–7 from a start (`options` built on repair.start): the joint result (output
/// frame, statuses of moved and dead sensors set) and the diagnostics appended. Every
/// solve and test of the loop runs on subsets of repair.graph.
JointResult solve_with_diagnosis(const Layout& layout, const ChannelRepair& repair, JointOptions options,
                                 const DiagnosisOptions& dopt, std::vector<Diagnostic>* diagnostics);

}  // namespace opmloc
