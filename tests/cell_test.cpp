// The vapour cell (issue 27): the cell average against a brute-force average over its
// points, the far rule within its bound, the Jacobians against the Jet path and central
// differences, the layout key, MNE's reference cells, and a seeded helmet Monte-Carlo.
#include <gtest/gtest.h>

#include <ceres/jet.h>

#include <fstream>
#include <sstream>

#include "acquisition/coupling_simulator.h"
#include "io/layout_json.h"
#include "estimation/crb.h"
#include "estimation/metrics.h"
#include "io/helmet_presets.h"
#include "network/localize.h"
#include "physics/cell.h"
#include "physics/coupling_jacobian.h"
#include "test_util.h"

using namespace opmloc;
using opmloc::test::random_rotation;
using opmloc::test::random_unit;

namespace {

SensorModel triaxial(std::shared_ptr<const Cell> cell, CoilType type = CoilType::kHelmholtz) {
  SensorModel m;
  m.measure_axes = {Vec3d::UnitX(), Vec3d::UnitY(), Vec3d::UnitZ()};
  for (int k = 0; k < 3; ++k) {
    Coil c;
    c.type = type;
    c.axis = Vec3d::Unit(k);
    c.radius = 0.005;
    c.moment = 1.57e-7;
    c.offset = Vec3d(0.0003 * k, -0.0002, 0.0001);
    m.coils.push_back(c);
  }
  m.cell = std::move(cell);
  return m;
}

// An irregular cell: 7 points with unequal weights, off-centre centroid.
std::shared_ptr<const Cell> irregular_cell() {
  std::vector<Vec3d> p = {{0.0011, 0.0002, -0.0003}, {-0.0009, 0.0004, 0.0001}, {0.0002, -0.0012, 0.0005},
                          {0.0, 0.0, 0.0008},         {0.0004, 0.0006, -0.0010}, {-0.0013, -0.0002, -0.0004},
                          {0.0007, -0.0005, 0.0002}};
  return make_cell(p, {1.0, 2.0, 0.5, 1.5, 1.0, 0.7, 1.3});
}

// The brute-force cell average: the point-cell coupling with the receiver's centre moved
// to each point in turn, weighted.
CouplingMatrix<double> brute_force(const SensorModel& src, const SensorModel& rcv, const Pose& ps, const Pose& pr) {
  SensorModel point = rcv;
  point.cell = nullptr;
  const Cell& cell = *rcv.cell;
  CouplingMatrix<double> C = CouplingMatrix<double>::Zero(rcv.n(), src.m());
  for (int k = 0; k < cell.exact.size(); ++k) {
    const Pose at{pr.position + pr.R * cell.exact.points[k], pr.R};
    C += cell.exact.weights[k] * model_coupling(src, point, {}, ps, at, FieldModel::kExact);
  }
  return C;
}

double rel(const CouplingMatrix<double>& a, const CouplingMatrix<double>& b) {
  return (a - b).norm() / b.norm();
}

}  // namespace

TEST(Cell, ForwardModelEqualsBruteForceAverageOverItsPoints) {
  std::mt19937_64 rng(27);
  std::uniform_real_distribution<double> dist(0.012, 0.12);
  double worst = 0;
  for (const auto& cell : {mne_reference_cell(8101), mne_reference_cell(8001), mne_reference_cell(8201), irregular_cell()}) {
    const SensorModel m = triaxial(cell);
    for (int k = 0; k < 40; ++k) {
      const Pose ps{0.05 * random_unit(rng), random_rotation(rng)};
      const Pose pr{ps.position + dist(rng) * random_unit(rng), random_rotation(rng)};
      const CouplingMatrix<double> ref = brute_force(m, m, ps, pr);
      const ReceiverAxes exact = ReceiverAxes::physical(m, {});
      const CouplingMatrix<double> C = coupling<double>(EmitterCoils::of(m), exact, ps.position, ps.R, pr.position,
                                                        pr.R, FieldModel::kExact);
      CouplingMatrix<double> Cj;
      CouplingDerivatives D;
      coupling_with_jacobians(EmitterCoils::of(m), exact, ps, pr, FieldModel::kExact, true, &Cj, &D);
      worst = std::max({worst, rel(C, ref), rel(Cj, ref)});
      EXPECT_LE(rel(C, ref), 1e-9);
      EXPECT_LE(rel(Cj, ref), 1e-9);
      // The default (exact near, far rule beyond): within the cell's stated bound.
      const CouplingMatrix<double> A = coupling<double>(EmitterCoils::of(m), ReceiverAxes::of(m, {}), ps.position,
                                                        ps.R, pr.position, pr.R, FieldModel::kExact);
      EXPECT_LE(rel(A, ref), cell->error_bound);
    }
  }
  std::printf("[ cell vs brute force ] worst relative difference %.2e (4 cells x 40 poses)\n", worst);
}

