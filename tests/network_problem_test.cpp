// NetworkProblem: the information matrix that the covariance, the bound and the
// diagnostics use against the Ceres problem that the solver minimises.
#include <gtest/gtest.h>

#include <functional>
#include <random>
#include <string>

#include "acquisition/coupling_simulator.h"
#include "estimation/covariance.h"
#include "estimation/joint_solver.h"
#include "diagnosis/polarity.h"
#include "estimation/network_problem.h"
#include "io/helmet_presets.h"
#include "test_util.h"

using namespace opmloc;
using opmloc::test::datasheet;

namespace {

struct Case {
  Layout nominal;
  CouplingSet couplings;
};

Case calibrated_case(std::uint64_t seed) {
  Case c;
  c.nominal = helmet_preset("adult8");
  set_tolerances(&c.nominal, datasheet());
  const Layout truth = miscalibrate(perturb_layout(c.nominal, 0.004, 0.1, seed), datasheet(), seed + 1);
  CouplingSimOptions o;
  o.noise_density = 200e-15;
  o.window = 0.5;
  o.seed = seed + 2;
  c.couplings = simulate_couplings(truth, o);
  for (auto& m : c.couplings.measurements) m.frequency = {18.0, 42.0, 78.0};  // the chain curvature is estimated
  return c;
}

// A state away from the nominal one in every block, so that no Jacobian is at a special point.
NetworkState perturbed_state(const Layout& L, std::uint64_t seed) {
  NetworkState x = NetworkState::nominal(L);
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> n01;
  for (auto& p : x.pose) {
    Vec6d d;
    for (int k = 0; k < 6; ++k) d(k) = (k < 3 ? 1e-3 : 1e-2) * n01(rng);
    p = pose_plus(p, d);
  }
  for (auto& c : x.calib)
    for (int k = 0; k < c.size(); ++k) c(k) = 0.02 * n01(rng);
  x.chain = Eigen::VectorXd::Constant(1, 3e-7);
  return x;
}

double relative_difference(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B) {
  // Scaled to unit diagonal (metres against radians against relative gains).
  const Eigen::VectorXd d = A.diagonal().cwiseMax(1e-300).cwiseSqrt().cwiseInverse();
  const Eigen::MatrixXd D = d.asDiagonal() * (A - B) * d.asDiagonal();
  return D.cwiseAbs().maxCoeff();
}

// A calibrated case with its graph, gauge and problem options at a calibration level.
struct Gauged {
  Gauged(std::uint64_t seed, CalibrationLevel level)
      : c(calibrated_case(seed)), G(MeasurementGraph::build(c.nominal, c.couplings)), gauge(choose_gauge(c.nominal, G, std::nullopt)) {
    po.calibration = level;
    po.held = gauge.held;
  }
  Case c;
  MeasurementGraph G;
  Gauge gauge;
  ProblemOptions po;
};

}  // namespace

TEST(NetworkProblem, InformationEqualsTheCeresProblemsJacobianWithCalibrationAndPriors) {
  for (const CalibrationLevel level : {CalibrationLevel::kNone, CalibrationLevel::kGains, CalibrationLevel::kFull}) {
    const Case c = calibrated_case(11);
    const MeasurementGraph G = MeasurementGraph::build(c.nominal, c.couplings);
    ProblemOptions po;
    po.calibration = level;
    po.held = SensorIndex(0);
    po.distances.push_back(DistancePrior{SensorIndex(1), SensorIndex(5), 0.1, 1e-4});
    const NetworkProblem P(c.nominal, G, po);
    const NetworkState x = perturbed_state(c.nominal, 12);
    const Eigen::MatrixXd F = P.information(x), Fc = P.ceres_information(x);
    ASSERT_EQ(F.rows(), P.index().dimension());
    ASSERT_EQ(Fc.rows(), F.rows()) << "every free component is a column of the Ceres Jacobian";
    EXPECT_GT(P.index().num_chain(), 0);
    EXPECT_LT(relative_difference(F, Fc), 1e-9) << "calibration level " << static_cast<int>(level);
  }
}

