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
#include "planning/plan.h"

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
  o.protocol = protocol_from_string(protocol);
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
  for (const auto& [id, r] : C.receivers) {
    ++out.receivers;
    out.delays_within += std::abs(r.delay - delay) <= 3 * r.delay_std;
  }
  const PosesFile P = localize(nominal, C);
  const ShapeError e = shape_error(P.sensors, truth);
  out.err_p = e.rms_position;
  out.err_o = e.rms_orientation;
  out.chi2 = P.summary.joint->chi2_per_dof;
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

namespace {

// z of every demodulated entry against the exact coupling, pooled by carrier band.
struct BandZ {
  double s2[2] = {0, 0};
  int n[2] = {0, 0};
  double rms(int b) const { return std::sqrt(s2[b] / n[b]); }
};

BandZ band_z(const CouplingSet& C, const Layout& truth, double split) {
  BandZ z;
  for (const auto& m : C.measurements) {
    const auto X = element_coupling(truth.element(truth.ref(m.source)), truth.element(truth.ref(m.receiver)), FieldModel::kExact);
    for (int q = 0; q < m.coupling.size(); ++q) {
      const int b = m.frequency[q % 3] < split ? 0 : 1;
      const double e = (m.coupling(q / 3, q % 3) - X(q / 3, q % 3)) / std::sqrt(m.covariance(q, q));
      z.s2[b] += e * e;
      ++z.n[b];
    }
  }
  return z;
}

}  // namespace

// A plan puts a carrier on nearly every bin of its windows, so few carriers keep clear
// sidebands of their own; the noise's shape then comes from the pooled fit (white + 1/f
// over every clear bin). Before it, those carriers kept a shape factor of 1: with a 10 Hz
// corner their sigmas were ~1.3x too small (and with the default 2 Hz corner chi2/dof
// was 1.03-1.05 on fault-free data).
TEST(Response, NoiseShapeHoldsOnADensePlanUnderOneOverFNoise) {
  const Layout nominal = helmet_preset("adult32");
  const Layout truth = perturb_layout(nominal, 0.004, 0.1, 5);
  PlanOptions po;  // the demo's targets
  po.target_position = 30e-6;
  const PlanResult plan = plan_drives(nominal, po);
  RecordingSimOptions o;
  o.program = plan.schedule;
  o.corner_frequency = 10.0;
  o.ambient = "shielded";
  o.seed = 12;
  const SimulatedRecording rec = simulate_recording(truth, o);
  const CouplingSet C = demodulate(rec.info, rec.samples);
  const BandZ z = band_z(C, truth, 40.0);
  for (int b = 0; b < 2; ++b) {
    std::printf("[ noise shape ] plan, carriers %s 40 Hz: z rms %.3f over %d entries\n", b ? "above" : "below",
                z.rms(b), z.n[b]);
    EXPECT_GE(z.rms(b), 0.93);  // own-sideband shapes alone: 1.12 below 40 Hz
    EXPECT_LE(z.rms(b), 1.07);
  }
}

// Where a receiver's phases do not show its low-pass (one near the top of the band), the
// estimate must not claim it is flat: the cut-offs the phases allow are bounded, the
// joint solve estimates that receiver's gain curvature under the bound, and the demodulator
// says so. Synthetic phases of a 190 Hz low-pass at a precision that leaves it undetected.
TEST(Response, AnUndetectedLowPassIsBoundedNotExcluded) {
  std::mt19937_64 rng(11);
  std::normal_distribution<double> g;
  const char* const kIds[4] = {"R0", "R1", "R2", "R3"};
  int undetected = 0, covered = 0;
  for (int draw = 0; draw < 20; ++draw) {
    std::map<std::string, std::map<double, PhaseSums>> data;
    const double tau = 1.2e-3, fc = 190;
    for (int r = 0; r < 4; ++r)
      for (double f : {18.0, 22.0, 42.0, 54.0, 78.0, 90.0}) {
        const double lag = 2 * kPi * f * tau + (r == 0 ? std::atan(f / fc) : 0.0);
        for (int k = 0; k < 20; ++k) {
          const double c = (k % 2 ? 1 : -1) * 2e-10, s = r == 0 ? 4e-12 : 2e-13;
          data[kIds[r]][f].add(c * std::cos(lag) + s * g(rng), c * std::sin(lag) + s * g(rng),
                                               1 / (s * s));
        }
      }
    const ResponseEstimate e = estimate_response(data, 1e-3, 2000);
    const ReceiverResponse& rr = e.receivers.at("R0");
    if (rr.nu > 0) continue;
    ++undetected;
    EXPECT_EQ(rr.identified, "delay (no low-pass detected)");
    EXPECT_EQ(rr.gain_curvature_std(), 0.0);  // nothing added to the couplings' variances
    covered += rr.nu_bound >= 1 / fc;
    EXPECT_DOUBLE_EQ(rr.gain_curvature_bound(), 0.5 * rr.nu_bound * rr.nu_bound);
    EXPECT_GT(e.estimates().at("R0").bandwidth_bound, 0.0);
    // The flat, precise receivers: a bound far above the band, or a detected low-pass.
    for (int r = 1; r < 4; ++r) {
      const ReceiverResponse& flat = e.receivers.at(kIds[r]);
      if (flat.nu_bound > 0) {
        EXPECT_LT(flat.nu_bound, 1 / 400.0) << r;
      }
    }
  }
  std::printf("[ response ] 190 Hz low-pass undetected in %d of 20 draws; bound below 190 Hz in %d of them\n",
              undetected, covered);
  EXPECT_GE(undetected, 5);  // the test is about the undetected case
  EXPECT_GE(covered, undetected - 1);
}

// End to end: 16 sensors, tdm (a quarter of each span per coil, so weaker phases), every
// receiver behind a 170-200 Hz low-pass. Some low-passes go undetected (the phase of
// one near the top of the band is almost a delay) yet their gains at 90 Hz are 10-13 %
// off. With the bound, the joint solve estimates those receivers' gain curvature: the
// positions stay close to the same helmets with flat receivers (1.42 x before the bound,
// in the CLI runs of this change).
TEST(Response, UndetectedLowPassesNearTheTopOfTheBandDoNotSpoilThePositions) {
  double s_lp = 0, s_flat = 0;
  for (std::uint64_t seed : {1, 2, 3, 4}) {
    const Layout nominal = helmet_preset("adult16");
    const Layout truth = perturb_layout(nominal, 0.004, 8.0 * kPi / 180, 40 + seed);
    double rms[2];
    for (int lp = 0; lp < 2; ++lp) {
      RecordingSimOptions o;
      o.protocol = Protocol::kTdm;
      o.ambient = "shielded";
      o.seed = 10 + seed;
      o.delay = 1.2e-3;
      o.bandwidth_lo = lp ? 170 : 0;
      o.bandwidth_hi = lp ? 200 : 0;
      const SimulatedRecording rec = simulate_recording(truth, o);
      const PosesFile P = localize(nominal, demodulate(rec.info, rec.samples));
      rms[lp] = shape_error(P.sensors, truth).rms_position;
    }
    std::printf("[ response ] tdm 16, seed %lu: flat %.1f um, 170-200 Hz %.1f um\n", seed, rms[0] * 1e6, rms[1] * 1e6);
    s_flat += rms[0] * rms[0];
    s_lp += rms[1] * rms[1];
  }
  std::printf("[ response ] RMS over the draws, low-passes / flat: %.2f\n", std::sqrt(s_lp / s_flat));
  EXPECT_LE(std::sqrt(s_lp / s_flat), 1.3);
}