TEST(Cell, SinglePointAtTheCentreIsBitwiseThePointCell) {
  std::mt19937_64 rng(5);
  const SensorModel with = triaxial(make_cell({Vec3d::Zero()}, {3.0}));
  const SensorModel without = triaxial(nullptr);
  for (int k = 0; k < 10; ++k) {
    const Pose ps{0.05 * random_unit(rng), random_rotation(rng)};
    const Pose pr{ps.position + 0.04 * random_unit(rng), random_rotation(rng)};
    CouplingMatrix<double> C1, C2;
    CouplingDerivatives D1, D2;
    coupling_with_jacobians(EmitterCoils::of(with), ReceiverAxes::of(with, {}), ps, pr, FieldModel::kExact, true, &C1, &D1);
    coupling_with_jacobians(EmitterCoils::of(without), ReceiverAxes::of(without, {}), ps, pr, FieldModel::kExact, true,
                            &C2, &D2);
    EXPECT_EQ(C1, C2);
    EXPECT_EQ(D1.rcv_pose, D2.rcv_pose);
    EXPECT_EQ(D1.src_pose, D2.src_pose);
    EXPECT_EQ(D1.coil_rot, D2.coil_rot);
  }
}

TEST(Cell, FarRuleIsWithinItsErrorBoundBeyondItsDistance) {
  std::mt19937_64 rng(11);
  for (int type : {8001, 8101, 8201, 0}) {
    const auto cell = type ? mne_reference_cell(type) : irregular_cell();
    const SensorModel m = triaxial(cell);
    const double r0 = cell->far_distance + m.coils[0].extent();
    double worst = 0;
    for (int k = 0; k < 200; ++k) {
      const double r = r0 * std::exp(std::log(0.2 / r0) * (k % 20) / 19.0);
      const Pose ps{Vec3d::Zero(), random_rotation(rng)};
      const Pose pr{(r + 0.0006) * random_unit(rng), random_rotation(rng)};  // + the largest coil offset
      const CouplingMatrix<double> exact = coupling<double>(EmitterCoils::of(m), ReceiverAxes::physical(m, {}),
                                                            ps.position, ps.R, pr.position, pr.R, FieldModel::kExact);
      const CouplingMatrix<double> fast = coupling<double>(EmitterCoils::of(m), ReceiverAxes::of(m, {}), ps.position,
                                                           ps.R, pr.position, pr.R, FieldModel::kExact);
      for (int j = 0; j < 3; ++j) worst = std::max(worst, (fast.col(j) - exact.col(j)).norm() / exact.col(j).norm());
    }
    std::printf("[ far rule %d ] %d points, exact below %.1f mm from the conductor; worst error beyond %.2e (bound %.0e)\n",
                type, cell->far.size(), 1e3 * cell->far_distance, worst, cell->error_bound);
    EXPECT_LE(worst, cell->error_bound) << type;
    EXPECT_LT(cell->far.size(), cell->exact.size()) << type;
  }
}