namespace {

// x (-) y in the index's tangent order (poses: position and left rotation; the rest additive).
Eigen::VectorXd tangent_difference(const ParameterIndex& ix, const NetworkState& x, const NetworkState& y) {
  Eigen::VectorXd d = Eigen::VectorXd::Zero(ix.dimension());
  for (const ParameterBlock& b : ix.blocks()) {
    Eigen::VectorXd full;
    switch (b.kind) {
      case BlockKind::kPose: full = pose_minus(x.pose[b.owner], y.pose[b.owner]); break;
      case BlockKind::kCalibration: full = x.calib[b.owner] - y.calib[b.owner]; break;
      case BlockKind::kChainCurvature: full = x.chain - y.chain; break;
      case BlockKind::kReceiverCurvature:
        full = Eigen::VectorXd::Constant(1, x.receiver_curvature[b.owner] - y.receiver_curvature[b.owner]);
        break;
      default: ADD_FAILURE() << "unexpected block " << to_string(b.kind); return d;
    }
    for (size_t k = 0; k < b.components.size(); ++k)
      if (b.components[k] >= 0) d(b.components[k]) = full(static_cast<Eigen::Index>(k));
  }
  return d;
}

}  // namespace

// The statistical stop (a taken or predicted Gauss-Newton step below 0.1 sigma) against
// Ceres' own tolerances run to the end from the same start: the two optima differ by
// less than 0.1 sigma in the information's norm, at every calibration level.
TEST(NetworkProblem, StatisticalStopEndsWithinATenthOfSigmaOfTheConvergedOptimum) {
  for (const CalibrationLevel level : {CalibrationLevel::kNone, CalibrationLevel::kGains, CalibrationLevel::kFull}) {
    for (std::uint64_t seed : {21u, 22u}) {
      const Case c = calibrated_case(seed);
      const MeasurementGraph G = MeasurementGraph::build(c.nominal, c.couplings);
      ProblemOptions po;
      po.calibration = level;
      po.held = SensorIndex(0);
      const NetworkProblem P(c.nominal, G, po);
      NetworkState stopped = perturbed_state(c.nominal, seed + 5);
      NetworkState converged = stopped;
      SolveOptions so;
      const SolveReport a = P.solve(&stopped, so);
      so.statistical_stop = false;
      const SolveReport b = P.solve(&converged, so);
      ASSERT_TRUE(a.usable && b.usable);
      EXPECT_LE(a.iterations, b.iterations);
      const Eigen::VectorXd d = tangent_difference(P.index(), stopped, converged);
      const double mahalanobis = std::sqrt(d.dot(P.information(converged) * d));
      EXPECT_LT(mahalanobis, 0.1) << "level " << static_cast<int>(level) << " seed " << seed << ": "
                                  << a.termination << " after " << a.iterations << " vs " << b.iterations;
      EXPECT_NEAR(a.final_cost, b.final_cost, 0.5 * 0.1 * 0.1 + 1e-9 * b.final_cost);
    }
  }
}

namespace {

// J^T J + I for rows that each touch the kept columns and at most one group.
Eigen::MatrixXd grouped_information(const std::vector<std::vector<int>>& groups, int n, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> n01;
  std::vector<int> group_of(n, -1);
  for (size_t g = 0; g < groups.size(); ++g)
    for (int i : groups[g]) group_of[i] = static_cast<int>(g);
  Eigen::MatrixXd F = Eigen::MatrixXd::Identity(n, n);
  for (int row = 0; row < 4 * n; ++row) {
    const int g = row % static_cast<int>(groups.size());
    Eigen::VectorXd j = Eigen::VectorXd::Zero(n);
    for (int i = 0; i < n; ++i)
      if (group_of[i] < 0 || group_of[i] == g) j(i) = n01(rng) * (1.0 + i % 3);  // unequal scales
    F += j * j.transpose();
  }
  return F;
}

}  // namespace

