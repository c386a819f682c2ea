// opmloc/diagnosis/dead_channels.h — dead measure axes and undriven coils, before any
// geometry.
//
// A channel (a sensor's measure axis k, or an emitter's coil j) is tested on all the
// couplings it takes part in: its whitened energy T = sum (c / sigma)^2 over those
// entries is chi^2(dof) if it carries noise only. It is declared dead when
// T < chi2_quantile(1 - false_alarm, dof) — a live channel's T is its signal energy,
// far beyond — provided the nominal layout predicts at least min_expected_snr2 x dof
// of signal energy there (a channel that should be silent proves nothing). Without
// sigma (unit weights) the test is relative: dead when T < 1e-4 x expected.
#pragma once

#include <vector>

#include "diagnosis/options.h"
#include "estimation/measurement_graph.h"
#include "io/layout.h"
#include "io/poses.h"

namespace opmloc {

struct DeadChannels {
  EntryMask mask;                  ///< the dead axes and coils, for MeasurementGraph::masked
  std::vector<Diagnostic> found;   ///< one per dead channel
};

/// The measurements of `graph` (as given) against `layout`'s nominal geometry.
DeadChannels find_dead_channels(const Layout& layout, const MeasurementGraph& graph, const DiagnosisOptions& options);

}  // namespace opmloc
