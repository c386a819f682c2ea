// `opmloc clean`: the drives out of a recording, measured against the same recording
// rendered without any drive (same noise, ambient and brain source).
#include <gtest/gtest.h>

#include <cmath>
#include <complex>
#include <cstring>
#include <unsupported/Eigen/FFT>

#include "acquisition/clean.h"
#include "acquisition/demodulator.h"
#include "acquisition/motion.h"
#include "acquisition/recording_simulator.h"
#include "io/helmet_presets.h"
#include "planning/plan.h"
#include "tracking/tracker.h"

using namespace opmloc;

namespace {

struct Twins {
  SimulatedRecording with, without, brain;  // brain: the brain source alone, seen the same way
};

// A miscalibrated 32-sensor helmet behind per-sensor low-passes and a delay, a ~1 pT
// brain source, fdm drives; and its drive-free twin.
Twins render(std::uint64_t seed, const std::string& ambient, const std::string& protocol = "fdm") {
  const Layout nominal = helmet_preset("adult32");
  Tolerances tol;
  tol.gain = 0.03;
  tol.moment = 0.03;
  tol.axis = 2.0 * kPi / 180;
  tol.coil_axis = 2.0 * kPi / 180;
  const Layout truth = miscalibrate(perturb_layout(nominal, 0.004, 8.0 * kPi / 180, 40 + seed), tol, 50 + seed);
  RecordingSimOptions o;
  o.protocol = protocol_from_string(protocol);
  o.seed = seed;
  o.ambient = ambient;
  o.bandwidth_lo = 100;
  o.bandwidth_hi = 300;
  o.delay = 1.5e-3;
  o.brain_field = 1e-12;
  o.brain_offset = Vec3d(0.01, -0.02, 0.0);
  Twins t;
  t.with = simulate_recording(truth, o);
  o.render_drives = false;
  t.without = simulate_recording(truth, o);
  o.noise_density = 0;
  o.corner_frequency = 0;
  o.ambient = "none";
  t.brain = simulate_recording(truth, o);
  return t;
}

// Band-pass [lo, hi] Hz of one channel (FFT, brick-wall).
std::vector<double> bandpass(const std::vector<double>& x, double fs, double lo, double hi) {
  Eigen::FFT<double> fft;
  std::vector<std::complex<double>> X;
  fft.fwd(X, x);
  const size_t N = x.size();
  for (size_t k = 0; k < N; ++k) {
    const double f = std::min(k, N - k) * fs / N;
    if (f < lo || f > hi) X[k] = 0;
  }
  std::vector<double> y;
  fft.inv(y, X);
  return y;
}

struct Metrics {
  double residual = 0, reference = 0;  // rms in 1-95 Hz of clean - twin, of the twin
  double low_change = 0;               // rms in 1-14 Hz of clean - twin over that of the twin
  double brain_gain = 0;               // the brain's amplitude in clean over that in the twin (1-14 Hz)
};

// Outside the annotated samples of each channel.
Metrics compare(const RecordingInfo& info, const std::vector<double>& clean, const std::vector<double>& twin,
                const std::vector<double>& brain, const std::vector<CleanAnnotation>& annotations) {
  const size_t C = info.channels.size(), N = static_cast<size_t>(info.samples);
  std::vector<std::vector<char>> marked(C, std::vector<char>(N, 0));
  for (const auto& a : annotations)
    for (int c : a.channels)
      for (long n = a.start; n < a.stop; ++n) marked[c][n] = 1;
  double r2 = 0, t2 = 0, l2 = 0, lt2 = 0, cb = 0, tb = 0;
  for (size_t c = 0; c < C; ++c) {
    std::vector<double> d(N), t(N), b(N);
    for (size_t n = 0; n < N; ++n) {
      t[n] = twin[n * C + c];
      d[n] = marked[c][n] ? 0.0 : clean[n * C + c] - t[n];
      b[n] = brain[n * C + c];
    }
    const auto d95 = bandpass(d, info.sample_rate, 1, 95), t95 = bandpass(t, info.sample_rate, 1, 95);
    const auto d14 = bandpass(d, info.sample_rate, 1, 14), t14 = bandpass(t, info.sample_rate, 1, 14);
    const auto b14 = bandpass(b, info.sample_rate, 1, 14);
    for (size_t n = 0; n < N; ++n) {
      if (marked[c][n]) continue;
      r2 += d95[n] * d95[n];
      t2 += t95[n] * t95[n];
      l2 += d14[n] * d14[n];
      lt2 += t14[n] * t14[n];
      cb += (t14[n] + d14[n]) * b14[n];
      tb += t14[n] * b14[n];
    }
  }
  return {std::sqrt(r2 / std::max(1.0, 1.0 * N * C)), std::sqrt(t2 / std::max(1.0, 1.0 * N * C)), std::sqrt(l2 / lt2),
          cb / tb};
}

}  // namespace