TEST(NetworkProblem, PartitionedInverseEqualsTheDenseInverseForDecoupledGroups) {
  const int n = 40;
  const std::vector<std::vector<int>> groups = {{3, 7, 8}, {0, 20}, {39, 12, 25, 30}, {15}};
  const Eigen::MatrixXd F = grouped_information(groups, n, 5);
  ASSERT_TRUE(groups_decoupled(F, groups));
  const Eigen::MatrixXd S = F.inverse();
  PartitionedInverse P;
  double rcond = 0;
  ASSERT_TRUE(partitioned_spd_inverse(F, groups, &P, &rcond));
  EXPECT_GT(rcond, 1e-8);
  const double scale = S.cwiseAbs().maxCoeff();
  EXPECT_LT((P.kept_block - S(P.kept, P.kept)).cwiseAbs().maxCoeff(), 1e-12 * scale);
  for (size_t g = 0; g < groups.size(); ++g) {
    EXPECT_LT((P.cross[g] - S(P.kept, groups[g])).cwiseAbs().maxCoeff(), 1e-12 * scale) << g;
    EXPECT_LT((P.group_block[g] - S(groups[g], groups[g])).cwiseAbs().maxCoeff(), 1e-12 * scale) << g;
  }
  Eigen::VectorXd g(n);
  for (int k = 0; k < n; ++k) g(k) = std::sin(1.0 + k);
  const Eigen::VectorXd want = S * g;
  EXPECT_LT((partitioned_solve(P, g) - want).cwiseAbs().maxCoeff(), 1e-12 * want.cwiseAbs().maxCoeff()) << "F^-1 g";
  Eigen::MatrixXd coupled = F;
  coupled(3, 20) = coupled(20, 3) = 1e-3;  // groups 0 and 1 meet
  EXPECT_FALSE(groups_decoupled(coupled, groups));
  Eigen::MatrixXd indefinite = F;
  indefinite(15, 15) = -1.0;  // a group's block not positive definite
  EXPECT_FALSE(partitioned_spd_inverse(indefinite, groups, &P, &rcond));
}

// The covariance of a calibrated helmet, partitioned by receivers, against the dense
// inverse: every pose and calibration block and the diagonal, in the fit-to-nominal gauge.
TEST(NetworkProblem, PartitionedCovarianceEqualsTheDenseOneWithCalibration) {
  for (const CalibrationLevel level : {CalibrationLevel::kGains, CalibrationLevel::kFull}) {
    const Gauged s(31, level);
    const NetworkState x = perturbed_state(s.c.nominal, 32);
    const NetworkCovariance part(s.c.nominal, s.G, s.po, x, s.gauge, true), dense(s.c.nominal, s.G, s.po, x, s.gauge, false);
    ASSERT_TRUE(part.partitioned());
    ASSERT_FALSE(dense.partitioned());
    const Eigen::VectorXd dp = part.unprojected_diagonal(), dd = dense.unprojected_diagonal();
    EXPECT_LT(((dp - dd).array() / dd.array()).abs().maxCoeff(), 1e-9);
    for (int i = 0; i < s.c.nominal.num_sensors(); ++i) {
      const Eigen::MatrixXd a = part.pose_and_calibration(SensorIndex(i)), b = dense.pose_and_calibration(SensorIndex(i));
      ASSERT_EQ(a.rows(), b.rows());
      Eigen::VectorXd d = b.diagonal();  // unit-diagonal scaling; held rows (zero) compared as they are
      for (int k = 0; k < d.size(); ++k) d(k) = d(k) > 0 ? 1.0 / std::sqrt(d(k)) : 1.0;
      EXPECT_LT((d.asDiagonal() * (a - b) * d.asDiagonal()).cwiseAbs().maxCoeff(), 1e-9)
          << "sensor " << i << " level " << static_cast<int>(level);
    }
  }
}

// The covariance's F^-1 g (refine's Gauss-Newton step), partitioned by receivers and
// dense, against a direct solve of the information at the same point.
TEST(NetworkProblem, CovarianceSolveEqualsTheInformationsInversePartitionedOrDense) {
  for (const CalibrationLevel level : {CalibrationLevel::kNone, CalibrationLevel::kFull}) {
    const Gauged s(41, level);
    const NetworkState x = perturbed_state(s.c.nominal, 42);
    const NetworkProblem P(s.c.nominal, s.G, s.po);
    const Eigen::MatrixXd F = P.information(x);
    std::mt19937_64 rng(43);
    std::normal_distribution<double> n01;
    Eigen::VectorXd g(F.rows());
    for (int k = 0; k < g.size(); ++k) g(k) = n01(rng) * std::sqrt(F(k, k));
    const Eigen::VectorXd want = F.ldlt().solve(g);
    for (const bool partition : {true, false}) {
      const NetworkCovariance cov(s.c.nominal, s.G, s.po, x, s.gauge, partition);
      ASSERT_TRUE(cov.inverted_whole());
      EXPECT_EQ(cov.partitioned(), partition && level != CalibrationLevel::kNone);
      const Eigen::VectorXd got = cov.solve(g);
      // In the information's norm, relative to the step's own length.
      const Eigen::VectorXd e = got - want;
      EXPECT_LT(std::sqrt(e.dot(F * e) / want.dot(F * want)), 1e-8) << "level " << static_cast<int>(level) << " partition " << partition;
    }
  }
}

