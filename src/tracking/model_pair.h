// opmloc/tracking/model_pair.h — two motion models for one tracked sensor, mixed as an
// interacting multiple-model (IMM) filter (Blom & Bar-Shalom 1988).
//
// A helmet is either moving (the head nods: accelerations of cm/s^2) or at rest (only its
// flex, sub-millimetre): one constant-velocity filter cannot be both responsive and
// precise. Two filters of the same state run side by side — "moving" (the tracker's
// process noise) and "still" (that noise scaled by `still_scale`) — and every window:
//   1. interaction: each filter restarts from the mixture of both, weighted by the
//      probability that the model switched (mean dwell times `dwell_moving`, `dwell_still`);
//      the still model brings only its poses into the moving one, and is itself at rest
//      (velocity zero, known);
//   2. both predict and fuse every measurement;
//   3. the model probabilities are updated by the window's measurement likelihoods
//      (the innovations' Gaussian densities).
// The estimate is the probability-weighted mixture, with the spread between the models
// in its covariance.
#pragma once

#include <vector>

#include "tracking/pose_ekf.h"

namespace opmloc {

struct ModelPairOptions {
  double still_scale = 1e-5;  ///< process noise of "still" / that of "moving"
  double dwell_moving = 20.0;  ///< s, mean time before a moving helmet comes to rest
  double dwell_still = 2.0;    ///< s, mean time before a helmet at rest moves
  /// Throws InputError "field: expected ..." for a value outside its meaning.
  void validate() const;
};

class ModelPair {
 public:
  ModelPair(const Layout& layout, std::vector<SensorIndex> sensors, const std::vector<Pose>& initial,
            const EkfOptions& moving, const ModelPairOptions& options);

  void set_prior(SensorIndex sensor, const Mat6d& covariance);
  /// Interaction, then both filters predict.
  void predict(double dt);
  /// Both filters fuse the measurement; the log is the mixture's (NIS of the likelier model).
  UpdateLog update(const Edge& edge, const std::vector<Pose>& poses);
  /// Model probabilities from this window's likelihoods.
  void end_window();

  Pose pose(SensorIndex sensor) const;
  Mat6d covariance(SensorIndex sensor) const;
  double still_probability() const { return p_still_; }

 private:
  void mixed(const PoseEkf::State& x_other, const Eigen::MatrixXd& P_other, double w_other, PoseEkf* f) const;

  PoseEkf moving_, still_;
  ModelPairOptions opt_;
  double p_still_ = 0.5;
  double prior_still_ = 0.5;  // after the interaction, before this window's measurements
  double ll_moving_ = 0, ll_still_ = 0;
};

}  // namespace opmloc
