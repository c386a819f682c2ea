#include <gtest/gtest.h>

#include <random>

#include <ceres/jet.h>

#include "physics/coupling.h"
#include "physics/coupling_jacobian.h"
#include "physics/se3.h"
#include "test_util.h"

using namespace opmloc;
using opmloc::test::biot_savart_loop;
using opmloc::test::random_rotation;
using opmloc::test::random_unit;

namespace {
constexpr double kA = 0.005;  // the patent's 1 cm coil
constexpr double kI = 0.001;
}  // namespace

TEST(LoopField, MatchesBiotSavartFromOnePointFiveRadiiToOneMetre) {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> logd(std::log(1.5 * kA), std::log(1.0));
  const Vec3d u = random_unit(rng);
  int n = 0;
  double worst = 0;
  for (int k = 0; k < 60; ++k) {
    const double d = std::exp(logd(rng));
    Vec3d dir = random_unit(rng);
    if (k % 6 == 0) dir = u;                                 // on the axis
    if (k % 6 == 1) dir = -u;                                // on the axis, other side
    if (k % 6 == 2) dir = (dir - dir.dot(u) * u).normalized();  // in the loop plane
    if (k % 6 == 3) dir = (u + 1e-7 * dir).normalized();     // next to the axis
    const Vec3d p = d * dir;
    const Vec3d B = loop_field<double>(kA, kI, u, p);
    const Vec3d ref = biot_savart_loop(kA, kI, u, p);
    const double rel = (B - ref).norm() / ref.norm();
    worst = std::max(worst, rel);
    EXPECT_LE(rel, 1e-10) << "d = " << d << " dir.u = " << dir.dot(u);
    ++n;
  }
  EXPECT_GE(n, 50);
  std::printf("[ loop vs Biot-Savart ] worst relative error %.3g over %d points\n", worst, n);
}

TEST(LoopField, StableFarAwayAtThousandRadii) {
  // Far away the field must equal the dipole field to (a/d)^2 with no cancellation noise:
  // the relative deviation from the dipole is then smooth and positive-definite in scale.
  const Vec3d u = Vec3d::UnitZ();
  for (double ratio : {1e3, 1e4, 1e5}) {
    for (const Vec3d& dir : {Vec3d(0, 0, 1), Vec3d(1, 0, 0), Vec3d(0.6, 0, 0.8)}) {
      const Vec3d p = ratio * kA * dir;
      const Vec3d B = loop_field<double>(kA, kI, u, p);
      const Vec3d Bd = dipole_field<double>(Vec3d(kI * kPi * kA * kA * u), p);
      const double rel = (B - Bd).norm() / Bd.norm();
      // Octupole correction is <= 3 (a/d)^2; rounding would show as >= 1e-16 * cond.
      EXPECT_LE(rel, 3.0 / (ratio * ratio) + 1e-15) << ratio;
    }
  }
}

namespace {
// Relative deviation from the dipole along a generic direction, at d = a * ratio.
double dipole_deviation(const Coil& c, double ratio) {
  const Vec3d dir = Vec3d(0.3, -0.5, 0.81).normalized();
  const Vec3d p = ratio * c.radius * dir;
  const Vec3d B = coil_field<double>(c, p, FieldModel::kExact);
  const Vec3d Bd = coil_field<double>(c, p, FieldModel::kDipole);
  return (B - Bd).norm() / Bd.norm();
}
double convergence_order(const Coil& c) {
  // Least-squares slope of log(deviation) against log(a / d) over d/a = 20..200.
  double sx = 0, sy = 0, sxx = 0, sxy = 0;
  int n = 0;
  for (double r = 20; r <= 200; r *= 1.25) {
    const double x = std::log(1.0 / r), y = std::log(dipole_deviation(c, r));
    sx += x; sy += y; sxx += x * x; sxy += x * y; ++n;
  }
  return (n * sxy - sx * sy) / (n * sxx - sx * sx);
}
}  // namespace

