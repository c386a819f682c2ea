#include "tracking/model_pair.h"
#include "io/option_checks.h"

#include <algorithm>
#include <cmath>

#include "physics/se3.h"

namespace opmloc {

void ModelPairOptions::validate() const {
  check_range(still_scale, 0.0, 1.0, "still_scale", LowBound::kOpen);
  check_range(dwell_moving, 0.0, 1e9, "dwell_moving", LowBound::kOpen);
  check_range(dwell_still, 0.0, 1e9, "dwell_still", LowBound::kOpen);
}

namespace {

constexpr double kMinProbability = 1e-6;
constexpr double kRestVariance = 1e-12;  // (m/s)^2, (rad/s)^2: the still model's velocity

EkfOptions scaled(EkfOptions o, double k) {
  o.q_position *= k;
  o.q_rotation *= k;
  return o;
}

// The still model is at rest: no velocity, known to be none.
void at_rest(PoseEkf* f) {
  const int B = f->block_size();
  if (B < 12) return;
  PoseEkf::State x = f->state();
  Eigen::MatrixXd P = f->P();
  for (size_t k = 0; k < x.pose.size(); ++k) {
    x.v[k].setZero();
    x.w[k].setZero();
    const int b = B * static_cast<int>(k) + PoseEkf::kV;
    P.middleRows(b, 6).setZero();
    P.middleCols(b, 6).setZero();
    P.block(b, b, 6, 6).diagonal().setConstant(kRestVariance);
  }
  f->set(std::move(x), std::move(P));
}

// (x, P) (the moving model's) with the poses and pose covariance of `from`.
void with_poses_of(const PoseEkf& from, int B, PoseEkf::State* x, Eigen::MatrixXd* P) {
  for (size_t k = 0; k < x->pose.size(); ++k) {
    x->pose[k] = from.state().pose[k];
    const int b = B * static_cast<int>(k);
    // Poses and velocities then independent: the cross terms of the moving model do not
    // belong with the other model's pose covariance (keeping them breaks definiteness).
    P->middleRows(b, 6).setZero();
    P->middleCols(b, 6).setZero();
    P->block(b, b, 6, 6) = from.P().block(b, b, 6, 6);
  }
}

}  // namespace

ModelPair::ModelPair(const Layout& layout, std::vector<SensorIndex> sensors, const std::vector<Pose>& initial,
                     const EkfOptions& moving, const ModelPairOptions& options)
    : moving_(layout, sensors, initial, moving),
      still_(layout, sensors, initial, scaled(moving, options.still_scale)),
      opt_(options) {
  opt_.validate();
}

void ModelPair::set_prior(SensorIndex sensor, const Mat6d& covariance) {
  moving_.set_prior(sensor, covariance);
  still_.set_prior(sensor, covariance);
}

// `f` restarted from the mixture (1 - w) f + w (x, P), the spread in its covariance.
void ModelPair::mixed(const PoseEkf::State& x_other, const Eigen::MatrixXd& P_other, double w, PoseEkf* f) const {
  const Eigen::VectorXd d = f->difference(x_other, f->state());
  PoseEkf::State x = f->plus(f->state(), w * d);
  const Eigen::VectorXd a = w * d, b = (1 - w) * d;  // each model's offset from the mixture
  Eigen::MatrixXd P = (1 - w) * (f->P() + a * a.transpose()) + w * (P_other + b * b.transpose());
  f->set(std::move(x), std::move(P));
}

void ModelPair::predict(double dt) {
  if (dt > 0) {
    // Probabilities of staying in each model over dt.
    const double sm = std::exp(-dt / opt_.dwell_moving), ss = std::exp(-dt / opt_.dwell_still), p = p_still_;
    const double c_moving = sm * (1 - p) + (1 - ss) * p, c_still = (1 - sm) * (1 - p) + ss * p;
    const double w_still_in_moving = (1 - ss) * p / c_moving;
    const double w_moving_in_still = (1 - sm) * (1 - p) / c_still;
    const PoseEkf::State xm = moving_.state();
    const Eigen::MatrixXd Pm = moving_.P();
    // Into the moving model, the still one brings its poses only: its velocity (zero,
    // known by construction) says nothing about the moving model's.
    PoseEkf::State xs = xm;
    Eigen::MatrixXd Ps = Pm;
    with_poses_of(still_, moving_.block_size(), &xs, &Ps);
    mixed(xs, Ps, w_still_in_moving, &moving_);
    // still_ from the models as they were before moving_ was restarted.
    mixed(xm, Pm, w_moving_in_still, &still_);
    at_rest(&still_);
    prior_still_ = c_still;
  }
  ll_moving_ = ll_still_ = 0;
  moving_.predict(dt);
  still_.predict(dt);
}

UpdateLog ModelPair::update(const Edge& edge, const std::vector<Pose>& poses) {
  UpdateLog um = moving_.update(edge, poses);
  const UpdateLog us = still_.update(edge, poses);
  ll_moving_ += um.log_likelihood;
  ll_still_ += us.log_likelihood;
  UpdateLog out = p_still_ > 0.5 ? us : um;
  out.accepted = um.accepted || us.accepted;
  return out;
}

void ModelPair::end_window() {
  const double a = std::log(prior_still_) + ll_still_, b = std::log(1 - prior_still_) + ll_moving_;
  const double p = 1.0 / (1.0 + std::exp(std::clamp(b - a, -700.0, 700.0)));
  p_still_ = std::clamp(p, kMinProbability, 1 - kMinProbability);
}

Pose ModelPair::pose(SensorIndex s) const {
  const Vec6d d = pose_minus(still_.pose(s), moving_.pose(s));
  return pose_plus_near(moving_.pose(s), p_still_ * d);
}

Mat6d ModelPair::covariance(SensorIndex s) const {
  const Vec6d d = pose_minus(still_.pose(s), moving_.pose(s));
  const double p = p_still_;
  return (1 - p) * moving_.covariance(s) + p * still_.covariance(s) + p * (1 - p) * d * d.transpose();
}

}  // namespace opmloc