TEST(Clean, DrivesRemovedDownToTheNoiseAndTheBrainKept) {
  for (const char* ambient : {"shielded", "unshielded"}) {
    const Twins t = render(3, ambient);
    std::vector<double> y = t.with.samples;
    const CleanReport rep = clean_recording(t.with.info, &y);
    const Metrics raw = compare(t.with.info, t.with.samples, t.without.samples, t.brain.samples, rep.annotations);
    const Metrics m = compare(t.with.info, y, t.without.samples, t.brain.samples, rep.annotations);
    std::printf("[ clean ] %s: residual %.3f pT rms in 1-95 Hz (%.3f x the drive-free %.3f pT; before: %.1f x); "
                "brain amplitude in 1-14 Hz x %.5f; rms of the 1-14 Hz change %.2f %% of the drive-free 1-14 Hz; "
                "%d windows, %.2f s; response: %s\n", ambient, m.residual * 1e12, m.residual / m.reference,
                m.reference * 1e12, raw.residual / raw.reference, m.brain_gain, 100 * m.low_change, rep.windows,
                rep.seconds, rep.response.c_str());
    EXPECT_GT(raw.residual, 10 * m.residual);  // the drives were there
    EXPECT_LE(m.residual, 0.35 * m.reference);
    EXPECT_LE(std::abs(m.brain_gain - 1), 0.01);
  }
}

// Cleaning with a schedule that is not the one that played (a plan of the same helmet,
// on a recording of its fdm protocol) subtracts leakage, not the drives: a warning says
// so; the right schedule gives none.
TEST(Clean, AScheduleThatDidNotPlayIsNamedInAWarningByCleanAndDemodulate) {
  const Twins t = render(3, "shielded");
  std::vector<double> y = t.with.samples;
  const CleanReport right = clean_recording(t.with.info, &y);
  for (const auto& w : right.warnings) EXPECT_EQ(w.find("does not seem to match"), std::string::npos) << w;
  EXPECT_GT(right.significant_fits, right.drive_fits / 2);
  PlanOptions po;
  po.target_axis = 0.5 * kPi / 180;
  RecordingSimOptions o;
  o.program = plan_drives(helmet_preset("adult32"), po).schedule;
  RecordingInfo wrong = t.with.info;
  wrong.schedule = simulate_recording(helmet_preset("adult32"), o).info.schedule;
  ASSERT_GT(wrong.schedule.size(), 10u);
  y = t.with.samples;
  const CleanReport bad = clean_recording(wrong, &y);
  std::printf("[ clean ] a plan's schedule on an fdm recording: response %s\n", bad.response.c_str());
  ASSERT_FALSE(bad.warnings.empty());
  EXPECT_NE(bad.warnings.front().find("the schedule does not seem to match this recording"), std::string::npos)
      << bad.warnings.front();  // demodulate says the same of the same pair, and nothing of the right one.
  DemodReport dr;
  demodulate(wrong, t.with.samples, DemodOptions{}, &dr);
  ASSERT_FALSE(dr.warnings.empty());
  EXPECT_NE(dr.warnings.front().find("the schedule does not seem to match this recording"), std::string::npos)
      << dr.warnings.front();
  demodulate(t.with.info, t.with.samples, DemodOptions{}, &dr);
  for (const auto& w : dr.warnings) EXPECT_EQ(w.find("does not seem to match"), std::string::npos) << w;
}

