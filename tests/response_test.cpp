// The acquisition chain: in-phase and quadrature demodulation, the receivers' response
// (low-pass and delay) identified from the phases and corrected, the noise's spectral
// shape, the settling after switches.
#include <gtest/gtest.h>

#include <random>

#include "acquisition/coupling_simulator.h"
#include "acquisition/demodulator.h"
#include "acquisition/recording_simulator.h"
#include "acquisition/response.h"
#include "estimation/crb.h"
#include "estimation/metrics.h"
#include "io/helmet_presets.h"
#include "network/localize.h"

using namespace opmloc;

namespace {

struct Outcome {
  double z_rms = 0, err_p = 0, err_o = 0, chi2 = 0;
  int delays_within = 0, receivers = 0;
  std::string response;
};

Outcome run(std::uint64_t seed, double lo, double hi, double delay, const std::string& protocol = "fdm",
            double carrier = 0) {
  const Layout nominal = helmet_preset("adult32");
  const Layout truth = perturb_layout(nominal, 0.004, 8.0 * kPi / 180, 21 + seed);
  RecordingSimOptions o;
  o.protocol = protocol;
  o.seed = seed;
  o.bandwidth_lo = lo;
  o.bandwidth_hi = hi;
  o.delay = delay;
  o.carrier = carrier;
  const SimulatedRecording rec = simulate_recording(truth, o);
  DemodReport rep;
  const CouplingSet C = demodulate(rec.info, rec.samples, DemodOptions{}, &rep);
  Outcome out;
  out.response = rep.response;
  double s2 = 0;
  int n = 0;
  for (const auto& m : C.measurements) {
    const auto X = element_coupling(truth.element(truth.ref(m.source)), truth.element(truth.ref(m.receiver)), FieldModel::kExact);
    for (int q = 0; q < m.coupling.size(); ++q) {
      const double z = (m.coupling(q / 3, q % 3) - X(q / 3, q % 3)) / std::sqrt(m.covariance(q, q));
      s2 += z * z;
      ++n;
    }
  }
  out.z_rms = std::sqrt(s2 / n);
  for (auto it = C.receivers.begin(); it != C.receivers.end(); ++it) {
    ++out.receivers;
    out.delays_within += std::abs(it.value()["delay_s"].get<double>() - delay) <= 3 * it.value()["delay_std_s"].get<double>();
  }
  const PosesFile P = localize(nominal, C);
  const ShapeError e = shape_error(P.sensors, truth);
  out.err_p = e.rms_position;
  out.err_o = e.rms_orientation;
  out.chi2 = P.summary["chi2_per_dof"].get<double>();
  return out;
}

}  // namespace

TEST(Response, LowPassAndDelayAreIdentifiedAndCorrected) {
  double sp_d = 0, so_d = 0, sp_u = 0, so_u = 0;
  int within = 0, receivers = 0;
  for (std::uint64_t seed : {1, 2, 3}) {
    const Outcome u = run(seed, 0, 0, 0);
    const Outcome d = run(seed, 100, 200, 1.5e-3);
    std::printf("[ response ] seed %lu: undistorted %.1f um / %.4f deg; 100-200 Hz + 1.5 ms: %.1f um / %.4f deg, "
                "chi2/dof %.3f, z rms %.3f; %s\n", seed, u.err_p * 1e6, u.err_o * 180 / kPi, d.err_p * 1e6,
                d.err_o * 180 / kPi, d.chi2, d.z_rms, d.response.c_str());
    EXPECT_GE(d.z_rms, 0.7);
    EXPECT_LE(d.z_rms, 1.4);
    EXPECT_LE(d.chi2, 1.5);
    sp_d += d.err_p * d.err_p;
    so_d += d.err_o * d.err_o;
    sp_u += u.err_p * u.err_p;
    so_u += u.err_o * u.err_o;
    within += d.delays_within;
    receivers += d.receivers;
  }
  std::printf("[ response ] RMS over the draws: distorted / undistorted %.2f (positions), %.2f (orientations); "
              "delays within 3 sigma: %d / %d\n", std::sqrt(sp_d / sp_u), std::sqrt(so_d / so_u), within, receivers);
  EXPECT_LE(std::sqrt(sp_d / sp_u), 1.3);
  EXPECT_LE(std::sqrt(so_d / so_u), 1.3);
  EXPECT_GE(within, 0.99 * receivers);
}

