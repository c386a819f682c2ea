// opmloc/diagnosis/reduce.h — a layout and a graph without their dead channels: the
// dead axes and coils of an EntryMask removed from the sensor models and from every
// coupling (rows, columns and the covariance's entries), for the estimators that take
// whole matrices (the pair estimator, the patent method). The joint solver takes the
// mask itself (MeasurementGraph::masked).
#pragma once

#include <vector>

#include "estimation/measurement_graph.h"
#include "io/coupling_set.h"
#include "io/layout.h"

namespace opmloc {

/// The live rows (receiver axes) and columns (source coils) of a measurement.
struct LiveEntries {
  std::vector<int> rows, cols;
};
LiveEntries live_entries(const Layout& layout, const Measurement& m, const EntryMask& mask);

/// The coupling, covariance (if any) and quadrature restricted to `live`.
Measurement restrict_measurement(const Measurement& m, const LiveEntries& live);

/// Sensors keep only their live axes (and gains) and coils; the graph's measurements only
/// their live entries (edges left with none are dropped), unmasked: the graph of
/// reduced_layout(layout, mask).
Layout reduced_layout(const Layout& layout, const EntryMask& mask);
MeasurementGraph reduced_graph(const Layout& layout, const MeasurementGraph& graph, const EntryMask& mask);

}  // namespace opmloc