// Short spans (0.1 s, a flat response): the cleaner takes the response the demodulator's
// identification finds. From its own window fits (carriers a fraction of a bin from the
// line harmonics and the drift terms) it had found a delay of -0.27 ms (6 low-passes)
// that are not there, and then warned that the schedule did not match.
TEST(Clean, ShortSpansOfAFlatResponseGiveAFlatResponseAndNoMismatch) {
  const Layout truth = perturb_layout(helmet_preset("adult32"), 0.004, 8.0 * kPi / 180, 61);
  RecordingSimOptions o;
  o.duration_per_source = 0.1;
  o.seed = 62;
  const SimulatedRecording r = simulate_recording(truth, o);
  std::vector<double> y = r.samples;
  const CleanReport rep = clean_recording(r.info, &y);
  std::printf("[ clean ] 0.1 s spans, flat response: %s\n", rep.response.c_str());
  for (const auto& w : rep.warnings) EXPECT_EQ(w.find("does not seem to match"), std::string::npos) << w;
  EXPECT_LT(std::abs(rep.response_estimate.common_delay), 0.05e-3);  // 1/10 of a sample
}

TEST(Clean, EveryEmitterIsAnnotatedOverItsSpans) {
  const Twins t = render(4, "shielded");
  std::vector<double> y = t.with.samples;
  const RecordingInfo& info = t.with.info;
  const CleanReport rep = clean_recording(info, &y);
  int emitters = 0;
  for (const Span& s : info.schedule) {
    std::vector<int> own;
    for (size_t c = 0; c < info.channels.size(); ++c)
      if (info.channels[c].sensor == s.source) own.push_back(static_cast<int>(c));
    if (own.empty()) continue;
    ++emitters;
    bool covered = false;
    for (const auto& a : rep.annotations)
      covered = covered || (a.description.rfind("BAD_", 0) == 0 && a.start <= s.start && a.stop >= s.stop &&
                            a.channels == own);
    EXPECT_TRUE(covered) << s.source;
  }
  EXPECT_EQ(emitters, 32);
  // The blind samples are left as they were (NaN), nothing else is NaN.
  for (size_t i = 0; i < y.size(); ++i) ASSERT_EQ(std::isnan(y[i]), std::isnan(t.with.samples[i]));
}

TEST(Clean, RealisedGainIsTheFilterSteadyState) {
  // The bilinear low-pass and the delay, driven by a long sinusoid: the steady state is
  // the complex gain the cleaner divides by.
  const double fs = 1000, f = 37, nu = 1.0 / 120, delay = 2.3e-3;
  const std::complex<double> G = realised_gain(f, delay, nu, fs);
  const double k = 1.0 / std::tan(kPi / nu / fs);
  double x1 = 0, y1 = 0, err = 0;
  for (int n = 0; n < 4000; ++n) {
    const double t = n / fs - delay, x = std::sin(2 * kPi * f * t);
    const double y = (x + x1 - (1 - k) * y1) / (1 + k);
    x1 = x;
    y1 = y;
    if (n > 2000) err = std::max(err, std::abs(y - std::imag(G * std::polar(1.0, 2 * kPi * f * n / fs))));
  }
  EXPECT_LT(err, 1e-9);
}

