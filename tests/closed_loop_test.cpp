// Closed-loop sensors: the network physics against a brute-force evaluation, the joint
// solver's fixed point, and the accuracy with and without the model.
#include <gtest/gtest.h>

#include "acquisition/coupling_simulator.h"
#include "acquisition/demodulator.h"
#include "acquisition/recording_simulator.h"
#include "estimation/crb.h"
#include "estimation/metrics.h"
#include "io/helmet_presets.h"
#include "network/localize.h"
#include "physics/closed_loop.h"
#include "test_util.h"

using namespace opmloc;

namespace {

Layout with_feedback(Layout L, Feedback f) {
  L.default_model.feedback = f;
  for (int i = 0; i < L.num_sensors(); ++i) L.model_mut(EmitterRef::of(SensorIndex(i))).feedback = f;
  return L;
}

// The stated equations iterated as they read: z_i <- b_i + sum_{k != i, j} W_ik u_k,
// u_k = -pinv(S_k) z_k, each sensor's coupling computed directly (no stacked operator).
std::vector<Eigen::MatrixXd> brute_force(const Layout& L, int emitter, int coil) {
  const int N = L.num_sensors();
  const auto& S = L.sensors();
  auto unit = [](Element e) {
    e.gains.assign(e.model.n(), 1.0);
    return e;
  };
  std::vector<Eigen::VectorXd> b(N), z(N), u(N);
  std::vector<Eigen::MatrixXd> P(N);
  for (int i = 0; i < N; ++i) {
    if (i == emitter) continue;
    b[i] = element_coupling(S[emitter], unit(S[i]), FieldModel::kExact).col(coil);
    z[i] = b[i];
    const Eigen::MatrixXd Si = self_coupling(EmitterCoils::of(S[i].model), ReceiverAxes::of(S[i].model, {}), FieldModel::kExact);
    P[i] = Si.completeOrthogonalDecomposition().pseudoInverse();
  }
  for (int it = 0; it < 200; ++it) {
    for (int k = 0; k < N; ++k)
      if (k != emitter) u[k] = -P[k] * z[k];
    double change = 0;
    for (int i = 0; i < N; ++i) {
      if (i == emitter) continue;
      Eigen::VectorXd zi = b[i];
      for (int k = 0; k < N; ++k)
        if (k != i && k != emitter) zi += element_coupling(S[k], unit(S[i]), FieldModel::kExact) * u[k];
      change = std::max(change, (zi - z[i]).norm() / zi.norm());
      z[i] = zi;
    }
    if (change < 1e-15) break;
  }
  std::vector<Eigen::MatrixXd> out(N);
  for (int i = 0; i < N; ++i)
    if (i != emitter) out[i] = z[i].cwiseProduct(Eigen::Map<const Eigen::VectorXd>(S[i].gains.data(), S[i].gains.size()));
  return out;
}

}  // namespace

TEST(ClosedLoop, NetworkCouplingsMatchABruteForceFixedPointIteration) {
  Layout truth = with_feedback(perturb_layout(helmet_preset("adult16"), 0.004, 0.1, 4), Feedback::kClosedLoop);
  truth.gains_mut(SensorIndex(3)) = {1.02, 0.97, 1.01};  // gains enter the reading, not the loop
  const CouplingSet C = simulate_couplings(truth, CouplingSimOptions{});
  double worst = 0, crosstalk = 0;
  const Layout open = with_feedback(truth, Feedback::kOpenLoop);
  for (int emitter : {0, 7, 15})
    for (int coil = 0; coil < 3; ++coil) {
      const auto z = brute_force(truth, emitter, coil);
      for (const auto& m : C.measurements) {
        if (m.source_ref.index != emitter) continue;
        const Eigen::VectorXd ours = m.coupling.col(coil);
        worst = std::max(worst, (ours - z[m.receiver_ref.value]).norm() / ours.norm());
        const Eigen::VectorXd o = element_coupling(open.sensors()[emitter], open.sensors()[m.receiver_ref.value],
                                                   FieldModel::kExact).col(coil);
        crosstalk = std::max(crosstalk, (ours - o).norm() / o.norm());
      }
    }
  std::printf("[ closed loop ] worst relative difference to the brute-force iteration %.2g; crosstalk up to %.2f %%\n",
              worst, 100 * crosstalk);
  EXPECT_LE(worst, 1e-9);
  EXPECT_GE(crosstalk, 1e-3);  // the feedback is there
}

