// opmloc/estimation/closed_loop_terms.h — the closed-loop secondary terms in the joint
// estimate (physics/closed_loop.h has the physics).
//
// With closed-loop sensors a measured coupling depends on every pose (the feedback of
// every other sensor radiates). The joint solver holds those secondary terms at the
// current estimate within a solve, as each edge's additive offset
//   offset = (closed-loop reading - open-loop coupling) at x,
// solves, re-evaluates, and repeats until the offsets stop changing (a fixed point). At
// the fixed point the prediction is the exact closed-loop reading, so noise-free data are
// fitted exactly (tested); the Jacobians keep the open-loop terms only (the feedback terms
// are ~1 % of the couplings, their derivatives change the information by ~1 %).
#pragma once

#include "estimation/measurement_graph.h"
#include "estimation/network_state.h"
#include "io/layout.h"

namespace opmloc {

/// True when any sensor of the layout runs in closed loop.
bool any_closed_loop(const Layout& layout);

/// Sets every edge's offset to the closed-loop secondary term at x; returns the largest
/// change of a whitened offset entry since the previous call (sigma units; without sigmas,
/// in units of 1e-8 of the coupling).
double update_closed_loop_offsets(const Layout& layout, const NetworkState& x, FieldModel model,
                                  MeasurementGraph* graph);

}  // namespace opmloc