TEST(Response, PureDelayIsCorrectedWithoutInventingALowPass) {
  const Outcome d = run(4, 0, 0, 1e-3);
  EXPECT_NE(d.response.find("low-pass detected on 0 of"), std::string::npos) << d.response;
  EXPECT_GE(d.delays_within, d.receivers - 1);
  EXPECT_LE(d.chi2, 1.1);
}

TEST(Response, OneCarrierCannotSeparateBandwidthFromDelayAndSaysSo) {
  const Outcome d = run(5, 100, 200, 1.5e-3, "tdm", 30.0);
  EXPECT_NE(d.response.find("one drive frequency"), std::string::npos) << d.response;
  // Phases are corrected as a delay: the in-phase amplitude is not rotated away.
  EXPECT_LE(d.err_p, 5e-3);
}

TEST(Response, FitRecoversSyntheticPhasesWithinTheirStd) {
  std::map<std::string, std::map<double, PhaseSums>> data;
  std::mt19937_64 rng(7);
  std::normal_distribution<double> g;
  const double tau = 1.2e-3, fc[4] = {90, 130, 160, 210};
  const std::string ids[4] = {"R0", "R1", "R2", "R3"};
  for (int r = 0; r < 4; ++r)
    for (double f : {18.0, 22.0, 42.0, 54.0, 78.0, 90.0}) {
      const double lag = 2 * kPi * f * tau + std::atan(f / fc[r]), gain = 1 / std::hypot(1.0, f / fc[r]);
      for (int k = 0; k < 20; ++k) {
        const double c = (k % 2 ? 1 : -1) * 2e-10 * gain, s = 2e-13;
        data[ids[r]][f].add(c * std::cos(lag) + s * g(rng), c * std::sin(lag) + s * g(rng), 1 / (s * s));
      }
    }
  const ResponseEstimate e = estimate_response(data, 1e-3, 2000);
  ASSERT_TRUE(e.estimated);
  for (int r = 0; r < 4; ++r) {
    const ReceiverResponse& rr = e.receivers.at(ids[r]);
    EXPECT_NEAR(rr.delay, tau, 4 * rr.delay_std) << r;
    EXPECT_NEAR(rr.nu, 1 / fc[r], 4 * rr.nu_std + 1e-6) << r;
    EXPECT_TRUE(rr.fits) << r;
    EXPECT_EQ(rr.identified, "bandwidth+delay");
  }
}

TEST(Response, NoiseShapeKeepsLowCarrierSigmasHonestUnderOneOverFNoise) {
  const Layout truth = perturb_layout(helmet_preset("adult16"), 0.004, 0.1, 3);
  RecordingSimOptions o;
  o.corner_frequency = 10.0;  // strong 1/f: the 18 Hz carrier sees 1.6x the broadband PSD
  o.ambient = "shielded";
  o.seed = 8;
  const SimulatedRecording rec = simulate_recording(truth, o);
  const CouplingSet C = demodulate(rec.info, rec.samples);
  double s2[3] = {0, 0, 0};
  int n[3] = {0, 0, 0};
  for (const auto& m : C.measurements) {
    const auto X = element_coupling(truth.element(truth.ref(m.source)), truth.element(truth.ref(m.receiver)), FieldModel::kExact);
    for (int q = 0; q < 9; ++q) {
      const double z = (m.coupling(q / 3, q % 3) - X(q / 3, q % 3)) / std::sqrt(m.covariance(q, q));
      s2[q % 3] += z * z;
      ++n[q % 3];
    }
  }
  for (int j = 0; j < 3; ++j) {
    std::printf("[ noise shape ] coil %d (lowest carrier first): z rms %.3f\n", j, std::sqrt(s2[j] / n[j]));
    EXPECT_GE(std::sqrt(s2[j] / n[j]), 0.9);
    EXPECT_LE(std::sqrt(s2[j] / n[j]), 1.1);
  }
}