// A solve handed over to refine() (one factorization fewer) against the statistical stop
// of Ceres alone, from the same start: the same optimum within 2e-2 sigma in the
// information's norm (the stop's own tolerance) and the same cost, with fewer Ceres
// iterations; also under a robust loss with a distance prior.
TEST(NetworkProblem, RefineFinishesAHandedOverSolveAtTheSameOptimum) {
  for (const CalibrationLevel level : {CalibrationLevel::kNone, CalibrationLevel::kFull}) {
    for (std::uint64_t seed : {51u, 52u, 53u}) {
      Gauged s(seed, level);
      if (seed == 53u) {  // a robust loss and a distance prior: the step is an IRLS one
        s.po.loss = Loss::student_t(4);
        const double d15 = (s.c.nominal.sensor(SensorIndex(1)).pose.position - s.c.nominal.sensor(SensorIndex(5)).pose.position).norm();
        s.po.distances.push_back(DistancePrior{SensorIndex(1), SensorIndex(5), d15, 1e-4});
      }
      const Case& c = s.c;
      const MeasurementGraph& G = s.G;
      const ProblemOptions& po = s.po;
      const NetworkProblem P(c.nominal, G, po);
      NetworkState handed = perturbed_state(c.nominal, seed + 5);
      NetworkState alone = handed;
      SolveOptions so;
      const SolveReport b = P.solve(&alone, so);
      // The robust case converges too slowly for the hand-over rule: refine from where
      // Ceres is one iteration short instead.
      const bool robust = po.loss.robust();
      if (robust) so.max_iterations = std::max(1, b.iterations - 1);
      else so.hand_over_cost_change = 1e3;
      const SolveReport a = P.solve(&handed, so);
      ASSERT_TRUE(a.usable && b.usable);
      ASSERT_TRUE(a.handed_over || robust) << a.termination;
      EXPECT_LT(a.iterations, b.iterations);
      const NetworkCovariance cov(c.nominal, G, po, handed, s.gauge);
      const RefineReport r = P.refine(&handed, [&](const Eigen::VectorXd& g) { return cov.solve(g); }, 5, 2);
      ASSERT_TRUE(r.converged) << "predicted decrease " << r.predicted_decrease;
      EXPECT_LE(r.cost_after, r.cost_before);
      EXPECT_LT(r.predicted_decrease, 1e-4);
      const Eigen::VectorXd d = tangent_difference(P.index(), handed, alone);
      const double mahalanobis = std::sqrt(d.dot(P.information(alone) * d));
      // The stop leaves a step of predicted decrease < 1e-4: at most sqrt(2e-4) = 0.014 sigma.
      EXPECT_LT(mahalanobis, 2e-2) << "level " << static_cast<int>(level) << " seed " << seed << " after " << r.steps << " steps";
      EXPECT_NEAR(r.cost_after, b.final_cost, 1e-4 + 1e-9 * b.final_cost);
    }
  }
}

