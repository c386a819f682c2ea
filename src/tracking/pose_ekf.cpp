#include "tracking/pose_ekf.h"
#include "io/option_checks.h"

#include <cmath>

#include <Eigen/Dense>

#include <Eigen/LU>

#include "estimation/edge_model.h"
#include "math/statistics.h"
#include "physics/rotation.h"
#include "physics/se3.h"

namespace opmloc {

void EkfOptions::validate() const {
  check_range(q_position, 0.0, 1e6, "q_position");
  check_range(q_rotation, 0.0, 1e6, "q_rotation");
  check_range(p0_position, 0.0, 10.0, "p0_position", LowBound::kOpen);
  check_range(p0_rotation, 0.0, 10.0, "p0_rotation", LowBound::kOpen);
  check_range(p0_velocity, 0.0, 100.0, "p0_velocity", LowBound::kOpen);
  check_range(p0_angular, 0.0, 1000.0, "p0_angular", LowBound::kOpen);
  check_range(gate_probability, 0.0, 1.0, "gate_probability", LowBound::kOpen);
  check_count(max_iterations, 1, 1000, "max_iterations");
  check_range(relinearize_above, 0.0, 1.0, "relinearize_above", LowBound::kOpen);
}

PoseEkf::PoseEkf(const Layout& layout, std::vector<SensorIndex> sensors, const std::vector<Pose>& initial,
                 const EkfOptions& options)
    : L_(layout), sensors_(std::move(sensors)), block_of_(layout.num_sensors(), -1), opt_(options) {
  opt_.validate();
  gate_.fill(std::numeric_limits<double>::quiet_NaN());
  const int B = block_size();
  const int n = static_cast<int>(sensors_.size());
  P_ = Eigen::MatrixXd::Zero(B * n, B * n);
  for (int k = 0; k < n; ++k) {
    block_of_[sensors_[k].value] = k;
    x_.pose.push_back(initial[sensors_[k].value]);
    x_.v.push_back(Vec3d::Zero());
    x_.w.push_back(Vec3d::Zero());
    for (int i = 0; i < 3; ++i) {
      P_(B * k + kP + i, B * k + kP + i) = opt_.p0_position * opt_.p0_position;
      P_(B * k + kTh + i, B * k + kTh + i) = opt_.p0_rotation * opt_.p0_rotation;
      if (opt_.constant_velocity) {
        P_(B * k + kV + i, B * k + kV + i) = opt_.p0_velocity * opt_.p0_velocity;
        P_(B * k + kW + i, B * k + kW + i) = opt_.p0_angular * opt_.p0_angular;
      }
    }
  }
}

void PoseEkf::set_prior(SensorIndex sensor, const Mat6d& C) {
  const int b = block_of_[sensor.value] * block_size();
  P_.block(b, 0, 6, P_.cols()).setZero();
  P_.block(0, b, P_.rows(), 6).setZero();
  if (opt_.constant_velocity) {
    const double v = opt_.p0_velocity * opt_.p0_velocity, w = opt_.p0_angular * opt_.p0_angular;
    for (int i = 0; i < 3; ++i) {
      P_(b + kV + i, b + kV + i) = v;
      P_(b + kW + i, b + kW + i) = w;
    }
  }
  P_.block<6, 6>(b, b) = 0.5 * (C + C.transpose());
}

Eigen::MatrixXd PoseEkf::transition(double dt) const {
  const int B = block_size(), D = dimension();
  Eigen::MatrixXd F = Eigen::MatrixXd::Identity(D, D);
  if (opt_.constant_velocity)
    for (size_t k = 0; k < sensors_.size(); ++k)
      for (int i = 0; i < 3; ++i) {
        F(B * k + kP + i, B * k + kV + i) = dt;
        F(B * k + kTh + i, B * k + kW + i) = dt;
      }
  return F;
}

void PoseEkf::predict(double dt) {
  if (!(dt > 0)) return;
  const int B = block_size();
  const int n = static_cast<int>(sensors_.size());
  if (opt_.constant_velocity) {
    for (int k = 0; k < n; ++k) {
      x_.pose[k].position += x_.v[k] * dt;
      x_.pose[k].R = project_near_rotation(exp_so3(Vec3d(x_.w[k] * dt)) * x_.pose[k].R);
    }
    // P = F P F^T, F = I + dt * (position <- velocity, angle <- angular velocity): F acts
    // on rows (F P: each position row gains dt times its velocity row), then on columns
    // (. F^T), O(D^2) instead of a D^3 product with an identity.
    for (int k = 0; k < n; ++k) {
      P_.middleRows<3>(B * k + kP) += dt * P_.middleRows<3>(B * k + kV);
      P_.middleRows<3>(B * k + kTh) += dt * P_.middleRows<3>(B * k + kW);
    }
    for (int k = 0; k < n; ++k) {
      P_.middleCols<3>(B * k + kP) += dt * P_.middleCols<3>(B * k + kV);
      P_.middleCols<3>(B * k + kTh) += dt * P_.middleCols<3>(B * k + kW);
    }
    for (int k = 0; k < n; ++k)
      for (int i = 0; i < 3; ++i) {
        const int p = B * k + kP + i, v = B * k + kV + i, t = B * k + kTh + i, w = B * k + kW + i;
        P_(p, p) += opt_.q_position * dt * dt * dt / 3;
        P_(p, v) += opt_.q_position * dt * dt / 2;
        P_(v, p) += opt_.q_position * dt * dt / 2;
        P_(v, v) += opt_.q_position * dt;
        P_(t, t) += opt_.q_rotation * dt * dt * dt / 3;
        P_(t, w) += opt_.q_rotation * dt * dt / 2;
        P_(w, t) += opt_.q_rotation * dt * dt / 2;
        P_(w, w) += opt_.q_rotation * dt;
      }
  } else {
    for (int k = 0; k < n; ++k)
      for (int i = 0; i < 3; ++i) {
        P_(B * k + kP + i, B * k + kP + i) += opt_.q_position * dt;
        P_(B * k + kTh + i, B * k + kTh + i) += opt_.q_rotation * dt;
      }
  }
}

Eigen::VectorXd PoseEkf::difference(const State& a, const State& b) const {
  const int B = block_size();
  Eigen::VectorXd d = Eigen::VectorXd::Zero(dimension());
  for (size_t k = 0; k < sensors_.size(); ++k) {
    d.segment<6>(B * k + kP) = pose_minus(a.pose[k], b.pose[k]);
    if (opt_.constant_velocity) {
      d.segment<3>(B * k + kV) = a.v[k] - b.v[k];
      d.segment<3>(B * k + kW) = a.w[k] - b.w[k];
    }
  }
  return d;
}

PoseEkf::State PoseEkf::plus(const State& s, const Eigen::VectorXd& dx) const {
  const int B = block_size();
  State o = s;
  for (size_t k = 0; k < sensors_.size(); ++k) {
    o.pose[k] = pose_plus_near(s.pose[k], dx.segment<6>(B * k + kP));
    if (opt_.constant_velocity) {
      o.v[k] += dx.segment<3>(B * k + kV);
      o.w[k] += dx.segment<3>(B * k + kW);
    }
  }
  return o;
}

double PoseEkf::gate(int dof) {
  if (dof < 0 || dof >= static_cast<int>(gate_.size())) return chi2_quantile(opt_.gate_probability, dof);
  if (std::isnan(gate_[dof])) gate_[dof] = chi2_quantile(opt_.gate_probability, dof);
  return gate_[dof];
}

EdgeEnds PoseEkf::edge_ends(const Edge& edge, const std::vector<Pose>& poses) const {
  const Element& src = L_.element(edge.source);
  const Element& rcv = L_.sensor(edge.receiver);
  EdgeEnds ends;
  ends.coils = EmitterCoils::of(src.model);
  ends.axes = ReceiverAxes::of(rcv.model, rcv.gains);
  if (edge.source.is_sensor())
    ends.src = poses[edge.source.index];
  else
    ends.src = edge.source.is_head_coil() ? Pose{src.pose.position, Mat3d::Identity()} : src.pose;
  ends.rcv = poses[edge.receiver.value];
  return ends;
}

UpdateLog PoseEkf::update(const Edge& e, const std::vector<Pose>& poses) {
  // One sensor tracked at one end (the other fixed or another filter's): H's only
  // non-zero block is that sensor's pose.
  const bool rcv = block_of_[e.receiver.value] >= 0, src = e.source.is_sensor() && block_of_[e.source.index] >= 0;
  if (sensors_.size() == 1 && rcv != src) {
    const bool nine = e.residuals() == 9;
    if (dimension() == 12) return nine ? update_one<12, 9>(e, poses) : update_one<12, Eigen::Dynamic>(e, poses);
    return nine ? update_one<6, 9>(e, poses) : update_one<6, Eigen::Dynamic>(e, poses);
  }
  // Fixed-size matrices for the other one-sensor filters (no heap in the algebra).
  if (dimension() == 12) return update_sized<12>(e, poses);
  if (dimension() == 6) return update_sized<6>(e, poses);
  return update_sized<Eigen::Dynamic>(e, poses);
}

template <int kD>
UpdateLog PoseEkf::update_sized(const Edge& edge, const std::vector<Pose>& poses) {
  using MatD = Eigen::Matrix<double, kD, kD>;
  using MatQD = Eigen::Matrix<double, Eigen::Dynamic, kD, 0, 9, kD>;
  using MatDQ = Eigen::Matrix<double, kD, Eigen::Dynamic, 0, kD, 9>;
  using MatQ = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, 9, 9>;
  using VecQ = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, 9, 1>;
  using VecD = Eigen::Matrix<double, kD, 1>;
  UpdateLog log;
  log.source = edge.source;
  log.receiver = edge.receiver;
  const bool src_sensor = edge.source.is_sensor();
  const int bs = src_sensor ? block_of_[edge.source.index] : -1, br = block_of_[edge.receiver.value];
  if (bs < 0 && br < 0) return log;
  const Element& src = L_.element(edge.source);
  const Element& rcv = L_.sensor(edge.receiver);
  EdgeEnds ends;
  ends.coils = EmitterCoils::of(src.model);
  ends.axes = ReceiverAxes::of(rcv.model, rcv.gains);
  const Pose fixed_src = src_sensor ? Pose{} : (edge.source.is_head_coil() ? Pose{src.pose.position, Mat3d::Identity()} : src.pose);
  const int q = edge.residuals(), B = block_size(), D = dimension();
  log.dof = q;
  const MatD P = P_;
  EdgeLinearization lin;

  // Iterated EKF: x_{i+1} = x_prior (+) K_i (nu_i + H_i (x_i (-) x_prior)). The first
  // iteration linearises at the prior itself (no state copies on that common path).
  State xi_store;
  const State* xi = &x_;
  VecD dx;
  MatQD H(q, D);
  MatDQ K(D, q);
  MatQ S(q, q);
  for (int it = 0; it < std::max(1, opt_.max_iterations); ++it) {
    ends.src = bs >= 0 ? xi->pose[bs] : (src_sensor ? poses[edge.source.index] : fixed_src);
    ends.rcv = br >= 0 ? xi->pose[br] : poses[edge.receiver.value];
    linearize_edge(L_, edge, ends, opt_.model, EdgeJacobians::kPoses, &lin);
    H.setZero();
    if (br >= 0) H.middleCols(B * br, 6) = lin.J_rcv_pose;
    if (bs >= 0) H.middleCols(B * bs, 6) = lin.J_src_geom;
    VecQ nu = -lin.residual;
    const MatDQ PHt = P * H.transpose();
    S = H * PHt;
    S.diagonal().array() += 1.0;
    const Eigen::LDLT<MatQ> ldlt(S);
    if (it == 0) {
      log.nis = nu.dot(ldlt.solve(nu));
      log.log_likelihood = -0.5 * (log.nis + ldlt.vectorD().array().abs().log().sum() + q * std::log(2 * kPi));
      if (!(log.nis <= gate(q))) return log;  // gated out
    } else {
      nu += H * VecD(difference(*xi, x_));
    }
    K = ldlt.solve(PHt.transpose()).transpose();
    const VecD dx_new = K * nu;
    // Relinearise only while the correction is large enough for the linearisation error
    // (~ change^2 / distance) to matter: far from the prior, e.g. at start-up.
    const double change = it == 0 ? dx_new.cwiseAbs().maxCoeff() : (dx_new - dx).cwiseAbs().maxCoeff();
    dx = dx_new;
    if (change < opt_.relinearize_above) break;
    xi_store = plus(x_, Eigen::VectorXd(dx));
    xi = &xi_store;
  }
  // Joseph form with the last gain: P = (I - K H) P (I - K H)^T + K K^T.
  const MatDQ PHt = P * H.transpose();
  const MatD Pn = P - K * PHt.transpose() - PHt * K.transpose() + K * S * K.transpose();
  P_ = 0.5 * (Pn + Pn.transpose());
  x_ = plus(x_, Eigen::VectorXd(dx));
  log.accepted = true;
  return log;
}

namespace {

// L^-1 B for a lower-triangular L (forward substitution; B: 6 x n).
template <class MatB>
MatB forward_substitute(const Mat6d& L, MatB B) {
  for (int i = 0; i < 6; ++i) {
    for (int k = 0; k < i; ++k) B.row(i) -= L(i, k) * B.row(k);
    B.row(i) /= L(i, i);
  }
  return B;
}

}  // namespace

// With H = [J 0] and the pose block P_pp = L L^T, in the 6-dimensional pose space only:
// V = J L, N = I + V^T V (S = I + V V^T has the same determinant), Q = P[:, pose] L^-T:
//   K nu = Q N^-1 V^T nu,   nu^T S^-1 nu = |r|^2 + |w|^2 (w = N^-1 V^T nu, r = nu - V w),
//   Joseph form (I - K H) P (I - K H)^T + K K^T = P - Q (I - N^-1) Q^T   (exact algebra).
template <int kD, int kQ>
UpdateLog PoseEkf::update_one(const Edge& edge, const std::vector<Pose>& poses) {
  constexpr int kMaxQ = kQ == Eigen::Dynamic ? 9 : kQ;
  using MatD = Eigen::Matrix<double, kD, kD>;
  using MatD6 = Eigen::Matrix<double, kD, 6>;
  using MatQ6 = Eigen::Matrix<double, kQ, 6, 0, kMaxQ, 6>;
  using VecQ = Eigen::Matrix<double, kQ, 1, 0, kMaxQ, 1>;
  using VecD = Eigen::Matrix<double, kD, 1>;
  const MatD P = P_;
  const Eigen::LLT<Mat6d> pose_chol(P.template topLeftCorner<6, 6>());
  if (pose_chol.info() != Eigen::Success) return update_sized<kD>(edge, poses);
  const Mat6d L = pose_chol.matrixL();
  const MatD6 Q = forward_substitute(L, Eigen::Matrix<double, 6, kD>(P.template topRows<6>())).transpose();
  UpdateLog log;
  log.source = edge.source;
  log.receiver = edge.receiver;
  const int q = edge.residuals();
  log.dof = q;
  const bool at_rcv = block_of_[edge.receiver.value] == 0;
  EdgeEnds ends = edge_ends(edge, poses);
  Pose& end = at_rcv ? ends.rcv : ends.src;  // the tracked end, at the iterate
  end = x_.pose[0];
  EdgeLinearization lin;
  VecD dx = VecD::Zero();
  MatQ6 J(q, 6), V(q, 6);
  Eigen::LLT<Mat6d> info;
  for (int it = 0; it < std::max(1, opt_.max_iterations); ++it) {  // iterated as update_sized
    linearize_edge(L_, edge, ends, opt_.model, EdgeJacobians::kPoses, &lin);
    J = at_rcv ? lin.J_rcv_pose : lin.J_src_geom;
    V.noalias() = J.lazyProduct(L);
    Mat6d N = V.transpose().lazyProduct(V);
    N.diagonal().array() += 1.0;
    info.compute(N);
    VecQ nu = -lin.residual;
    if (it > 0) nu.noalias() += J.lazyProduct(pose_minus(end, x_.pose[0]));
    const Vec6d w = info.solve(Vec6d(V.transpose().lazyProduct(nu)));
    if (it == 0) {
      log.nis = (nu - V.lazyProduct(w)).squaredNorm() + w.squaredNorm();
      const double log_det = 2.0 * info.matrixLLT().diagonal().array().log().sum();
      log.log_likelihood = -0.5 * (log.nis + log_det + q * std::log(2 * kPi));
      if (!(log.nis <= gate(q))) return log;  // gated out
    }
    const VecD dx_new = Q.lazyProduct(w);
    const double change = it == 0 ? dx_new.cwiseAbs().maxCoeff() : (dx_new - dx).cwiseAbs().maxCoeff();
    dx = dx_new;
    if (change < opt_.relinearize_above) break;
    end = pose_plus_near(x_.pose[0], dx.template head<6>());
  }
  const MatD6 QC = Q.lazyProduct(Mat6d(Mat6d::Identity() - info.solve(Mat6d::Identity())));
  const MatD Pn = P - QC.lazyProduct(Q.transpose());
  P_ = 0.5 * (Pn + Pn.transpose());
  x_.pose[0] = pose_plus_near(x_.pose[0], dx.template head<6>());
  if constexpr (kD == 12) {
    x_.v[0] += dx.template segment<3>(kV);
    x_.w[0] += dx.template segment<3>(kW);
  }
  log.accepted = true;
  return log;
}

void PoseEkf::anchor_rigid_motion(double sigma) {
  const int n = static_cast<int>(sensors_.size());
  if (n < 3) return;
  const int B = block_size(), D = dimension();
  // A = (G^T W G)^-1 G^T W: error state -> the rigid motion a least-squares fit of the
  // positions would see (G: rigid-motion basis, W: positions only).
  Eigen::MatrixXd GtW = Eigen::MatrixXd::Zero(6, 6 * n);
  Eigen::Matrix<double, 6, 6> H = Eigen::Matrix<double, 6, 6>::Zero();
  for (int k = 0; k < n; ++k) {
    const Mat6d G = rigid_motion_basis(x_.pose[k].position);
    GtW.block(0, 6 * k, 6, 3) = G.topRows<3>().transpose();
    H += G.topRows<3>().transpose() * G.topRows<3>();
  }
  const Eigen::MatrixXd A6 = H.inverse() * GtW;  // 6 x 6n over the (p, th) blocks
  const int rows = opt_.constant_velocity ? 12 : 6;
  Eigen::MatrixXd A = Eigen::MatrixXd::Zero(rows, D);
  for (int k = 0; k < n; ++k) {
    A.block(0, B * k, 6, 6) = A6.block(0, 6 * k, 6, 6);
    if (opt_.constant_velocity) A.block(6, B * k + kV, 6, 6) = A6.block(0, 6 * k, 6, 6);
  }
  // Standard Kalman update with z = 0 (the mode's current value is zero by definition).
  const Eigen::MatrixXd PAt = P_ * A.transpose();
  const Eigen::MatrixXd S = A * PAt + Eigen::MatrixXd::Identity(rows, rows) * sigma * sigma;
  const Eigen::MatrixXd K = S.ldlt().solve(PAt.transpose()).transpose();
  const Eigen::MatrixXd AP = A * P_;
  const Eigen::MatrixXd Pn = P_ - K * AP - AP.transpose() * K.transpose() + K * S * K.transpose();
  P_ = 0.5 * (Pn + Pn.transpose());
}

Pose PoseEkf::pose(SensorIndex sensor) const { return x_.pose[block_of_[sensor.value]]; }

Mat6d PoseEkf::covariance(SensorIndex sensor) const {
  const int b = block_of_[sensor.value] * block_size();
  return P_.block<6, 6>(b, b);
}

Vec3d PoseEkf::velocity(SensorIndex sensor) const { return x_.v[block_of_[sensor.value]]; }

void rts_smooth(const PoseEkf& filter, const std::vector<PoseEkf::State>& xf,
                const std::vector<Eigen::MatrixXd>& Pf, const std::vector<PoseEkf::State>& xp,
                const std::vector<Eigen::MatrixXd>& Pp, const std::vector<double>& dt,
                std::vector<PoseEkf::State>* xs, std::vector<Eigen::MatrixXd>* Ps) {
  const size_t n = xf.size();
  xs->assign(xf.begin(), xf.end());
  Ps->assign(Pf.begin(), Pf.end());
  if (n < 2) return;
  for (size_t k = n - 1; k-- > 0;) {
    // x_p[k + 1], P_p[k + 1]: prediction from step k to k + 1 (before fusing k + 1).
    const Eigen::MatrixXd F = filter.transition(dt[k + 1]);
    const Eigen::MatrixXd G = Pp[k + 1].ldlt().solve(F * Pf[k]).transpose();  // Pf F^T Pp^-1
    const Eigen::VectorXd d = filter.difference((*xs)[k + 1], xp[k + 1]);
    (*xs)[k] = filter.plus(xf[k], G * d);
    (*Ps)[k] = Pf[k] + G * ((*Ps)[k + 1] - Pp[k + 1]) * G.transpose();
  }
}

}  // namespace opmloc
