#include "tracking/motion_models.h"
#include "io/option_checks.h"

#include <algorithm>
#include <cmath>

#include "physics/se3.h"

namespace opmloc {

void MotionModelsOptions::validate() const {
  check_range(steady_scale, 0.0, 1.0, "steady_scale", LowBound::kOpen);
  check_range(still_scale, 0.0, 1.0, "still_scale", LowBound::kOpen);
  check_range(dwell_moving, 0.0, 1e9, "dwell_moving", LowBound::kOpen);
  check_range(dwell_steady, 0.0, 1e9, "dwell_steady", LowBound::kOpen);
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

// (x, P) (another model's) with the poses and pose covariance of `from`.
void with_poses_of(const PoseEkf::State& from_x, const Eigen::MatrixXd& from_P, int B, PoseEkf::State* x,
                   Eigen::MatrixXd* P) {
  for (size_t k = 0; k < x->pose.size(); ++k) {
    x->pose[k] = from_x.pose[k];
    const int b = B * static_cast<int>(k);
    // Poses and velocities then independent: the cross terms of the other model do not
    // belong with this model's pose covariance (keeping them breaks definiteness).
    P->middleRows(b, 6).setZero();
    P->middleCols(b, 6).setZero();
    P->block(b, b, 6, 6) = from_P.block(b, b, 6, 6);
  }
}

}  // namespace

MotionModels::MotionModels(const Layout& layout, std::vector<SensorIndex> sensors, const std::vector<Pose>& initial,
                           const EkfOptions& moving, const MotionModelsOptions& options)
    : f_{PoseEkf(layout, sensors, initial, moving),
         PoseEkf(layout, sensors, initial, scaled(moving, options.steady_scale)),
         PoseEkf(layout, sensors, initial, scaled(moving, options.still_scale))},
      opt_(options) {
  opt_.validate();
  p_.fill(1.0 / kModels);
  prior_ = p_;
}

void MotionModels::set_prior(SensorIndex sensor, const Mat6d& covariance) {
  for (PoseEkf& f : f_) f.set_prior(sensor, covariance);
}

void MotionModels::mix_into(int j, const std::array<PoseEkf::State, kModels>& x,
                            const std::array<Eigen::MatrixXd, kModels>& P, const std::array<double, kModels>& w) {
  PoseEkf& f = f_[j];
  std::array<PoseEkf::State, kModels> xi = x;
  std::array<Eigen::MatrixXd, kModels> Pi = P;
  if (j != kStill) {  // the still model brings its poses only
    xi[kStill] = x[j];
    Pi[kStill] = P[j];
    with_poses_of(x[kStill], P[kStill], f.block_size(), &xi[kStill], &Pi[kStill]);
  }
  std::array<Eigen::VectorXd, kModels> d;
  Eigen::VectorXd mean = Eigen::VectorXd::Zero(f.dimension());
  for (int i = 0; i < kModels; ++i) {
    d[i] = f.difference(xi[i], x[j]);
    mean += w[i] * d[i];
  }
  Eigen::MatrixXd Pm = Eigen::MatrixXd::Zero(f.dimension(), f.dimension());
  for (int i = 0; i < kModels; ++i) {
    const Eigen::VectorXd o = d[i] - mean;  // model i's offset from the mixture
    Pm += w[i] * (Pi[i] + o * o.transpose());
  }
  f.set(f.plus(x[j], mean), std::move(Pm));
}

void MotionModels::predict(double dt) {
  if (dt > 0) {
    // T(i, j): the probability of going from model i to model j over dt.
    const std::array<double, kModels> dwell{opt_.dwell_moving, opt_.dwell_steady, opt_.dwell_still};
    double T[kModels][kModels];
    for (int i = 0; i < kModels; ++i) {
      const double stay = std::exp(-dt / dwell[i]);
      for (int j = 0; j < kModels; ++j) T[i][j] = i == j ? stay : (1 - stay) / (kModels - 1);
    }
    std::array<PoseEkf::State, kModels> x;
    std::array<Eigen::MatrixXd, kModels> P;
    for (int i = 0; i < kModels; ++i) {
      x[i] = f_[i].state();
      P[i] = f_[i].P();
    }
    for (int j = 0; j < kModels; ++j) {
      double c = 0.0;
      for (int i = 0; i < kModels; ++i) c += T[i][j] * p_[i];
      std::array<double, kModels> w;
      for (int i = 0; i < kModels; ++i) w[i] = T[i][j] * p_[i] / c;
      mix_into(j, x, P, w);
      prior_[j] = c;
    }
    at_rest(&f_[kStill]);
  }
  ll_.fill(0.0);
  for (PoseEkf& f : f_) f.predict(dt);
}

UpdateLog MotionModels::update(const Edge& edge, const std::vector<Pose>& poses) {
  std::array<UpdateLog, kModels> u;
  bool accepted = false;
  for (int i = 0; i < kModels; ++i) {
    u[i] = f_[i].update(edge, poses);
    ll_[i] += u[i].log_likelihood;
    accepted = accepted || u[i].accepted;
  }
  UpdateLog out = u[std::max_element(p_.begin(), p_.end()) - p_.begin()];
  out.accepted = accepted;
  return out;
}

void MotionModels::end_window() {
  std::array<double, kModels> a;
  for (int i = 0; i < kModels; ++i) a[i] = std::log(prior_[i]) + ll_[i];
  const double top = *std::max_element(a.begin(), a.end());
  double sum = 0.0;
  for (int i = 0; i < kModels; ++i) sum += (p_[i] = std::exp(std::max(a[i] - top, -700.0)));
  for (double& p : p_) p = std::max(p / sum, kMinProbability);
  sum = 0.0;
  for (double p : p_) sum += p;
  for (double& p : p_) p /= sum;
}

Pose MotionModels::pose(SensorIndex s) const {
  Vec6d mean = Vec6d::Zero();
  for (int i = 1; i < kModels; ++i) mean += p_[i] * pose_minus(f_[i].pose(s), f_[kMoving].pose(s));
  return pose_plus_near(f_[kMoving].pose(s), mean);
}

Mat6d MotionModels::covariance(SensorIndex s) const {
  std::array<Vec6d, kModels> d;
  Vec6d mean = Vec6d::Zero();
  for (int i = 0; i < kModels; ++i) {
    d[i] = pose_minus(f_[i].pose(s), f_[kMoving].pose(s));
    mean += p_[i] * d[i];
  }
  Mat6d C = Mat6d::Zero();
  for (int i = 0; i < kModels; ++i) C += p_[i] * (f_[i].covariance(s) + (d[i] - mean) * (d[i] - mean).transpose());
  return C;
}

}  // namespace opmloc