namespace {
constexpr int kDim = 6 + 6 + 9 + 9 + 3 + 3;
using JetN = ceres::Jet<double, kDim>;

// The Jet path (generic_coupling, cell included) of every derivative coupling_with_jacobians gives.
void check_against_jets(const SensorModel& m, const ReceiverAxes& rcv, const Pose& ps, const Pose& pr) {
  const EmitterCoils src = EmitterCoils::of(m);
  JetN x[kDim];
  for (int k = 0; k < kDim; ++k) x[k] = JetN(0.0, k);
  auto vec = [&](int o) { return Vec3<JetN>(x[o], x[o + 1], x[o + 2]); };
  std::array<Vec3<JetN>, 3> axis, coil_axis;
  std::array<JetN, 3> gain, scale;
  for (int i = 0; i < 3; ++i) {
    axis[i] = exp_so3(vec(12 + 3 * i)) * rcv.axis[i].cast<JetN>();
    coil_axis[i] = exp_so3(vec(21 + 3 * i)) * src.coil[i].axis.cast<JetN>();
    gain[i] = rcv.gain[i] + x[30 + i];
    scale[i] = src.scale[i] + x[33 + i];
  }
  const CouplingMatrix<JetN> J = generic_coupling<JetN>(
      src, coil_axis, scale, axis, gain, 3, Vec3<JetN>(ps.position.cast<JetN>() + vec(0)),
      Mat3<JetN>(exp_so3(vec(3)) * ps.R.cast<JetN>()), Vec3<JetN>(pr.position.cast<JetN>() + vec(6)),
      Mat3<JetN>(exp_so3(vec(9)) * pr.R.cast<JetN>()), FieldModel::kExact, &rcv);
  CouplingMatrix<double> C;
  CouplingDerivatives D;
  coupling_with_jacobians(src, rcv, ps, pr, FieldModel::kExact, true, &C, &D);
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      const int row = 3 * i + j;
      const auto& v = J(i, j).v;
      const double tol = 1e-9 * v.norm();
      EXPECT_NEAR(C(i, j), J(i, j).a, 1e-12 * std::abs(J(i, j).a) + 1e-30);
      EXPECT_LE((D.src_pose.row(row).transpose() - v.segment<6>(0)).norm(), tol) << "source pose " << row;
      EXPECT_LE((D.rcv_pose.row(row).transpose() - v.segment<6>(6)).norm(), tol) << "receiver pose " << row;
      EXPECT_LE((D.axis_rot.row(row).transpose() - v.segment<3>(12 + 3 * i)).norm(), tol) << "axis " << row;
      EXPECT_LE((D.coil_rot.row(row).transpose() - v.segment<3>(21 + 3 * j)).norm(), tol) << "coil " << row;
      EXPECT_NEAR(D.gain(row), v(30 + i), tol) << "gain " << row;
      EXPECT_NEAR(D.scale(row), v(33 + j), tol) << "scale " << row;
    }
}

// Central differences of the double coupling (pose Jacobians of both ends).
void check_central_differences(const SensorModel& m, const ReceiverAxes& rcv, const Pose& ps, const Pose& pr) {
  const EmitterCoils src = EmitterCoils::of(m);
  CouplingMatrix<double> C;
  CouplingDerivatives D;
  coupling_with_jacobians(src, rcv, ps, pr, FieldModel::kExact, false, &C, &D);
  for (int side = 0; side < 2; ++side)
    for (int k = 0; k < 6; ++k) {
      const double h = k < 3 ? 1e-7 : 1e-6;
      auto at = [&](double sgn) {
        Pose a = ps, b = pr;
        Pose& q = side == 0 ? a : b;
        if (k < 3) q.position(k) += sgn * h;
        else q.R = exp_so3(Vec3d(sgn * h * Vec3d::Unit(k - 3))) * q.R;
        return coupling<double>(src, rcv, a.position, a.R, b.position, b.R, FieldModel::kExact);
      };
      const CouplingMatrix<double> num = (at(1) - at(-1)) / (2 * h);
      const auto& J = side == 0 ? D.src_pose : D.rcv_pose;
      Eigen::VectorXd col(9), nv(9);
      for (int r = 0; r < 9; ++r) {
        col(r) = J(r, k);
        nv(r) = num(r / 3, r % 3);
      }
      EXPECT_LE((col - nv).norm() / col.norm(), 2e-6) << (side ? "receiver " : "source ") << k;
    }
}
}  // namespace

TEST(Cell, JacobiansMatchTheJetPathAndCentralDifferences) {
  std::mt19937_64 rng(9);
  for (const auto& cell : {mne_reference_cell(8101), irregular_cell()}) {
    const SensorModel m = triaxial(cell);
    for (int k = 0; k < 8; ++k) {
      // Near (exact rule) and far (far rule) pairs.
      const double r = k % 2 ? 0.015 : 0.08;
      const Pose ps{0.05 * random_unit(rng), random_rotation(rng)};
      const Pose pr{ps.position + r * random_unit(rng), random_rotation(rng)};
      for (const ReceiverAxes& rcv : {ReceiverAxes::of(m, {1.0, 1.02, 0.97}), ReceiverAxes::physical(m, {1.0, 1.02, 0.97})}) {
        check_against_jets(m, rcv, ps, pr);
        check_central_differences(m, rcv, ps, pr);
      }
    }
  }
}