// A step that raises the cost (here: the second Newton step overshoots, doubled) is
// undone and the steps before it are kept: the caller inverts again from there
// (joint_solver.cpp, finish_handed_over) instead of starting over from the hand-over.
TEST(NetworkProblem, RefineUndoesAStepThatRaisesTheCostAndKeepsTheOnesBefore) {
  Gauged s(51u, CalibrationLevel::kNone);
  const NetworkProblem P(s.c.nominal, s.G, s.po);
  NetworkState x = perturbed_state(s.c.nominal, 56);
  SolveOptions so;
  so.hand_over_cost_change = 1e3;
  P.solve(&x, so);
  const NetworkCovariance cov(s.c.nominal, s.G, s.po, x, s.gauge);
  NetworkState good = x;
  const RefineReport exact = P.refine(&good, [&](const Eigen::VectorXd& g) { return cov.solve(g); }, 1, 2);
  ASSERT_EQ(exact.steps, 1);
  int calls = 0;
  const RefineReport r = P.refine(&x, [&](const Eigen::VectorXd& g) {
    const Eigen::VectorXd d = cov.solve(g);
    return ++calls == 1 ? d : Eigen::VectorXd(3.0 * d + Eigen::VectorXd::Constant(d.size(), 1e-3));
  }, 5, 2);
  EXPECT_FALSE(r.converged);
  EXPECT_EQ(r.steps, 1);
  EXPECT_LT(r.cost_after, r.cost_before);
  EXPECT_DOUBLE_EQ(r.cost_after, exact.cost_after);
  const Eigen::VectorXd d = tangent_difference(P.index(), x, good);
  EXPECT_LT(d.cwiseAbs().maxCoeff(), 1e-12);  // x is where the first step led
}

// The whole joint solve with the hand-over (at any size) and without: the same poses
// within a hundredth of their std, the same reported std and statuses.
TEST(NetworkProblem, JointSolveWithHandOverGivesTheSameEstimatesAndStd) {
  const Case c = calibrated_case(61);
  const MeasurementGraph G = MeasurementGraph::build(c.nominal, c.couplings);
  JointOptions with, without;
  with.calibration = without.calibration = CalibrationLevel::kFull;
  with.hand_over_dimension = 0;
  without.hand_over_dimension = -1;
  const JointResult a = solve_joint(c.nominal, G, with), b = solve_joint(c.nominal, G, without);
  EXPECT_NE(a.summary.termination.find("next Gauss-Newton step"), std::string::npos) << a.summary.termination;
  EXPECT_EQ(b.summary.termination.find("next Gauss-Newton step"), std::string::npos) << b.summary.termination;
  ASSERT_EQ(a.sensors.size(), b.sensors.size());
  for (size_t i = 0; i < a.sensors.size(); ++i) {
    EXPECT_EQ(a.sensors[i].status, b.sensors[i].status);
    const Eigen::Vector3d sd = b.sensors[i].covariance.topLeftCorner<3, 3>().diagonal().cwiseSqrt();
    EXPECT_LT(((a.sensors[i].pose.position - b.sensors[i].pose.position).array() / sd.array()).abs().maxCoeff(), 1e-2) << i;
    const Eigen::Vector3d sa = a.sensors[i].covariance.topLeftCorner<3, 3>().diagonal().cwiseSqrt();
    EXPECT_LT(((sa - sd).array() / sd.array()).abs().maxCoeff(), 1e-3) << i;
  }
}

TEST(NetworkProblem, OptionsNamingSensorsTheLayoutDoesNotHaveAreRefusedAtConstruction) {
  const Gauged g(41, CalibrationLevel::kNone);
  const int n = g.c.nominal.num_sensors();
  EXPECT_NO_THROW(NetworkProblem(g.c.nominal, g.G, g.po));
  const auto refused = [&](const std::function<void(ProblemOptions*)>& spoil, const std::string& field) {
    ProblemOptions po = g.po;
    spoil(&po);
    try {
      NetworkProblem P(g.c.nominal, g.G, po);
      ADD_FAILURE() << field << ": accepted";
    } catch (const InputError& e) {
      EXPECT_EQ(std::string(e.what()).rfind(field, 0), 0u) << e.what();
    }
  };
  refused([&](ProblemOptions* o) { o->active.assign(n + 1, true); }, "active");
  refused([&](ProblemOptions* o) { o->held = SensorIndex(n); }, "held");
  refused([&](ProblemOptions* o) { o->head_active.assign(g.c.nominal.num_head_coils() + 1, true); }, "head_active");
  refused([&](ProblemOptions* o) { o->trusted = {SensorIndex(n + 3)}; }, "trusted");
  refused([&](ProblemOptions* o) { o->distances = {{SensorIndex(0), SensorIndex(n), 0.05, 1e-6}}; }, "distances");
}

