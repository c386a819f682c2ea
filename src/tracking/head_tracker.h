// opmloc/tracking/head_tracker.h — the head coils through a recording, window by window:
// what cHPI gives SQUID MEG, here with the sensors where the tracker holds them.
//
// In every window each head coil that emitted is fitted alone (5 unknowns: position,
// axis; Gauss–Newton with the exact loop field, sensors fixed at the filter's poses),
// from its previous estimate, or the first time from the grid search of
// estimation/head_coils.h. Its position std is that fit's (the sensors' own uncertainty
// is not propagated). With nasion, LPA and RPA coils known, each window gives one head
// position: the device -> head transform (estimation/head_coils.h), the goodness of fit
// (1 - residual / signal energy of those coils' couplings, MNE's g-value) and the RMS
// position std as the error.
#pragma once

#include <vector>

#include "estimation/measurement_graph.h"
#include "estimation/network_state.h"
#include "io/head_pos_io.h"
#include "io/layout.h"

namespace opmloc {

struct HeadCoilFit {
  HeadCoilState state;
  Mat3d position_covariance = Mat3d::Zero();  ///< m^2
  double goodness = 0;  ///< 1 - residual energy / signal energy
  bool ok = false;      ///< converged with a well-conditioned position
};

/// Fits head coil `h` to `edges` (all from it) with the sensors at x.pose, from x.head[h].
HeadCoilFit fit_head_coil(const Layout& layout, const NetworkState& x, HeadCoilIndex h,
                          const std::vector<const Edge*>& edges);

class HeadTracker {
 public:
  explicit HeadTracker(const Layout& layout);
  /// Whether the layout has head coils to track.
  bool active() const { return !state_.head.empty(); }
  /// Fits the coils measured in `edges` (other edges ignored) with the sensors at
  /// `sensor_poses` (the tracker's frame) and records the window at time t.
  void update(double t, const std::vector<Edge>& edges, const std::vector<Pose>& sensor_poses);
  /// One head position per recorded window once nasion, LPA and RPA have been fitted;
  /// `to_output[k]` maps window k's tracker frame into the output frame (empty: identity).
  std::vector<HeadPositionRow> positions(const std::vector<SE3>& to_output) const;

 private:
  struct Snapshot {
    double time = 0;
    std::vector<Vec3d> position;
    std::vector<double> variance, goodness;
    std::vector<bool> known;
  };
  const Layout& L_;
  NetworkState state_;
  std::vector<bool> known_;
  std::vector<double> variance_, goodness_;
  std::vector<Snapshot> history_;
  int nas_ = -1, lpa_ = -1, rpa_ = -1;
};

}  // namespace opmloc