TEST(Clean, BandKeepsTheCarriersOutAndTrackingAndCleaningWorkOnIt) {
  // Continuous tracking with three external coil sets during a recording whose brain band
  // (1-45 Hz) must stay free of drives: the nod tracked, then the drives cleaned out.
  Layout nominal = helmet_preset("adult32");
  add_external_sources(&nominal, 3);
  const Layout truth = perturb_layout(nominal, 0.004, 8.0 * kPi / 180, 8);
  MotionSpec motion;
  motion.kind = MotionKind::kNod;
  motion.seed = 8;
  RecordingSimOptions o;
  o.duration = 5;
  o.continuous_fixed_sources = true;
  o.seed = 15;
  o.ambient = "shielded";
  o.band_lo = 1;
  o.band_hi = 45;
  o.brain_field = 1e-12;
  o.layout_at = [truth, motion](double t) { return moved_layout(truth, motion, t); };
  const SimulatedRecording rec = simulate_recording(truth, o);
  for (const Span& s : rec.info.schedule)
    for (const Drive& d : s.drives) EXPECT_GT(d.frequency, 47.0);
  const TrackResult r = track_recording(nominal, rec.info, rec.samples, TrackerOptions{});
  double sp = 0;
  int n = 0, not_ok = 0;
  for (const auto& row : r.rows) {
    if (row.time < 1.0) continue;
    if (row.status != Status::kOk) {
      ++not_ok;
      continue;
    }
    sp += (row.pose.position - moved_layout(truth, motion, row.time).sensor(row.sensor).pose.position).squaredNorm();
    ++n;
  }
  const double rms_p = std::sqrt(sp / std::max(1, n));
  o.render_drives = false;
  const SimulatedRecording twin = simulate_recording(truth, o);
  o.noise_density = 0;
  o.corner_frequency = 0;
  o.ambient = "none";
  const SimulatedRecording brain = simulate_recording(truth, o);
  std::vector<double> y = rec.samples;
  const CleanReport rep = clean_recording(rec.info, &y);
  const Metrics m = compare(rec.info, y, twin.samples, brain.samples, rep.annotations);
  std::printf("[ clean band ] carriers outside 1-45 Hz; nod tracked to %.3f mm rms (%d rows, %d not ok); cleaned: "
              "%.3f x the drive-free rms in 1-95 Hz, brain in 1-14 Hz x %.5f, %zu annotations\n", rms_p * 1e3, n,
              not_ok, m.residual / m.reference, m.brain_gain, rep.annotations.size());
  EXPECT_EQ(not_ok, 0);
  EXPECT_LE(rms_p, 0.5e-3);
  // Nine drives with a moving amplitude (4 envelope terms each) per second: the noise
  // their fit takes out is what is left (measured 0.6 x).
  EXPECT_LE(m.residual, 0.75 * m.reference);
  EXPECT_LE(std::abs(m.brain_gain - 1), 0.01);
}

// Windows and sensors on several threads: the same cleaned samples, bit for bit, and the
// same report as on one.
TEST(Clean, ResultDoesNotDependOnTheThreadCount) {
  RecordingSimOptions o;
  o.duration_per_source = 0.1;
  o.bandwidth_lo = 100;
  o.bandwidth_hi = 300;
  o.delay = 1.2e-3;
  o.seed = 11;
  const SimulatedRecording rec = simulate_recording(helmet_preset("adult32"), o);
  std::vector<std::vector<double>> y(3, rec.samples);
  std::vector<CleanReport> r;
  for (int jobs : {1, 2, 3}) {
    CleanOptions c;
    c.demod.jobs = jobs;
    r.push_back(clean_recording(rec.info, &y[jobs - 1], c));
  }
  for (int k : {1, 2}) {
    ASSERT_EQ(std::memcmp(y[0].data(), y[k].data(), y[0].size() * sizeof(double)), 0) << "jobs " << k + 1;
    EXPECT_EQ(r[0].removed_rms, r[k].removed_rms);
    EXPECT_EQ(r[0].channel_fits, r[k].channel_fits);
    EXPECT_EQ(r[0].annotations.size(), r[k].annotations.size());
  }
  EXPECT_GT(r[0].removed_rms, 0);
}