// Two graphs with the same edges, bit for bit.
void expect_same_edges(const MeasurementGraph& a, const MeasurementGraph& b) {
  ASSERT_EQ(a.size(), b.size());
  EXPECT_EQ(a.unit_weights(), b.unit_weights());
  EXPECT_EQ(a.frequencies(), b.frequencies());
  EXPECT_EQ(a.receiver_curvature_prior(), b.receiver_curvature_prior());
  for (int e = 0; e < a.size(); ++e) {
    const Edge &x = a.edges()[e], &y = b.edges()[e];
    EXPECT_EQ(x.measurement, y.measurement);
    EXPECT_EQ(x.measured, y.measured);
    EXPECT_EQ(x.noise.whitener(), y.noise.whitener());
    EXPECT_EQ(x.frequency, y.frequency);
    EXPECT_EQ(x.unit_weight, y.unit_weight);
  }
}

TEST(NetworkProblem, GraphSubsetEqualsABuildWithTheSameKeep) {
  Case c = calibrated_case(43);
  for (size_t k = 0; k < c.couplings.measurements.size(); k += 7) c.couplings.measurements[k].covariance.resize(0, 0);
  EntryMask mask;
  mask.dead_axis.assign(c.nominal.num_sensors(), {});
  mask.dead_axis[2] = {false, true, false};
  mask.dead_coil.assign(c.nominal.num_sensors(), {});
  mask.dead_coil[5] = {true, true, true};  // every coupling sensor 5 emits is masked whole
  const MeasurementGraph full = MeasurementGraph::build(c.nominal, c.couplings, mask);
  std::mt19937_64 rng(44);
  for (int trial = 0; trial < 3; ++trial) {
    std::vector<bool> keep(c.couplings.measurements.size());
    for (size_t k = 0; k < keep.size(); ++k) keep[k] = (rng() % 4) != 0 && (trial < 2 || k % 7 != 0);
    const MeasurementGraph a = MeasurementGraph::build(c.nominal, c.couplings, mask, keep), b = full.subset(keep);
    expect_same_edges(a, b);
  }
  EXPECT_TRUE(full.unit_weights());
  EXPECT_FALSE(full.subset(std::vector<bool>(c.couplings.measurements.size(), false)).unit_weights());
}

// The repairs of the graph are new graphs built by build()'s rules: masking a built graph
// equals building with the mask, and measurements negated inside the graph (reversals
// undone) equal a build of the negated couplings (covariance D Sigma D).
TEST(MeasurementGraph, RepairsAreBuildsOfTheRepairedData) {
  Case c = calibrated_case(47);
  for (size_t k = 0; k < c.couplings.measurements.size(); k += 5) c.couplings.measurements[k].covariance.resize(0, 0);
  EntryMask mask;
  mask.dead_axis.assign(c.nominal.num_sensors(), {});
  mask.dead_axis[3] = {true, false, false};
  mask.dead_coil.assign(c.nominal.num_sensors(), {});
  mask.dead_coil[1] = {true, true, true};
  const MeasurementGraph raw = MeasurementGraph::build(c.nominal, c.couplings);
  expect_same_edges(raw.masked(mask), MeasurementGraph::build(c.nominal, c.couplings, mask));
  EXPECT_EQ(raw.measurement(raw.edges()[4]).coupling, c.couplings.measurements[4].coupling);
  // Coil 2 of sensor 6 reversed.
  Diagnostic d;
  d.kind = FaultKind::kCoilPolarity;
  d.sensors = {c.nominal.sensors()[6].id};
  d.coil = 2;
  MeasurementGraph rewired = raw.masked(mask);
  undo_reversals({d}, c.nominal, &rewired);
  CouplingSet negated = c.couplings;
  int hit = 0;
  for (Measurement& m : negated.measurements) {
    if (!(m.source_ref == EmitterRef::of(SensorIndex(6)))) continue;
    ++hit;
    m.coupling.col(2) *= -1.0;
    if (m.covariance.size() == 0) continue;
    const int M = static_cast<int>(m.coupling.cols());
    for (int r = 0; r < m.covariance.rows(); ++r)
      if (r % M == 2) {
        m.covariance.row(r) *= -1.0;
        m.covariance.col(r) *= -1.0;
      }
  }
  ASSERT_GT(hit, 0);
  expect_same_edges(rewired, MeasurementGraph::build(c.nominal, negated, mask));
  EXPECT_EQ(rewired.mask().dead_axis[3][0], true);
}
