// opmloc/estimation/gauge.h — the one owner of frames and gauges.
//
// Couplings between sensors are invariant under a global rigid motion, so the poses are
// determined up to one (INTERFACES.md, "Frame"):
//  - kFitToNominal (default): during the solve one sensor is held (the anchor: the
//    best-connected sensor, emitters first on ties); the result is then rigidly fitted
//    (positions, equal weights) to the nominal layout, and the covariance is projected
//    the way the linearised fit maps errors: Sigma = P S P^T, P = I - G (G^T W G)^-1 G^T W
//    with G the rigid-motion basis of every pose-like block and W the position selector
//    (also the covariance of the *shape* error after a rigid alignment to the truth).
//  - kReference: one sensor's layout pose is taken as exact (held, zero covariance).
//  - kFixedSources: the layout's fixed sources, when measured, anchor the frame; no fit.
// Every rigid fit of estimates to a layout (the gauge, the metrics, the report, the
// tracker) goes through fit_to_layout / fit_rigid here.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "estimation/measurement_graph.h"
#include "io/layout.h"
#include "io/poses.h"
#include "physics/se3.h"

namespace opmloc {

enum class GaugeKind { kFitToNominal, kReference, kFixedSources };

struct Gauge {
  GaugeKind kind = GaugeKind::kFitToNominal;
  SensorIndex held;  ///< the sensor held during the solve (kReference: the reference)
  std::string describe(const Layout& layout) const;
};

/// The anchor rule: the best-connected sensor (edges in either direction, emitters first
/// on ties: for a single pair the frame is then the source's, the frame its coupling is
/// measured in). Invalid when there is no edge between sensors.
SensorIndex anchor_sensor(const Layout& layout, const MeasurementGraph& graph);

/// Fixed sources when any is measured (unless a reference is given), else the rigid fit
/// to the nominal layout; `reference` selects kReference.
Gauge choose_gauge(const Layout& layout, const MeasurementGraph& graph,
                   std::optional<SensorIndex> reference);

/// Sensors connected to the gauge through edges between sensors (either direction) or
/// reached from a fixed source; the others cannot be placed. Head coils do not connect.
std::vector<bool> reachable_sensors(const Layout& layout, const MeasurementGraph& graph,
                                    const Gauge& gauge);

/// argmin_{R,t} sum_k w_k |R from_k + t - to_k|^2 (Kabsch with a det = +1 guard).
/// Identity when no weight is positive. With collinear points (two, say) the roll about
/// their line is not determined: the SVD's choice, which still maps the line onto its
/// image; callers that need a determined frame check for >= 3 non-collinear points.
SE3 fit_rigid(const std::vector<Vec3d>& from, const std::vector<Vec3d>& to,
              const std::vector<double>& weights = {});

/// The rigid transform taking the ok estimates' positions onto the same ids' positions
/// in `target` (equal weights). `place[k]`, when given, names the target sensor of
/// estimate k instead (a repaired permutation). Identity with fewer than 3 pairs.
SE3 fit_to_layout(const std::vector<PoseEstimate>& est, const Layout& target,
                  const std::vector<int>* place = nullptr);

/// Applies T to every ok estimate (pose, covariance and calibration vectors).
void transform_estimates(const SE3& T, std::vector<PoseEstimate>* est);

/// Weighted chordal mean of rotations: the rotation nearest to sum_k w_k R_k.
Mat3d average_rotations(const std::vector<Mat3d>& Rs, const std::vector<double>& weights);

}  // namespace opmloc