TEST(LoopField, FarFieldConvergesToDipoleAsASquaredForALoop) {
  Coil c;
  c.type = CoilType::kLoop;
  c.axis = Vec3d::UnitZ();
  c.radius = kA;
  const double order = convergence_order(c);
  std::printf("[ loop ] far-field order %.3f (expected 2)\n", order);
  EXPECT_NEAR(order, 2.0, 0.05);
}

TEST(LoopField, FarFieldConvergesToDipoleAsAFourthForAHelmholtzPair) {
  Coil c;
  c.type = CoilType::kHelmholtz;
  c.axis = Vec3d::UnitZ();
  c.radius = kA;
  const double order = convergence_order(c);
  std::printf("[ helmholtz ] far-field order %.3f (expected 4)\n", order);
  EXPECT_NEAR(order, 4.0, 0.05);
  // The patent's numbers: dipole error ~2e-3 at 3 cm, ~1e-5 at 10 cm.
  EXPECT_NEAR(std::log10(dipole_deviation(c, 0.03 / kA)), std::log10(2e-3), 0.5);
  EXPECT_NEAR(std::log10(dipole_deviation(c, 0.10 / kA)), std::log10(1e-5), 0.5);
}

TEST(LoopField, DivergenceAndCurlVanishAwayFromTheWire) {
  std::mt19937_64 rng(11);
  const Vec3d u = random_unit(rng);
  for (int k = 0; k < 30; ++k) {
    const double d = kA * (1.5 + 40.0 * k / 30.0);
    const Vec3d p = d * random_unit(rng);
    const double h = 1e-4 * d;
    Mat3d J;  // J(i, j) = dB_i / dx_j
    for (int j = 0; j < 3; ++j) {
      const Vec3d e = h * Vec3d::Unit(j);
      J.col(j) = (loop_field<double>(kA, kI, u, Vec3d(p + e)) -
                  loop_field<double>(kA, kI, u, Vec3d(p - e))) / (2 * h);
    }
    const double scale = J.norm();
    EXPECT_LE(std::abs(J.trace()) / scale, 1e-6) << "divergence at d = " << d;
    const Vec3d curl(J(2, 1) - J(1, 2), J(0, 2) - J(2, 0), J(1, 0) - J(0, 1));
    EXPECT_LE(curl.norm() / scale, 1e-6) << "curl at d = " << d;
  }
}

TEST(LoopField, JetsAreFiniteExactlyOnTheAxis) {
  using J3 = ceres::Jet<double, 3>;
  const Vec3<J3> p(J3(0.0, 0), J3(0.0, 1), J3(0.02, 2));
  const Vec3<J3> B = loop_field<J3>(kA, kI, Vec3d(Vec3d::UnitZ()), p);
  for (int i = 0; i < 3; ++i) {
    EXPECT_TRUE(std::isfinite(B(i).a));
    EXPECT_TRUE(B(i).v.allFinite());
  }
  // dBx/dx on the axis equals -1/2 dBz/dz (div B = 0, axial symmetry).
  EXPECT_NEAR(B(0).v(0), -0.5 * B(2).v(2), 1e-9 * std::abs(B(2).v(2)));
}

namespace {
// The Jet<3> gradient of loop_field (the reference the analytic one replaced).
void jet_loop_gradient(const Vec3d& u, const Vec3d& d, Vec3d* B, Mat3d* G) {
  using J3 = ceres::Jet<double, 3>;
  const Vec3<J3> dj(J3(d(0), 0), J3(d(1), 1), J3(d(2), 2));
  const Vec3<J3> b = loop_field<J3>(kA, kI, u, dj);
  for (int r = 0; r < 3; ++r) {
    (*B)(r) = b(r).a;
    G->row(r) = b(r).v.transpose();
  }
}
void expect_gradient_matches(const Vec3d& u, const Vec3d& d, double value_tol = 1e-14) {
  Vec3d B, Bj;
  Mat3d G, Gj;
  loop_field_gradient(kA, kI, u, d, &B, &G);
  jet_loop_gradient(u, d, &Bj, &Gj);
  EXPECT_LE((B - Bj).norm(), value_tol * Bj.norm()) << "d = " << d.transpose();
  EXPECT_LE((G - Gj).norm(), 1e-12 * Gj.norm()) << "d = " << d.transpose();
  // Central differences of the value (independent of both derivative paths).
  const double h = 1e-7 * std::max(d.norm(), kA);
  Mat3d Gn;
  for (int k = 0; k < 3; ++k) {
    const Vec3d e = h * Vec3d::Unit(k);
    Gn.col(k) = (loop_field<double>(kA, kI, u, Vec3d(d + e)) - loop_field<double>(kA, kI, u, Vec3d(d - e))) / (2 * h);
  }
  EXPECT_LE((G - Gn).norm(), 1e-6 * G.norm()) << "d = " << d.transpose();
}
}  // namespace