TEST(Cell, ReferenceCellsAreMneCoilDefAccuratePoints) {
  std::ifstream in("/usr/lib/python3/dist-packages/mne/data/coil_def.dat");
  ASSERT_TRUE(in) << "MNE's coil_def.dat not installed (python3-mne)";
  std::string line;
  int found = 0;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') continue;
    std::istringstream hs(line);
    int cls = 0, id = 0, accuracy = 0, np = 0;
    if (!(hs >> cls >> id >> accuracy >> np)) continue;
    std::vector<Vec3d> p(np);
    std::vector<double> w(np);
    for (int k = 0; k < np && std::getline(in, line); ++k) {
      std::istringstream ps(line);
      ps >> w[k] >> p[k](0) >> p[k](1) >> p[k](2);
    }
    if (accuracy != 2 || (id != 8001 && id != 8002 && id != 8101 && id != 8201)) continue;
    const auto cell = mne_reference_cell(id);
    ASSERT_TRUE(cell) << id;
    ASSERT_EQ(cell->exact.size(), np) << id;
    double sum = 0;
    for (double x : w) sum += x;
    for (int k = 0; k < np; ++k) {
      EXPECT_LE((cell->exact.points[k] - p[k]).norm(), 1e-12) << id << " point " << k;
      EXPECT_NEAR(cell->exact.weights[k], w[k] / sum, 1e-12) << id << " weight " << k;
    }
    EXPECT_EQ(cell->mne_coil_type, id);
    ++found;
  }
  EXPECT_EQ(found, 4);
  EXPECT_FALSE(mne_reference_cell(3012));
}

