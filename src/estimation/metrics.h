// opmloc/estimation/metrics.h — accuracy figures against a known truth: shape error after
// a rigid alignment (what the CRB in the fit gauge bounds) and normalised estimation
// error squared (NEES) of the reported covariances.
#pragma once

#include <vector>

#include "estimation/gauge.h"
#include "io/layout.h"
#include "io/poses.h"

namespace opmloc {

struct ShapeError {
  int sensors = 0;                   ///< ok sensors compared
  double rms_position = 0;           ///< m, after aligning the estimate to the truth
  double rms_orientation = 0;        ///< rad
  double max_position = 0;           ///< m
  std::vector<double> position;      ///< per ok sensor (m), in estimate order
  std::vector<double> orientation;   ///< per ok sensor (rad)
};

/// Rigidly aligns the ok estimates to the truth (positions, equal weights; ids matched)
/// and measures the remaining error.
ShapeError shape_error(const std::vector<PoseEstimate>& est, const Layout& truth);

/// Mean NEES e^T Sigma^-1 e over ok sensors (6 dof each), with e the error of each
/// estimate against the truth expressed in the estimate's gauge: the truth rigidly fitted
/// to `frame_layout` (the nominal layout) when `fit` is set, else the truth as is.
double mean_nees(const std::vector<PoseEstimate>& est, const Layout& truth,
                 const Layout& frame_layout, bool fit);

}  // namespace opmloc