TEST(LoopField, AnalyticGradientMatchesJetAndDifferencesAtRandomPoints) {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> r(0.0075, 0.3);
  for (int t = 0; t < 200; ++t) {
    const Vec3d u = random_unit(rng);
    expect_gradient_matches(u, r(rng) * random_unit(rng));
  }
}

TEST(LoopField, AnalyticGradientMatchesJetOnAndNearTheAxisAndInThePlane) {
  const Vec3d u = Vec3d(0.3, -0.2, 0.9).normalized();
  const Vec3d w = u.unitOrthogonal();
  for (double dist : {0.008, 0.03, 0.2}) {
    expect_gradient_matches(u, dist * u);                            // on the axis exactly
    expect_gradient_matches(u, -dist * u);
    expect_gradient_matches(u, dist * u + 1e-9 * w);                 // next to it
    expect_gradient_matches(u, dist * w);                            // in the loop's plane
    expect_gradient_matches(u, Vec3d(dist * w + 1e-9 * dist * u));   // next to the plane
  }
}

// Property: the analytic gradient against the Jet path and central differences over
// distances from 0.02 to 2000 radii (log-uniform: inside the loop, the near field of the
// helmet's pairs, the dipole regime), and next to the degenerate places: the axis (rho
// from 1e-15 to 1e-3 of the distance, and 0 exactly), the loop's plane (z likewise;
// not within 0.1 radius of the wire, where both paths lose digits to its singularity).
TEST(LoopField, AnalyticGradientMatchesJetFromInsideTheLoopToFarAndNextToAxisAndPlane) {
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  for (int t = 0; t < 3000; ++t) {
    const Vec3d u = random_unit(rng);
    const Vec3d w = u.unitOrthogonal();
    const double dist = kA * std::pow(10.0, -1.7 + 5.0 * U(rng));
    const double eps = std::pow(10.0, -15.0 + 12.0 * U(rng));
    Vec3d d;
    switch (t % 4) {
      case 0: d = dist * random_unit(rng); break;
      case 1: d = dist * u + eps * dist * w; break;
      case 2: d = dist * w + eps * dist * u; break;
      default: d = (U(rng) < 0.5 ? 1.0 : -1.0) * dist * u; break;
    }
    const double z = u.dot(d), rho = (d - z * u).norm();
    if (std::hypot(rho - kA, z) < 0.1 * kA) continue;  // the wire: singular for both paths
    // Within a radius of the wire the two paths' z = u.d differ in their last bit and
    // the field's steepness there makes that 4e-14 of the value (measured worst).
    expect_gradient_matches(u, d, 1e-13);
  }
}