namespace {
Json cell_layout(const Json& cell) {
  Json j = layout_to_json(helmet_preset("adult4"));
  j["sensor_model"]["cell"] = cell;
  return j;
}
std::string layout_error(const Json& j) {
  try {
    parse_layout(j, "L.json");
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}
}  // namespace

TEST(Cell, LayoutKeyIsParsedNormalizedAndWrittenBack) {
  const Json pts = Json::array({Json::array({0.001, 0.0, 0.0}), Json::array({-0.001, 0.0, 0.0})});
  const Layout L = parse_layout(cell_layout(Json{{"points", pts}, {"weights", {1.0, 3.0}}}), "L.json");
  ASSERT_TRUE(L.sensors()[2].model.cell);
  EXPECT_DOUBLE_EQ(L.sensors()[2].model.cell->exact.weights[1], 0.75);
  const Layout R = parse_layout(layout_to_json(L), "R.json");  // round trip
  ASSERT_TRUE(R.sensors()[0].model.cell);
  EXPECT_EQ(R.sensors()[0].model.cell->exact.points, L.sensors()[0].model.cell->exact.points);
  const Layout M = parse_layout(cell_layout(Json{{"mne_coil_type", 8101}}), "L.json");
  EXPECT_EQ(M.sensors()[0].model.cell->exact.size(), 24);
  // coil_type alone keeps a point cell (earlier layouts mean what they meant).
  Json ct = layout_to_json(helmet_preset("adult4"));
  ct["sensor_model"]["coil_type"] = 8101;
  EXPECT_FALSE(parse_layout(ct, "L.json").sensors()[0].model.cell);
}

TEST(Cell, BadCellIsAnErrorNamingTheKey) {
  const Json p1 = Json::array({Json::array({0.001, 0.0, 0.0})});
  EXPECT_NE(layout_error(cell_layout(Json{{"points", p1}, {"weights", {1.0, 1.0}}})).find(
                "L.json: sensor_model.cell.weights: expected 1 weights"), std::string::npos);
  EXPECT_NE(layout_error(cell_layout(Json{{"points", p1}, {"weights", {0.0}}})).find(
                "sensor_model.cell.weights: the weights must sum"), std::string::npos);
  EXPECT_NE(layout_error(cell_layout(Json{{"points", p1}, {"weights", {-1.0}}})).find(
                "sensor_model.cell.weights[0]: a negative weight"), std::string::npos);
  const Json far = Json::array({Json::array({0.02, 0.0, 0.0})});
  EXPECT_NE(layout_error(cell_layout(Json{{"points", far}, {"weights", {1.0}}})).find(
                "sensor_model.cell.points[0]: a cell point 1 cm or more"), std::string::npos);
  EXPECT_NE(layout_error(cell_layout(Json{{"points", Json::array()}, {"weights", Json::array()}})).find(
                "sensor_model.cell.points: expected 1 to 1000 elements"), std::string::npos);
  EXPECT_NE(layout_error(cell_layout(Json{{"mne_coil_type", 3012}})).find(
                "sensor_model.cell.mne_coil_type: no reference cell"), std::string::npos);
  EXPECT_NE(layout_error(cell_layout(Json{{"mne_coil_type", 8101}, {"points", p1}})).find(
                "sensor_model.cell: give either"), std::string::npos);
  EXPECT_NE(layout_error(cell_layout(Json("8101"))).find("sensor_model.cell: expected an object"), std::string::npos);
}

TEST(Layout, UnknownKeysAreNamedNotSilent) {
  Json j = layout_to_json(helmet_preset("adult4"));
  j["colour"] = "red";
  j["sensor_model"]["cel"] = Json::object();
  j["sensor_model"]["coils"][1]["wire"] = 0.1;
  j["sensors"][2]["note"] = "x";
  const std::vector<std::string> keys = unknown_layout_keys(j);
  const std::vector<std::string> want = {"colour", "sensor_model.cel", "sensor_model.coils[1].wire", "sensors[2].note"};
  EXPECT_EQ(keys, want);
  testing::internal::CaptureStderr();
  parse_layout(j, "L.json");
  const std::string err = testing::internal::GetCapturedStderr();
  EXPECT_NE(err.find("warning: L.json: sensors[2].note: unknown key, ignored"), std::string::npos) << err;
  EXPECT_TRUE(unknown_layout_keys(layout_to_json(helmet_preset("adult4"))).empty());
}

namespace {
Layout with_cell(Layout L, const std::shared_ptr<const Cell>& cell) {
  L.default_model.cell = cell;
  for (int i = 0; i < L.num_sensors(); ++i) L.model_mut(EmitterRef::of(SensorIndex(i))).cell = cell;
  return L;
}
}  // namespace

// The 48-sensor helmet with FieldLine-like (8101) cells, calibration known: localized with
// the cell declared, with it ignored, and its point-cell twin (same poses, same noise).
TEST(Cell, HelmetWithCellsDeclaredIsAsGoodAsItsPointCellTwin) {
  const Layout nominal = helmet_preset("adult48");
  const auto cell = mne_reference_cell(8101);
  const Layout nominal_cell = with_cell(nominal, cell);
  double e_declared = 0, e_ignored = 0, e_twin = 0;
  bool mismatch_declared = false, mismatch_ignored = false;
  const int draws = 2;
  for (int k = 0; k < draws; ++k) {
    const Layout truth = perturb_layout(nominal, 0.004, 8.0 * kPi / 180, 700 + k);
    CouplingSimOptions o;
    o.noise_density = 200e-15;
    o.window = 0.2;
    o.seed = 900 + k;
    const CouplingSet C_cell = simulate_couplings(with_cell(truth, cell), o);
    const CouplingSet C_point = simulate_couplings(truth, o);
    const PosesFile declared = localize(nominal_cell, C_cell);
    const PosesFile ignored = localize(nominal, C_cell);
    const PosesFile twin = localize(nominal, C_point);
    e_declared += std::pow(shape_error(declared.sensors, truth).rms_position, 2) / draws;
    e_ignored += std::pow(shape_error(ignored.sensors, truth).rms_position, 2) / draws;
    e_twin += std::pow(shape_error(twin.sensors, truth).rms_position, 2) / draws;
    mismatch_declared = mismatch_declared || declared.summary.model_mismatch();
    mismatch_ignored = mismatch_ignored || ignored.summary.model_mismatch();
    EXPECT_FALSE(twin.summary.model_mismatch());
  }
  e_declared = std::sqrt(e_declared);
  e_ignored = std::sqrt(e_ignored);
  e_twin = std::sqrt(e_twin);
  const double crb = layout_crb(with_cell(perturb_layout(nominal, 0.004, 8.0 * kPi / 180, 700), cell),
                                test::crb_options(200e-15, 0.2)).rms_position;
  std::printf("[ adult48, 8101 cells ] RMS position error: declared %.2f um, ignored %.2f um, point-cell twin %.2f um "
              "(declared / twin %.3f, ignored / twin %.3f; CRB with cells %.2f um); model_mismatch declared %d, "
              "ignored %d\n",
              1e6 * e_declared, 1e6 * e_ignored, 1e6 * e_twin, e_declared / e_twin, e_ignored / e_twin, 1e6 * crb,
              mismatch_declared, mismatch_ignored);
  EXPECT_LE(e_declared, 1.15 * e_twin);
  EXPECT_FALSE(mismatch_declared);
}

TEST(Layout, UnitsOtherThanSiAreAnErrorNotMisread) {
  Json j = layout_to_json(helmet_preset("adult4"));
  j["units"] = "SI";
  EXPECT_TRUE(unknown_layout_keys(j).empty());
  EXPECT_EQ(layout_error(j), "");
  j["units"] = "mm";
  EXPECT_NE(layout_error(j).find("L.json: units: opmloc reads SI units only"), std::string::npos) << layout_error(j);
}
