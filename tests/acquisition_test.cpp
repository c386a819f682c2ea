#include <gtest/gtest.h>

#include "acquisition/coupling_simulator.h"
#include "acquisition/demodulator.h"
#include "acquisition/recording_json.h"
#include "acquisition/npy.h"
#include "acquisition/recording_simulator.h"
#include "estimation/crb.h"
#include "estimation/metrics.h"
#include "io/helmet_presets.h"
#include "network/localize.h"
#include "test_util.h"

using namespace opmloc;

namespace {

struct ZStats {
  double rms = 0, mean = 0, frac_beyond_8 = 0;
  int n = 0;
};

// z = (demodulated - exact) / sigma over every entry.
ZStats zscores(const CouplingSet& demod, const Layout& truth) {
  ZStats z;
  double s = 0, s2 = 0;
  int beyond = 0;
  for (const auto& m : demod.measurements) {
    const auto C = element_coupling(truth.element(truth.ref(m.source)), truth.element(truth.ref(m.receiver)),
                                    FieldModel::kExact);
    for (int i = 0; i < C.rows(); ++i)
      for (int j = 0; j < C.cols(); ++j) {
        const int q = i * static_cast<int>(C.cols()) + j;
        const double v = (m.coupling(i, j) - C(i, j)) / std::sqrt(m.covariance(q, q));
        s += v;
        s2 += v * v;
        beyond += std::abs(v) > 8;
        ++z.n;
      }
  }
  z.mean = s / z.n;
  z.rms = std::sqrt(s2 / z.n);
  z.frac_beyond_8 = static_cast<double>(beyond) / z.n;
  return z;
}

struct RoundTrip {
  ZStats z;
  double ratio_p = 0, ratio_o = 0, err_p = 0, err_o = 0;
  int sensors = 0, pairs = 0;
};

RoundTrip round_trip_once(const std::string& protocol, std::uint64_t seed) {
  const Layout nominal = helmet_preset("adult32");
  const Layout truth = perturb_layout(nominal, 0.004, 8.0 * kPi / 180, 21);
  RecordingSimOptions o;
  o.protocol = protocol_from_string(protocol);
  o.seed = seed;
  const SimulatedRecording rec = simulate_recording(truth, o);
  DemodReport rep;
  const CouplingSet C = demodulate(rec.info, rec.samples, DemodOptions{}, &rep);
  RoundTrip r;
  r.z = zscores(C, truth);
  r.pairs = rep.pairs;
  // What the same noise gives at coupling level: the bound with the demodulated sigmas.
  const CrbResult crb = acquisition_crb(truth, MeasurementGraph::build(truth, C), CrbOptions{});
  const ShapeError e = shape_error(localize(nominal, C).sensors, truth);
  r.sensors = e.sensors;
  r.err_p = e.rms_position;
  r.err_o = e.rms_orientation;
  r.ratio_p = e.rms_position / crb.rms_position;
  r.ratio_o = e.rms_orientation / crb.rms_orientation;
  return r;
}

// Three seeded recordings: one draw of 32 sensors scatters (weak global modes), so the
// accuracy is asserted on the RMS over the draws and loosely on each.
void round_trip(const std::string& protocol) {
  double sp = 0, so = 0;
  for (std::uint64_t seed : {5, 6, 7}) {
    const RoundTrip r = round_trip_once(protocol, seed);
    std::printf("[ %s ] seed %lu: %d pairs; z: rms %.3f, mean %.3f, >8: %.4f%%; pose %.1f um / %.4f deg = %.2f / %.2f x "
                "coupling-level CRB\n", protocol.c_str(), seed, r.pairs, r.z.rms, r.z.mean, 100 * r.z.frac_beyond_8,
                r.err_p * 1e6, r.err_o * 180 / kPi, r.ratio_p, r.ratio_o);
    EXPECT_GE(r.z.rms, 0.9);
    EXPECT_LE(r.z.rms, 1.15);
    EXPECT_LE(std::abs(r.z.mean), 0.05);
    EXPECT_LE(r.z.frac_beyond_8, 0.001);
    EXPECT_EQ(r.sensors, 32);
    EXPECT_LE(r.ratio_p, 2.0);
    EXPECT_LE(r.ratio_o, 2.0);
    EXPECT_LE(r.err_p, 1e-4);
    EXPECT_LE(r.err_o, 0.2 * kPi / 180);
    sp += r.ratio_p * r.ratio_p / 3;
    so += r.ratio_o * r.ratio_o / 3;
  }
  std::printf("[ %s ] RMS over the draws: %.2f / %.2f x CRB\n", protocol.c_str(), std::sqrt(sp), std::sqrt(so));
  EXPECT_LE(std::sqrt(sp), 1.35);
  EXPECT_LE(std::sqrt(so), 1.35);
}

}  // namespace

TEST(Acquisition, TdmRoundTripUnshieldedIsHonestAndAccurate) { round_trip("tdm"); }
TEST(Acquisition, FdmRoundTripUnshieldedIsHonestAndAccurate) { round_trip("fdm"); }
TEST(Acquisition, CdmRoundTripUnshieldedIsHonestAndAccurate) { round_trip("cdm"); }

