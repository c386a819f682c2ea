// opmloc/tracking/motion_models.h — three motion models for one tracked sensor, mixed as
// an interacting multiple-model (IMM) filter (Blom & Bar-Shalom 1988).
//
// A helmet is moving (the head nods: accelerations of cm/s^2), drifting (a head that
// sinks or turns slowly: a steady velocity of ~1 mm/s that changes over seconds) or at
// rest (only its flex, sub-millimetre). One constant-velocity filter cannot be all three:
// responsive enough for the nod, it is too loose at rest; and a filter held at rest lags
// a drift by more than it believes (its reported std shrinks while the error grows: 3 x
// overconfident on a 1 mm/s drift). Three filters of the same state run side by side:
//   moving:  constant velocity, the tracker's process noise;
//   steady:  constant velocity, that noise scaled by `steady_scale` (the velocity persists);
//   still:   at rest (velocity zero, known), that noise scaled by `still_scale`.
// Every window:
//   1. interaction: each filter restarts from the mixture of all three, weighted by the
//      probability that the model switched (mean dwell times; a model left goes to each
//      other one with equal probability); the still model brings only its poses into the
//      others (its velocity, zero by construction, says nothing about theirs), and is
//      itself at rest again after its mixture;
//   2. every filter predicts and fuses every measurement;
//   3. the model probabilities are updated by the window's measurement likelihoods
//      (the innovations' Gaussian densities).
// The estimate is the probability-weighted mixture, with the spread between the models
// in its covariance.
#pragma once

#include <array>
#include <vector>

#include "tracking/pose_ekf.h"

namespace opmloc {

struct MotionModelsOptions {
  double steady_scale = 1e-3;  ///< process noise of "steady" / that of "moving"
  double still_scale = 1e-5;   ///< process noise of "still" / that of "moving"
  double dwell_moving = 20.0;  ///< s, mean time before a moving helmet changes model
  double dwell_steady = 20.0;  ///< s, mean time before a drifting helmet changes model
  double dwell_still = 2.0;    ///< s, mean time before a helmet at rest moves
  /// Throws InputError "field: expected ..." for a value outside its meaning.
  void validate() const;
};

class MotionModels {
 public:
  enum Model { kMoving = 0, kSteady = 1, kStill = 2 };
  static constexpr int kModels = 3;

  MotionModels(const Layout& layout, std::vector<SensorIndex> sensors, const std::vector<Pose>& initial,
               const EkfOptions& moving, const MotionModelsOptions& options);

  void set_prior(SensorIndex sensor, const Mat6d& covariance);
  /// Interaction, then every filter predicts.
  void predict(double dt);
  /// Every filter fuses the measurement; the log is the likeliest model's.
  UpdateLog update(const Edge& edge, const std::vector<Pose>& poses);
  /// Model probabilities from this window's likelihoods.
  void end_window();

  Pose pose(SensorIndex sensor) const;
  Mat6d covariance(SensorIndex sensor) const;
  double probability(Model m) const { return p_[m]; }

 private:
  /// Model j restarted from the mixture of `x`/`P` (every model as it was before the
  /// interaction) with weights `w` (the probability that each was the model before).
  void mix_into(int j, const std::array<PoseEkf::State, kModels>& x, const std::array<Eigen::MatrixXd, kModels>& P,
                const std::array<double, kModels>& w);

  std::array<PoseEkf, kModels> f_;
  MotionModelsOptions opt_;
  std::array<double, kModels> p_{};      // probabilities after the last window
  std::array<double, kModels> prior_{};  // after the interaction, before this window's measurements
  std::array<double, kModels> ll_{};
};

}  // namespace opmloc
