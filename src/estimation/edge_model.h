// opmloc/estimation/edge_model.h — the measurement function of one edge at a state: the
// whitened residual r = W (h(x) + offset - c) and its whitened Jacobians with respect to
// the blocks it touches, in tangent coordinates at the state:
//   source geometry: a sensor pose (dp, dth: 6), a head coil (dp, axis tilt in
//                    tangent_basis(axis): 5), nothing for a fixed source;
//   receiver pose (6);
//   source / receiver calibration: the sensor's CalibrationLayout vector (only the coil,
//                    resp. axis, components are non-zero); a head coil's moment error (1).
// The one evaluation every estimator shares: the joint solver (through its Ceres cost),
// the Fisher information and the bound, the Kalman filter and the diagnostics.
#pragma once

#include "estimation/measurement_graph.h"
#include "estimation/network_state.h"
#include "physics/coupling.h"

namespace opmloc {

using BlockJacobian = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, 9, 18>;

struct EdgeLinearization {
  SmallVector residual;   ///< whitened, edge.residuals()
  SmallVector predicted;  ///< h(x) + offset, entries (T)
  BlockJacobian J_src_geom, J_rcv_pose, J_src_calib, J_rcv_calib;
  BlockJacobian J_chain;  ///< residuals x 1: d/d(chain curvature)
  BlockJacobian J_rcv_curvature;  ///< residuals x 1: d/d(receiver's gain curvature)
  int src_geom_size = 0;  ///< 6 (sensor), 5 (head coil) or 0 (fixed source)
};

/// out = W D for a whitener W (residuals x entries), each row of W summed over its
/// non-zero span only: W is lower triangular (block diagonal for independent axes), the
/// terms left out exact zeros, so every sum is the full product's, term by term in the
/// same order (the Jacobians are bitwise those of W.lazyProduct(D)) for ~1/3 of the work.
template <class Rhs>
void whitened_product(const SmallMatrix& W, const Rhs& D, BlockJacobian* out);

/// kPoses: geometry only; kAll: also calibration (and the chain gains).
enum class EdgeJacobians { kNone, kPoses, kAll };

/// The current values of one edge's two ends.
struct EdgeEnds {
  Pose src, rcv;
  EmitterCoils coils;
  ReceiverAxes axes;
  const double* src_calib = nullptr;  ///< a sensor source's CalibrationLayout vector (null: zero)
  const double* rcv_calib = nullptr;  ///< the receiver's (null: zero)
  std::array<double, 3> chain{1.0, 1.0, 1.0};  ///< 1 + c f_j^2 of the chain, per coil (in coils.scale)
  std::array<double, 3> rcv_chain{1.0, 1.0, 1.0};  ///< 1 + c_r f_j^2 of the receiver, per coil (in coils.scale)
};
/// Folds the chain's and the receiver's gain curvatures at the edge's frequencies (null:
/// none) into the ends.
void apply_chain(const Edge& edge, const double* curvature, const double* rcv_curvature, EdgeEnds* ends);
EdgeEnds edge_ends(const Layout& layout, const NetworkState& x, const Edge& edge);

void linearize_edge(const Layout& layout, const Edge& edge, const EdgeEnds& ends, FieldModel model,
                    EdgeJacobians which, EdgeLinearization* out);
void linearize_edge(const Layout& layout, const NetworkState& x, const Edge& edge, FieldModel model,
                    EdgeJacobians which, EdgeLinearization* out);

/// Unwhitened prediction h(x) (entries, row-major; no offset).
SmallVector predict_edge(const Layout& layout, const NetworkState& x, const Edge& edge, FieldModel model);

}  // namespace opmloc