// The coil level (coil_field_gradient, the estimators' entry): loops and Helmholtz pairs
// with offsets and tilted axes, against coil_field<Jet> at random receiver places 5 mm to
// 30 cm away, both paths selected explicitly.
TEST(LoopField, CoilFieldGradientMatchesTheJetCoilFieldForLoopsAndHelmholtzPairs) {
  std::mt19937_64 rng(12);
  std::uniform_real_distribution<double> r(0.005, 0.3);
  using J3 = ceres::Jet<double, 3>;
  for (CoilType type : {CoilType::kLoop, CoilType::kHelmholtz}) {
    for (int t = 0; t < 300; ++t) {
      Coil c;
      c.type = type;
      c.radius = kA;
      c.axis = random_unit(rng);
      c.offset = 0.001 * random_unit(rng);
      const Vec3d p = r(rng) * random_unit(rng);
      Vec3d b;
      Mat3d G;
      coil_field_gradient(c, p, FieldModel::kExact, &b, &G);
      const Vec3<J3> pj(J3(p(0), 0), J3(p(1), 1), J3(p(2), 2));
      const Vec3<J3> bj = coil_field<J3>(c, pj, FieldModel::kExact);
      Mat3d Gj;
      for (int k = 0; k < 3; ++k) Gj.row(k) = bj(k).v.transpose();
      EXPECT_LE((b - scalar_vec(bj)).norm(), 1e-14 * b.norm()) << t;
      EXPECT_LE((G - Gj).norm(), 1e-12 * Gj.norm()) << t;
    }
  }
}

namespace {
SensorModel trixial_model(CoilType type) {
  SensorModel m;
  m.measure_axes = {Vec3d::UnitX(), Vec3d::UnitY(), Vec3d::UnitZ()};
  for (int k = 0; k < 3; ++k) {
    Coil c;
    c.type = type;
    c.axis = Vec3d::Unit(k);
    c.radius = kA;
    c.moment = 1.57e-7;
    c.offset = Vec3d(0.0003 * k, -0.0002, 0.0001);
    m.coils.push_back(c);
  }
  return m;
}

// The Jet oracle: the coupling as a function of left perturbations of both poses
// (d_src, d_rcv: 6 each), of the axis rotations (3 per receiver axis), of the coil
// rotations (3 per coil), gains (n) and scales (m), all at zero.
constexpr int kOracleDim = 6 + 6 + 9 + 9 + 3 + 3;
using JetN = ceres::Jet<double, kOracleDim>;

CouplingMatrix<JetN> oracle(const EmitterCoils& src, const ReceiverAxes& rcv, const Pose& ps, const Pose& pr,
                            FieldModel model) {
  JetN x[kOracleDim];
  for (int k = 0; k < kOracleDim; ++k) x[k] = JetN(0.0, k);
  auto vec = [&](int o) { return Vec3<JetN>(x[o], x[o + 1], x[o + 2]); };
  const Vec3<JetN> p_s = ps.position.cast<JetN>() + vec(0);
  const Mat3<JetN> R_s = exp_so3(vec(3)) * ps.R.cast<JetN>();
  const Vec3<JetN> p_r = pr.position.cast<JetN>() + vec(6);
  const Mat3<JetN> R_r = exp_so3(vec(9)) * pr.R.cast<JetN>();
  std::array<Vec3<JetN>, 3> axis, coil_axis;
  std::array<JetN, 3> gain, scale;
  for (int i = 0; i < 3; ++i) {
    axis[i] = exp_so3(vec(12 + 3 * i)) * rcv.axis[i].cast<JetN>();
    coil_axis[i] = exp_so3(vec(21 + 3 * i)) * src.coil[i].axis.cast<JetN>();
    gain[i] = rcv.gain[i] + x[30 + i];
    scale[i] = src.scale[i] + x[33 + i];
  }
  return generic_coupling<JetN>(src, coil_axis, scale, axis, gain, rcv.n, p_s, R_s, p_r, R_r, model);
}

void check_against_oracle(const Pose& ps, const Pose& pr, CoilType type, double tol) {
  const SensorModel model = trixial_model(type);
  EmitterCoils src = EmitterCoils::of(model);
  src.scale = {1.0, 0.97, 1.04};
  const ReceiverAxes rcv = ReceiverAxes::of(model, {1.0, 1.02, 0.97});
  CouplingMatrix<double> C;
  CouplingDerivatives D;
  coupling_with_jacobians(src, rcv, ps, pr, FieldModel::kExact, true, &C, &D);
  const CouplingMatrix<JetN> J = oracle(src, rcv, ps, pr, FieldModel::kExact);
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      const int row = 3 * i + j;
      const auto& v = J(i, j).v;
      const double scale = std::max(v.norm(), 1e-30);
      EXPECT_NEAR(C(i, j), J(i, j).a, 1e-12 * std::abs(J(i, j).a) + 1e-30);
      EXPECT_LE((D.src_pose.row(row).transpose() - v.segment<6>(0)).norm(), tol * scale) << "source pose " << row;
      EXPECT_LE((D.rcv_pose.row(row).transpose() - v.segment<6>(6)).norm(), tol * scale) << "receiver pose " << row;
      EXPECT_LE((D.axis_rot.row(row).transpose() - v.segment<3>(12 + 3 * i)).norm(), tol * scale) << "axis " << row;
      EXPECT_LE((D.coil_rot.row(row).transpose() - v.segment<3>(21 + 3 * j)).norm(), tol * scale) << "coil " << row;
      EXPECT_NEAR(D.gain(row), v(30 + i), tol * scale) << "gain " << row;
      EXPECT_NEAR(D.scale(row), v(33 + j), tol * scale) << "scale " << row;
    }
}

