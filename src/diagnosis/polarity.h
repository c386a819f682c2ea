// opmloc/diagnosis/polarity.h — coils and measure axes wired with reversed polarity.
//
// A reversed coil negates one column of every coupling its source emits: no pose of any
// receiver explains that (the dipole field tensor is even in position, and a rotation
// cannot flip one column), so every pair fit from that source is poor. Each sensor's
// nearest pairs (pairs_per_sensor) are fitted alone (estimation/pair_estimator.h); a
// source (receiver) whose median pair chi^2/dof exceeds suspect_pair_chi2 is refitted
// under every sign pattern of its coils (axes). The pattern that brings the median back
// below the threshold, and at least ten times lower, is the diagnosis; its statistic is
// the median chi^2/dof before, its threshold the one above. Dead channels are left out
// of the fits (the mask).
#pragma once

#include <vector>

#include "diagnosis/options.h"
#include "estimation/measurement_graph.h"
#include "io/layout.h"
#include "io/poses.h"

namespace opmloc {

struct ReversedChannels {
  std::vector<Diagnostic> found;  ///< coil_polarity (sensors[0], coil) or axis_polarity (axis)
};

/// The measurements of `graph` (as given) against `layout`'s nominal geometry.
ReversedChannels find_reversed_channels(const Layout& layout, const MeasurementGraph& graph, const EntryMask& mask,
                                        const DiagnosisOptions& options);

/// Negates, in every measurement of the graph, the columns of the reversed coils and the
/// rows of the reversed axes (the data as if wired right), and builds its edges again
/// (with its mask).
void undo_reversals(const std::vector<Diagnostic>& reversed, const Layout& layout, MeasurementGraph* graph);

}  // namespace opmloc
