// Diagnostics and confidence that hold on real recordings (issue 19): a source's own
// channels at the rail are not faults; the patent method's std is its actual error; the
// head track starts converged and its .pos columns come from the fit.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "acquisition/coupling_simulator.h"
#include "acquisition/demodulator.h"
#include "acquisition/motion.h"
#include "acquisition/recording_simulator.h"
#include "estimation/crb.h"
#include "estimation/gauge.h"
#include "io/helmet_presets.h"
#include "network/localize.h"
#include "physics/rotation.h"
#include "tracking/tracker.h"

using namespace opmloc;

namespace {

RecordingInfo two_channel_recording() {
  RecordingInfo info;
  info.sample_rate = 1000;
  info.samples = 3000;
  info.channels = {RecChannel{"S001", 0}, RecChannel{"S002", 0}};
  Span a, b;
  a.source = "S001";
  a.start = 0;
  a.stop = 1000;
  b.source = "S002";
  b.start = 1000;
  b.stop = 2000;
  info.schedule = {a, b};
  info.flags.push_back({0, 0, 1000, SampleFlagKind::kBlind});     // S001 emits: its own channel blind
  info.flags.push_back({1, 1000, 2000, SampleFlagKind::kBlind});  // S002 likewise
  return info;
}

TEST(FlagDiagnostics, OwnChannelAtTheRailWhileEmittingIsNoFault) {
  RecordingInfo info = two_channel_recording();
  info.flags.push_back({0, 0, 1000, SampleFlagKind::kNonlinear});  // S001 at the rail during its own span
  info.flags.push_back({1, 1000, 2000, SampleFlagKind::kSaturated});
  const FlagSummary s = summarize_flags(info);
  EXPECT_TRUE(s.undriven.empty());
  EXPECT_TRUE(s.driven.empty());
  EXPECT_TRUE(flag_diagnostics(info).empty());
}

TEST(FlagDiagnostics, BeyondRangeWhileAnotherSourceDrivesIsAnExclusionNotAFault) {
  RecordingInfo info = two_channel_recording();
  info.flags.push_back({0, 1200, 1230, SampleFlagKind::kNonlinear});  // S001 near the emitter S002
  const FlagSummary s = summarize_flags(info);
  EXPECT_TRUE(s.undriven.empty());
  ASSERT_EQ(s.driven.count(0), 1u);
  EXPECT_EQ(s.driven.at(0), 30);
  EXPECT_TRUE(flag_diagnostics(info).empty());
  DemodReport rep;
  note_driven_exclusions(info, &rep);
  ASSERT_EQ(rep.warnings.size(), 1u);
  EXPECT_NE(rep.warnings[0].find("S001/0"), std::string::npos) << rep.warnings[0];
}

TEST(FlagDiagnostics, BeyondRangeWithNoDriveOnIsAFault) {
  RecordingInfo info = two_channel_recording();
  info.flags.push_back({1, 1990, 2500, SampleFlagKind::kNonlinear});  // 10 samples in its blind span, 500 after
  const std::vector<Diagnostic> d = flag_diagnostics(info);
  ASSERT_EQ(d.size(), 1u);
  EXPECT_EQ(d[0].kind, FaultKind::kNonlinear);
  EXPECT_EQ(d[0].sensors.at(0), "S002");
  EXPECT_EQ(d[0].statistic, 500.0);
}

TEST(FlagDiagnostics, CleanSimulatedRecordingWithEmittersAtTheRailHasNoDiagnostic) {
  const Layout L = helmet_preset("adult16");
  RecordingSimOptions o;
  o.duration_per_source = 0.1;
  o.seed = 5;
  SimulatedRecording rec = simulate_recording(L, o);
  // As real hardware reads them: every emitter's own channels at the rail while it emits.
  for (const Span& s : rec.info.schedule)
    for (size_t c = 0; c < rec.info.channels.size(); ++c)
      if (rec.info.channels[c].sensor == s.source)
        rec.info.flags.push_back({static_cast<int>(c), s.start, s.stop, SampleFlagKind::kNonlinear});
  const CouplingSet C = demodulate(rec.info, rec.samples);
  EXPECT_TRUE(C.diagnostics.empty()) << diagnostics_to_json(C.diagnostics).dump();
  const PosesFile P = localize(L, C);
  EXPECT_TRUE(P.diagnostics.empty());
}

double rms_shape_error(const std::vector<PoseEstimate>& est, const Layout& truth, double* rms_std) {
  const SE3 T = fit_to_layout(est, truth);
  double e2 = 0, s2 = 0;
  int n = 0;
  for (size_t i = 0; i < est.size(); ++i) {
    if (!est[i].ok()) continue;
    e2 += (T.apply(est[i].pose.position) - truth.sensors()[i].pose.position).squaredNorm();
    s2 += est[i].covariance.block<3, 3>(0, 0).trace();
    ++n;
  }
  *rms_std = std::sqrt(s2 / n);
  return std::sqrt(e2 / n);
}

// The patent method's std is its error's (Monte-Carlo over seeded draws), and never
// below the Cramer-Rao bound of the same acquisition.
TEST(PatentMethod, ReportedStdIsTheActualErrorAndAboveTheBound) {
  const Layout nominal = helmet_preset("adult32");
  const Layout truth = perturb_layout(nominal, 0.004, 8 * kPi / 180, 21);
  CouplingSimOptions o;
  o.noise_density = 200e-15;
  o.window = 0.5;
  CrbOptions co;
  co.noise_density = o.noise_density;
  co.window = o.window;
  const double bound = layout_crb(truth, co).rms_position;
  LocalizeOptions lo;
  lo.method = LocalizeMethod::kPatent;
  double err2 = 0, std2 = 0;
  const int draws = 6;
  for (int k = 0; k < draws; ++k) {
    o.seed = 100 + k;
    double s = 0;
    const double e = rms_shape_error(localize(nominal, simulate_couplings(truth, o), lo).sensors, truth, &s);
    err2 += e * e;
    std2 += s * s;
  }
  const double err = std::sqrt(err2 / draws), sd = std::sqrt(std2 / draws);
  std::printf("[ patent std ] rms error %.1f um, rms reported std %.1f um (ratio %.2f), CRB %.1f um\n", err * 1e6,
              sd * 1e6, err / sd, bound * 1e6);
  EXPECT_GT(err / sd, 0.6);
  EXPECT_LT(err / sd, 1.6);
  EXPECT_GE(sd, bound);
}

// The README's session: adult32, three external coil sets, five head coils, the head
// slipping inside the helmet; tracked from the nominal layout.
TEST(HeadTracking, SlipWithinAHundredMicronsFromAConvergedStart) {
  Layout nominal = helmet_preset("adult32");
  add_external_sources(&nominal, 3);
  Layout truth = perturb_layout(nominal, 0.004, 8 * kPi / 180, 3);
  add_head_coils(&nominal, &truth, 5, 0.010, 4);
  MotionSpec m;
  m.kind = MotionKind::kSlip;
  RecordingSimOptions o;
  o.duration = 5.0;
  o.continuous_fixed_sources = true;
  o.seed = 9;
  o.layout_at = [truth, m](double t) { return moved_layout(truth, m, t); };
  const SimulatedRecording rec = simulate_recording(truth, o);
  const TrackResult r = track_recording(nominal, rec.info, rec.samples, TrackerOptions{});
  const auto want = truth_head_positions(truth, m, 5.0, 0.01);
  ASSERT_FALSE(r.head.empty());
  double worst = 0, first = 0, worst_error_col = 0;
  for (size_t k = 0; k < r.head.size(); ++k) {
    const HeadPositionRow& h = r.head[k];
    const HeadPositionRow& t = want[std::lround(h.time / 0.01)];
    const double e = (h.device_to_head.t - t.device_to_head.t).norm();
    if (k == 0) first = e;
    if (h.time >= 1.0) worst = std::max(worst, e);
    if (h.time >= 1.0) worst_error_col = std::max(worst_error_col, h.error);
    EXPECT_GT(h.goodness, 0.99);
    EXPECT_LE(h.goodness, 1.0);
  }
  std::printf("[ head slip ] first row %.1f um off, worst after 1 s %.1f um (error column up to %.1f um)\n",
              first * 1e6, worst * 1e6, worst_error_col * 1e6);
  EXPECT_LT(first, 200e-6);
  EXPECT_LT(worst, 100e-6);
  EXPECT_GT(worst_error_col, 0.0);
}

}  // namespace