TEST(Acquisition, AmbientFieldIsRejected) {
  const Layout truth = helmet_preset("adult16");
  RecordingSimOptions with, without;
  with.ambient = "unshielded";
  without.ambient = "none";
  const SimulatedRecording a = simulate_recording(truth, with), b = simulate_recording(truth, without);
  auto bias = [&](const DemodOptions& d) {
    const CouplingSet ca = demodulate(a.info, a.samples, d), cb = demodulate(b.info, b.samples, d);
    double s2 = 0;
    int n = 0;
    for (size_t k = 0; k < ca.measurements.size(); ++k) {
      const auto& ma = ca.measurements[k];
      const auto& mb = cb.measurements[k];
      for (int q = 0; q < ma.coupling.size(); ++q) {
        const double sig = std::sqrt(mb.covariance(q, q));
        s2 += std::pow((ma.coupling.data()[q] - mb.coupling.data()[q]) / sig, 2);
        ++n;
      }
    }
    return std::sqrt(s2 / n);  // same noise draws: the difference is the ambient leak
  };
  DemodOptions none;
  none.poly_degree = 0;
  none.harmonics = 0;
  const double rejected = bias(DemodOptions{}), raw = bias(none);
  std::printf("[ ambient ] RMS bias from the unshielded ambient field: %.2g sigma with rejection, "
              "%.2f sigma without (offset-only model)\n", rejected, raw);
  EXPECT_LE(rejected, 0.1);
  EXPECT_GE(raw, 1.0);  // the test can tell: without rejection the ambient field shows
}

TEST(Acquisition, SaturatedAndNonlinearSamplesAreFlaggedAndExcluded) {
  Layout truth = helmet_preset("adult8");
  // Put sensor 2 1.2 cm from sensor 1: the couplings there exceed the linear range.
  const Pose p0 = truth.sensors()[0].pose;
  truth.set_pose(EmitterRef::of(SensorIndex(1)), Pose{p0.position + 0.012 * p0.R.col(0), p0.R});
  RecordingSimOptions o;
  o.ambient = "shielded";
  o.linear_range = 2e-9;
  o.saturation = 3e-9;
  const SimulatedRecording rec = simulate_recording(truth, o);
  int nonlinear = 0, blind = 0;
  for (const auto& f : rec.info.flags) {
    nonlinear += f.kind == SampleFlagKind::kNonlinear || f.kind == SampleFlagKind::kSaturated;
    blind += f.kind == SampleFlagKind::kBlind;
  }
  EXPECT_GT(nonlinear, 0);
  EXPECT_EQ(blind, 3 * 8);  // every emitter, each of its 3 axes, once
  DemodReport rep;
  const CouplingSet C = demodulate(rec.info, rec.samples, DemodOptions{}, &rep);
  EXPECT_GT(rep.samples_excluded, 0);
  const ZStats z = zscores(C, truth);
  std::printf("[ saturation ] %d flag runs, %ld samples excluded, %d pairs dropped; z rms %.3f\n",
              nonlinear, rep.samples_excluded, rep.pairs_dropped, z.rms);
  EXPECT_LE(z.rms, 1.3);
  EXPECT_LE(z.frac_beyond_8, 0.001);
}

TEST(Acquisition, FixedSourcesEmitToo) {
  Layout truth = helmet_preset("adult8");
  Element s;
  s.id = "X1";
  s.kind = ElementKind::kFixedSource;
  s.pose.position = Vec3d(0, 0, 0.2);
  s.model.coils = truth.default_model.coils;
  for (auto& c : s.model.coils) { c.radius = 0.02; c.turns = 20; }
  truth.add(s);
  RecordingSimOptions o;
  o.zone_radius = 0.3;
  const SimulatedRecording rec = simulate_recording(truth, o);
  ASSERT_EQ(rec.info.schedule.back().source, "X1");
  const CouplingSet C = demodulate(rec.info, rec.samples);
  int from_fixed = 0;
  for (const auto& m : C.measurements) from_fixed += m.source == "X1";
  EXPECT_EQ(from_fixed, 8);
  EXPECT_LE(zscores(C, truth).rms, 1.15);
}

TEST(Recording, WritesAndReadsBackTheSameRecording) {
  const Layout truth = helmet_preset("adult4");
  RecordingSimOptions o;
  o.protocol = Protocol::kCdm;
  o.duration_per_source = 0.1;
  const SimulatedRecording rec = simulate_recording(truth, o);
  const std::string dir = testing::TempDir() + "/rec_roundtrip";
  write_recording(dir, rec.info, rec.samples);
  std::vector<double> back;
  const RecordingInfo info = read_recording(dir, &back);
  EXPECT_EQ(recording_to_json(info), recording_to_json(rec.info));
  ASSERT_EQ(back.size(), rec.samples.size());
  for (size_t k = 0; k < back.size(); ++k) {
    if (std::isfinite(rec.samples[k])) {
      ASSERT_EQ(back[k], rec.samples[k]);
    } else {
      ASSERT_TRUE(std::isnan(back[k]));
    }
  }
}

TEST(Recording, RejectsAMismatchedSamplesFile) {
  const Layout truth = helmet_preset("adult4");
  RecordingSimOptions o;
  o.duration_per_source = 0.1;
  const SimulatedRecording rec = simulate_recording(truth, o);
  const std::string dir = testing::TempDir() + "/rec_bad";
  write_recording(dir, rec.info, rec.samples);
  write_npy(dir + "/samples.npy", rec.samples.data(), rec.info.samples - 1, 12);
  std::vector<double> back;
  try {
    read_recording(dir, &back);
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("does not match recording.json"), std::string::npos) << e.what();
  }
}