// Central differences of the double path (the oracle's own check).
void check_central_differences(const Pose& ps, const Pose& pr, CoilType type) {
  const SensorModel model = trixial_model(type);
  const EmitterCoils src = EmitterCoils::of(model);
  const ReceiverAxes rcv = ReceiverAxes::of(model, {1.0, 1.02, 0.97});
  CouplingMatrix<double> C;
  CouplingDerivatives D;
  coupling_with_jacobians(src, rcv, ps, pr, FieldModel::kExact, false, &C, &D);
  for (int side = 0; side < 2; ++side)
    for (int k = 0; k < 6; ++k) {
      const double h = k < 3 ? 1e-7 : 1e-6;
      Vec6d d = Vec6d::Zero();
      d(k) = h;
      auto at = [&](double sgn) {
        Pose a = ps, b = pr;
        Pose& q = side == 0 ? a : b;
        q.position += sgn * d.head<3>();
        q.R = exp_so3(Vec3d(sgn * d.tail<3>())) * q.R;
        return coupling<double>(src, rcv, a.position, a.R, b.position, b.R, FieldModel::kExact);
      };
      const CouplingMatrix<double> num = (at(1) - at(-1)) / (2 * h);
      const auto& J = side == 0 ? D.src_pose : D.rcv_pose;
      Eigen::VectorXd col(9), nv(9);
      for (int r = 0; r < 9; ++r) {
        col(r) = J(r, k);
        nv(r) = num(r / 3, r % 3);
      }
      EXPECT_LE((col - nv).norm() / std::max(col.norm(), 1e-30), 2e-6) << (side ? "receiver " : "source ") << k;
    }
}
}  // namespace

TEST(Coupling, JacobiansMatchCentralDifferencesAtIdentity) {
  Pose src;  // identity
  Pose rcv;
  rcv.position = Vec3d(0.01, 0.02, 0.025);
  for (CoilType t : {CoilType::kHelmholtz, CoilType::kLoop, CoilType::kDipole}) check_central_differences(src, rcv, t);
}

TEST(Coupling, JacobiansMatchCentralDifferencesAtRandomPoses) {
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> dist(0.025, 0.15);
  for (int k = 0; k < 10; ++k) {
    Pose src{0.05 * random_unit(rng), random_rotation(rng)};
    Pose rcv{src.position + dist(rng) * random_unit(rng), random_rotation(rng)};
    check_central_differences(src, rcv, k % 2 ? CoilType::kHelmholtz : CoilType::kLoop);
  }
}

TEST(Coupling, JacobiansMatchCentralDifferencesNearTheCoilAxis) {
  Pose src;
  Pose rcv;
  rcv.position = Vec3d(1e-9, -2e-9, 0.03);  // on the z coil's axis to 1e-9 m
  rcv.R = exp_so3(Vec3d(0.1, 0.2, -0.3));
  check_central_differences(src, rcv, CoilType::kHelmholtz);
}

