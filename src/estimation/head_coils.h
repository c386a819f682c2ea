// opmloc/estimation/head_coils.h — coils on the head: their starting point for the joint
// estimate, and the head frame they define.
//
// Start: for one head coil, with the sensors at given poses, the field it makes at sensor
// i is linear in its moment vector m for a point dipole at p: c_i = A_i^T D(r_i - p) m.
// For every p of a grid around the layout's guess the moment is the weighted least
// squares solution and the residual is its cost; the best p of a coarse grid (kCoarseStep
// over +-kSearchRadius) is refined on a fine grid, then the joint solver refines with the
// exact loop field. The axis is the moment's direction, its sign fixed by the coil's
// nominal moment (the couplings carry the sign).
//
// Head frame: physics/head_frame.h.
#pragma once

#include <optional>
#include <vector>

#include "estimation/measurement_graph.h"
#include "estimation/network_state.h"
#include "io/layout.h"
#include "io/poses.h"
#include "physics/head_frame.h"

namespace opmloc {

inline constexpr double kHeadCoilSearchRadius = 0.04;  // m around the guess
inline constexpr double kHeadCoilCoarseStep = 0.004;   // m
inline constexpr double kHeadCoilFineStep = 0.0005;    // m
inline constexpr double kHeadCoilModelError = 0.1;     // relative error of the start's model

/// Grid-search starts of every measured head coil (unmeasured ones keep their guess),
/// with the sensors at `sensor_poses` (layout order, the layout frame).
std::vector<HeadCoilState> initial_head_coils(const Layout& layout, const MeasurementGraph& graph,
                                              const std::vector<Pose>& sensor_poses);

/// The device (output frame) -> Neuromag head transform from nasion, LPA and RPA head
/// coils; nullopt when one of them is missing or not ok, or they are degenerate.
std::optional<SE3> device_to_head(const std::vector<HeadCoilEstimate>& coils);


}  // namespace opmloc