TEST(ClosedLoop, JointSolverConvergesToTheExactSolutionOnNoiseFreeCouplings) {
  const Layout nominal = with_feedback(helmet_preset("adult32"), Feedback::kClosedLoop);
  const Layout truth = perturb_layout(nominal, 0.004, 8.0 * kPi / 180, 21);
  const PosesFile P = localize(nominal, simulate_couplings(truth, CouplingSimOptions{}));
  const ShapeError e = shape_error(P.sensors, truth);
  std::printf("[ closed loop ] noise-free: %.2g m, %.2g rad from the truth\n", e.rms_position, e.rms_orientation);
  EXPECT_EQ(e.sensors, 32);
  EXPECT_LE(e.rms_position, 1e-9);
  EXPECT_LE(e.rms_orientation, 1e-7);
}

TEST(ClosedLoop, JointErrorIsAtTheBoundWithTheModelAndWellAboveWithout) {
  const Layout nominal = with_feedback(helmet_preset("adult32"), Feedback::kClosedLoop);
  const Layout nominal_open = with_feedback(nominal, Feedback::kOpenLoop);
  double s_closed = 0, s_open = 0;
  const int draws = 4;
  for (int k = 0; k < draws; ++k) {
    const Layout truth = perturb_layout(nominal, 0.004, 8.0 * kPi / 180, 30 + k);
    CouplingSimOptions o;
    o.noise_density = 200e-15;
    o.window = 0.5;
    o.seed = 60 + k;
    const CouplingSet C = simulate_couplings(truth, o);
    const double crb = layout_crb(truth, test::crb_options(200e-15, 0.5)).rms_position;
    s_closed += std::pow(shape_error(localize(nominal, C).sensors, truth).rms_position / crb, 2) / draws;
    s_open += std::pow(shape_error(localize(nominal_open, C).sensors, truth).rms_position / crb, 2) / draws;
  }
  std::printf("[ closed loop ] RMS error / CRB over %d draws: %.2f with the model, %.2f ignoring the feedback\n", draws,
              std::sqrt(s_closed), std::sqrt(s_open));
  EXPECT_LE(std::sqrt(s_closed), 1.3);
  EXPECT_GE(std::sqrt(s_open), 1.6);
}

TEST(ClosedLoop, RecordingOfAClosedLoopArrayDemodulatesToTheNetworkCouplings) {
  const Layout truth = with_feedback(perturb_layout(helmet_preset("adult16"), 0.004, 0.1, 9), Feedback::kClosedLoop);
  RecordingSimOptions o;
  o.ambient = "shielded";
  o.seed = 3;
  const SimulatedRecording rec = simulate_recording(truth, o);
  const CouplingSet C = demodulate(rec.info, rec.samples);
  const CouplingSet exact = simulate_couplings(truth, CouplingSimOptions{});
  std::map<std::pair<std::string, std::string>, Eigen::MatrixXd> ref;
  for (const auto& m : exact.measurements) ref[{m.source, m.receiver}] = m.coupling;
  double s2 = 0;
  int n = 0;
  for (const auto& m : C.measurements) {
    const Eigen::MatrixXd& x = ref.at({m.source, m.receiver});
    for (int q = 0; q < m.coupling.size(); ++q) {
      const double z = (m.coupling(q / 3, q % 3) - x(q / 3, q % 3)) / std::sqrt(m.covariance(q, q));
      s2 += z * z;
      ++n;
    }
  }
  std::printf("[ closed loop ] recording: z rms %.3f against the closed-loop couplings\n", std::sqrt(s2 / n));
  EXPECT_GE(std::sqrt(s2 / n), 0.8);
  EXPECT_LE(std::sqrt(s2 / n), 1.2);
}