TEST(Coupling, AnalyticPoseAndCalibrationJacobiansMatchTheJetPath) {
  std::mt19937_64 rng(21);
  std::uniform_real_distribution<double> dist(0.02, 0.15);
  for (CoilType type : {CoilType::kHelmholtz, CoilType::kLoop, CoilType::kDipole})
    for (int k = 0; k < 15; ++k) {
      const Pose ps{0.05 * random_unit(rng), random_rotation(rng)};
      const Pose pr{ps.position + dist(rng) * random_unit(rng), random_rotation(rng)};
      check_against_oracle(ps, pr, type, 1e-9);
    }
  // At identity and next to the axis too.
  check_against_oracle(Pose{}, Pose{Vec3d(1e-9, -2e-9, 0.03), exp_so3(Vec3d(0.1, 0.2, -0.3))}, CoilType::kHelmholtz, 1e-8);
}

TEST(Coupling, ConventionsAxesAsColumnsAndPositiveMoment) {
  // A z-coil at the origin, receiver straight above with identity axes: the field is
  // along +z (positive current, moment +z), read on the receiver's third axis.
  SensorModel m = trixial_model(CoilType::kHelmholtz);
  for (auto& c : m.coils) c.offset.setZero();
  const EmitterCoils src = EmitterCoils::of(m);
  const ReceiverAxes rcv = ReceiverAxes::of(m, {});
  const CouplingMatrix<double> C = coupling<double>(src, rcv, Vec3d::Zero(), Mat3d::Identity(),
                                                    Vec3d(0, 0, 0.05), Mat3d::Identity(),
                                                    FieldModel::kExact);
  EXPECT_GT(C(2, 2), 0);
  EXPECT_NEAR(C(0, 2), 0, 1e-20);
  // Receiver rotated 90 deg about z: its x axis is the outer y axis (R columns).
  Mat3d R;
  R << 0, -1, 0, 1, 0, 0, 0, 0, 1;
  const CouplingMatrix<double> C2 = coupling<double>(src, rcv, Vec3d::Zero(), Mat3d::Identity(),
                                                     Vec3d(0.05, 0, 0), R, FieldModel::kExact);
  // The x coil's field at +x is along +x, i.e. along the receiver's -y axis.
  EXPECT_LT(C2(1, 0), 0);
  EXPECT_NEAR(C2(0, 0), 0, 1e-20);
}


// The filters' re-projection (one polar Newton step) equals the SVD projection to
// round-off on products of rotations, and hands anything else to the SVD.
TEST(Rotation, NearRotationProjectionMatchesTheSvdProjection) {
  std::mt19937_64 rng(11);
  std::normal_distribution<double> g(0.0, 1.0);
  Mat3d R = Mat3d::Identity();
  for (int k = 0; k < 2000; ++k) {
    const Mat3d M = exp_so3(Vec3d(0.3 * g(rng), 0.3 * g(rng), 0.3 * g(rng))) * R;
    const Mat3d fast = project_near_rotation(M), svd = project_to_so3(M);
    ASSERT_LT((fast - svd).cwiseAbs().maxCoeff(), 1e-15) << k;
    ASSERT_LT((fast.transpose() * fast - Mat3d::Identity()).cwiseAbs().maxCoeff(), 1e-15) << k;
    R = fast;  // as the filter chains them
  }
  Mat3d skewed = R;
  skewed(0, 1) += 1e-3;  // far from a rotation: the SVD's answer
  EXPECT_LT((project_near_rotation(skewed) - project_to_so3(skewed)).cwiseAbs().maxCoeff(), 1e-15);
  Mat3d reflection = R;
  reflection.col(2) *= -1.0;
  EXPECT_LT((project_near_rotation(reflection) - project_to_so3(reflection)).cwiseAbs().maxCoeff(), 1e-15);
}
