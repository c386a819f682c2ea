#include <map>
#include <sstream>
#include <fstream>
#include <gtest/gtest.h>

#include <random>

#include "acquisition/coupling_simulator.h"
#include "acquisition/motion.h"
#include "acquisition/recording_simulator.h"
#include "estimation/gauge.h"
#include "io/helmet_presets.h"
#include "physics/rotation.h"
#include "tracking/pose_ekf.h"
#include "tracking/tracker.h"
#include "test_util.h"

using namespace opmloc;

namespace {

struct Scenario {
  Layout nominal, truth;
  MotionSpec motion;
  SimulatedRecording rec;
};

Scenario external_scenario(const std::string& preset, const std::string& motion, double duration,
                           std::uint64_t seed) {
  Scenario s;
  s.nominal = helmet_preset(preset);
  add_external_sources(&s.nominal, 3);
  s.truth = perturb_layout(s.nominal, 0.004, 8.0 * kPi / 180, seed);
  s.motion.kind = motion_kind_from_string(motion.empty() ? "nod" : motion);
  s.motion.seed = seed;
  RecordingSimOptions o;
  o.duration = duration;
  o.continuous_fixed_sources = true;
  o.seed = seed + 7;
  if (!motion.empty()) {
    const Layout truth = s.truth;
    const MotionSpec m = s.motion;
    o.layout_at = [truth, m](double t) { return moved_layout(truth, m, t); };
  }
  s.rec = simulate_recording(s.truth, o);
  return s;
}

struct Errors {
  double rms_p = 0, rms_o = 0, max_p = 0, nees = 0, nis_per_dof = 0;
  int rows = 0, not_ok = 0;
};

Errors errors_after(const Scenario& s, const TrackResult& r, double t0, bool moving) {
  Errors e;
  double sp = 0, so = 0, nees = 0, nis = 0;
  int dof = 0;
  for (const auto& row : r.rows) {
    if (row.time < t0) continue;
    ++e.rows;
    if (row.status != Status::kOk) { ++e.not_ok; continue; }
    const Layout truth = moving ? moved_layout(s.truth, s.motion, row.time) : s.truth;
    const Pose& t = truth.sensor(row.sensor).pose;
    Eigen::Matrix<double, 6, 1> err;
    err.head<3>() = row.pose.position - t.position;
    err.tail<3>() = log_so3(row.pose.R * t.R.transpose());
    sp += err.head<3>().squaredNorm();
    so += err.tail<3>().squaredNorm();
    e.max_p = std::max(e.max_p, err.head<3>().norm());
    nees += err.dot(row.covariance.ldlt().solve(err));
    nis += row.nis;
    dof += row.nis_dof;
  }
  const int n = e.rows - e.not_ok;
  e.rms_p = std::sqrt(sp / n);
  e.rms_o = std::sqrt(so / n);
  e.nees = nees / n;
  e.nis_per_dof = nis / std::max(1, dof);
  return e;
}

}  // namespace

TEST(Tracking, NodWithThreeExternalSourcesIsTrackedWellWithinHalfAMillimetre) {
  const Scenario s = external_scenario("adult32", "nod", 10.0, 3);
  TrackerOptions o;
  const TrackResult r = track_recording(s.nominal, s.rec.info, s.rec.samples, o);
  EXPECT_EQ(r.mode, "independent");
  const Errors e = errors_after(s, r, 1.0, true);
  std::printf("[ track nod ] %d rows after 1 s: RMS %.3f mm / %.3f deg, max %.3f mm; NIS/dof %.2f; "
              "%.2f s for 10 s (%.0fx real time)\n",
              e.rows, e.rms_p * 1e3, e.rms_o * 180 / kPi, e.max_p * 1e3, e.nis_per_dof, r.seconds,
              10.0 / r.seconds);
  EXPECT_EQ(e.not_ok, 0);
  EXPECT_LE(e.rms_p, 0.5e-3);
  EXPECT_LE(e.rms_o, 0.5 * kPi / 180);
}

// Position NEES per dof (e^T C_pp^-1 e / 3, averaged over rows after t0): 1 when the
// reported std is honest.
double position_nees(const Scenario& s, const TrackResult& r, double t0) {
  double sum = 0;
  int n = 0;
  for (const auto& row : r.rows) {
    if (row.time < t0 || row.status != Status::kOk) continue;
    const Vec3d e = row.pose.position - moved_layout(s.truth, s.motion, row.time).sensor(row.sensor).pose.position;
    sum += e.dot(row.covariance.topLeftCorner<3, 3>().ldlt().solve(e)) / 3;
    ++n;
  }
  return sum / std::max(1, n);
}

// A head that drifts at ~1 mm/s: below one window's noise, so a model held at rest wins
// window after window and lags by more than it believes (before the steady model, on
// `opmloc track` of two such recordings: RMS error / reported std 2.9, median error
// 0.19 mm). The steady model follows it, and the std says how well.
TEST(Tracking, ASlowDriftIsFollowedWithAnHonestStd) {
  const Scenario s = external_scenario("adult32", "drift", 10.0, 21);
  const TrackResult r = track_recording(s.nominal, s.rec.info, s.rec.samples, TrackerOptions{});
  const Errors e = errors_after(s, r, 1.0, true);
  const double nees = position_nees(s, r, 1.0);
  std::printf("[ track drift ] RMS %.1f um, max %.1f um, position NEES/dof %.2f\n", e.rms_p * 1e6, e.max_p * 1e6, nees);
  EXPECT_EQ(e.not_ok, 0);
  EXPECT_LE(e.rms_p, 150e-6);
  EXPECT_GE(nees, 0.25);
  EXPECT_LE(nees, 2.0);
}

// The head slips inside a helmet at rest: the sensors are still, and the still model keeps
// its precision (a single constant-velocity model: RMS ~0.1 mm).
TEST(Tracking, AHelmetAtRestKeepsTheStillModelsPrecision) {
  const Scenario s = external_scenario("adult32", "slip", 10.0, 23);
  const TrackResult r = track_recording(s.nominal, s.rec.info, s.rec.samples, TrackerOptions{});
  const Errors e = errors_after(s, r, 1.0, true);
  const double nees = position_nees(s, r, 1.0);
  std::printf("[ track at rest ] RMS %.1f um, position NEES/dof %.2f\n", e.rms_p * 1e6, nees);
  EXPECT_EQ(e.not_ok, 0);
  EXPECT_LE(e.rms_p, 60e-6);
  EXPECT_LE(nees, 2.0);
}

TEST(Tracking, ConvergesFromTheNominalPriorWithinTheFirstWindows) {
  const Scenario s = external_scenario("adult16", "nod", 1.0, 5);
  TrackerOptions o;
  o.init = TrackInit::kNominal;
  const TrackResult r = track_recording(s.nominal, s.rec.info, s.rec.samples, o);
  // The prior is 4 mm / 8 deg off; after the first window the error is measurement-level.
  const Errors e = errors_after(s, r, 0.2, true);
  std::printf("[ track start ] from the nominal prior: after 0.2 s max %.3f mm, RMS %.3f deg\n",
              e.max_p * 1e3, e.rms_o * 180 / kPi);
  EXPECT_LE(e.max_p, 1.5e-3);
  EXPECT_LE(e.rms_o, 0.5 * kPi / 180);
}

TEST(Tracking, StaticSensorsGiveConsistentNisAndNees) {
  const Scenario s = external_scenario("adult16", "", 6.0, 11);
  TrackerOptions o;
  o.custom_noise = true;
  o.ekf.q_position = 1e-12;  // nearly static model for static sensors
  o.ekf.q_rotation = 1e-10;
  o.hop = o.window;  // independent windows: the NIS is then a plain chi-square
  const TrackResult r = track_recording(s.nominal, s.rec.info, s.rec.samples, o);
  const Errors e = errors_after(s, r, 0.5, false);
  std::printf("[ track static ] NIS/dof %.3f, NEES/dof %.3f, RMS %.1f um\n", e.nis_per_dof,
              e.nees / 6, e.rms_p * 1e6);
  EXPECT_GE(e.nis_per_dof, 0.8);
  EXPECT_LE(e.nis_per_dof, 1.25);
  EXPECT_GE(e.nees / 6, 0.5);
  EXPECT_LE(e.nees / 6, 2.0);
}

TEST(Tracking, OutlierBlockIsRejectedByTheGate) {
  Scenario s = external_scenario("adult8", "", 3.0, 13);
  // A 30 pT burst at the carrier of X1's first coil on every axis of S003 in 1.0..1.2 s.
  const Drive& d = s.rec.info.schedule[0].drives[0];
  const int C = static_cast<int>(s.rec.info.channels.size());
  const double fs = s.rec.info.sample_rate;
  for (int c = 0; c < C; ++c) {
    if (s.rec.info.channels[c].sensor != "S003") continue;
    for (long n = std::lround(1.0 * fs); n < std::lround(1.2 * fs); ++n)
      s.rec.samples[static_cast<size_t>(n) * C + c] += 30e-12 * std::sin(2 * kPi * d.frequency * n / fs);
  }
  TrackerOptions o;
  const TrackResult r = track_recording(s.nominal, s.rec.info, s.rec.samples, o);
  int rejected_in = 0, rejected_out = 0, total_out = 0;
  for (const auto& row : r.rows) {
    if (s.nominal.sensor(row.sensor).id != "S003") {
      rejected_out += row.rejected;
      total_out += row.accepted + row.rejected;
    } else if (row.time > 0.95 && row.time < 1.25) {
      rejected_in += row.rejected;
    }
  }
  std::printf("[ track outlier ] rejected %d updates of the corrupted windows, %d of %d elsewhere\n",
              rejected_in, rejected_out, total_out);
  EXPECT_GE(rejected_in, 2);
  EXPECT_LE(rejected_out, total_out / 100 + 1);
  const Errors e = errors_after(s, r, 0.5, false);
  EXPECT_LE(e.max_p, 0.5e-3);  // the outlier did not pull the track away
}

TEST(Tracking, SmootherDoesNotDegradeAndUsuallyImprovesTheTrack) {
  const Scenario s = external_scenario("adult16", "nod", 4.0, 17);
  TrackerOptions o;
  const Errors f = errors_after(s, track_recording(s.nominal, s.rec.info, s.rec.samples, o), 1.0, true);
  o.smooth = true;
  const Errors sm = errors_after(s, track_recording(s.nominal, s.rec.info, s.rec.samples, o), 1.0, true);
  std::printf("[ track smoother ] RMS %.3f mm -> %.3f mm, %.3f deg -> %.3f deg\n", f.rms_p * 1e3,
              sm.rms_p * 1e3, f.rms_o * 180 / kPi, sm.rms_o * 180 / kPi);
  EXPECT_LE(sm.rms_p, f.rms_p * 1.02);
  EXPECT_LE(sm.rms_o, f.rms_o * 1.02);
}

TEST(Tracking, SelfLocalizingNetworkFollowsASlowDrift) {
  const Layout nominal = helmet_preset("adult16");
  const Layout truth = perturb_layout(nominal, 0.004, 8.0 * kPi / 180, 19);
  MotionSpec m;
  m.kind = MotionKind::kDrift;
  RecordingSimOptions o;
  o.duration = 16 * 0.25 * 2;  // two rounds of every sensor as a source
  o.duration_per_source = 0.25;
  o.ambient = "shielded";
  o.layout_at = [truth, m](double t) { return moved_layout(truth, m, t); };
  const SimulatedRecording rec = simulate_recording(truth, o);
  TrackerOptions to;
  to.window = 0.25;
  const TrackResult r = track_recording(nominal, rec.info, rec.samples, to);
  EXPECT_EQ(r.mode, "joint");
  // Shape error per update time (the network's global motion is not observable).
  double s2 = 0, z2 = 0;
  int n = 0;
  for (size_t k = 0; k < r.rows.size(); k += 16) {
    if (r.rows[k].time < 4.0) continue;  // after one full round
    const Layout tl = moved_layout(truth, m, r.rows[k].time);
    std::vector<Vec3d> from, to_;
    for (int i = 0; i < 16; ++i) {
      from.push_back(r.rows[k + i].pose.position);
      to_.push_back(tl.sensors()[i].pose.position);
    }
    const RigidTransform T = fit_rigid(from, to_);
    for (int i = 0; i < 16; ++i) {
      const double e2 = (T.apply(from[i]) - to_[i]).squaredNorm();
      s2 += e2;
      z2 += e2 / r.rows[k + i].covariance.topLeftCorner<3, 3>().trace();
      ++n;
    }
  }
  const double rms = std::sqrt(s2 / n), rms_z = std::sqrt(z2 / n);
  std::printf("[ track network ] joint filter, 16 sensors, drift: RMS shape error %.3f mm, RMS error / std %.2f\n",
              rms * 1e3, rms_z);
  EXPECT_LE(rms, 0.3e-3);
  // Honest: the error after the rigid fit within the reported std (before the flex's
  // process noise was raised tenfold: 1.78 here, and 1.6-3.0 on `opmloc track` of 10 s drifts).
  EXPECT_LE(rms_z, 1.3);
}

TEST(Tracking, ChiSquareQuantileIsAccurate) {
  EXPECT_NEAR(chi2_quantile(0.95, 9), 16.919, 0.05);
  EXPECT_NEAR(chi2_quantile(0.9999, 27), 63.16, 0.5);
  EXPECT_NEAR(chi2_quantile(0.5, 3), 2.366, 0.02);
}

TEST(SE3, TransformedCovarianceMatchesTheSpreadOfTransformedPoses) {
  // Monte-Carlo: poses drawn about x with covariance C (left perturbations), moved by T,
  // have the covariance T.transform_covariance(C) about T x.
  std::mt19937_64 rng(41);
  std::normal_distribution<double> g(0.0, 1.0);
  const SE3 T{exp_so3(Vec3d(0.7, -1.1, 0.4)), Vec3d(0.05, -0.02, 0.11)};
  const Pose x{Vec3d(0.08, 0.03, 0.09), exp_so3(Vec3d(-0.3, 0.2, 0.9))};
  Mat6d A = Mat6d::Zero();
  for (int r = 0; r < 6; ++r)
    for (int c = 0; c <= r; ++c) A(r, c) = (r == c ? 1.0 : 0.4) * (r < 3 ? 1e-3 : 1e-2) * (1 + 0.1 * (r + 2 * c));
  const Mat6d C = A * A.transpose();
  const Pose y = T.apply(x);
  Mat6d S = Mat6d::Zero();
  const int n = 20000;
  for (int k = 0; k < n; ++k) {
    Vec6d z;
    for (int a = 0; a < 6; ++a) z(a) = g(rng);
    const Pose xk = pose_plus(x, A * z);
    const Pose yk = T.apply(xk);
    Vec6d d;
    d.head<3>() = yk.position - y.position;
    d.tail<3>() = log_so3(yk.R * y.R.transpose());
    S += d * d.transpose() / n;
  }
  const Mat6d E = T.transform_covariance(C);
  for (int r = 0; r < 6; ++r)
    for (int c = 0; c < 6; ++c)
      EXPECT_NEAR(S(r, c), E(r, c), 0.05 * std::sqrt(E(r, r) * E(c, c))) << r << "," << c;
}

TEST(Tracking, LayoutFitMovesEachCovarianceIntoTheLayoutFrame) {
  // A window of the 16-sensor helmet reported in a frame turned by 30 deg: the fit brings
  // every pose back onto the layout, and its covariance must turn with it.
  const Layout L = helmet_preset("adult16");
  const SE3 off{exp_so3(Vec3d(0.0, 0.3, 0.45)), Vec3d(0.01, 0.02, -0.03)};
  TrackResult res;
  std::vector<Mat6d> C;
  for (int i = 0; i < L.num_sensors(); ++i) {
    TrackRowOut r;
    r.sensor = SensorIndex(i);
    r.pose = off.apply(L.sensors()[i].pose);
    Mat6d c = Mat6d::Zero();
    c.diagonal() << 1e-8, 4e-8, 9e-8, 1e-6, 4e-6, 9e-6;  // anisotropic: a rotation shows
    c(0, 1) = c(1, 0) = 1e-8;
    r.covariance = off.transform_covariance(c);  // the filter's frame
    C.push_back(c);
    res.rows.push_back(r);
  }
  const std::vector<SE3> fits = fit_windows_to_layout(L, &res);
  ASSERT_EQ(fits.size(), 1u);
  for (int i = 0; i < L.num_sensors(); ++i) {
    EXPECT_LT((res.rows[i].pose.position - L.sensors()[i].pose.position).norm(), 1e-9);
    EXPECT_LT((res.rows[i].covariance - C[i]).norm(), 1e-6 * C[i].norm()) << "sensor " << i;
  }
}

// The one-sensor update (in the pose block's 6 dimensions) and the dense update of a
// filter of two sensors give the same posterior for the shared sensor, from the nominal
// prior (4 mm off: relinearisations) to convergence, with the sensor at either end.
TEST(PoseEkf, OneSensorUpdateMatchesTheDenseUpdateOfTwoSensors) {
  Layout nominal = helmet_preset("adult48");
  add_external_sources(&nominal, 3);
  const Layout truth = perturb_layout(nominal, 0.004, 8.0 * kPi / 180, 5);
  CouplingSimOptions o;
  o.noise_density = 200e-15;
  o.window = 0.2;
  o.max_distance = 1.0;
  const MeasurementGraph g = MeasurementGraph::build(nominal, simulate_couplings(truth, o));
  std::vector<Pose> start, poses;  // the filters' prior; the other ends (truth)
  for (const auto& s : nominal.sensors()) start.push_back(s.pose);
  for (const auto& s : truth.sensors()) poses.push_back(s.pose);
  for (const bool cv : {true, false}) {
    EkfOptions eo;
    eo.constant_velocity = cv;
    PoseEkf one(nominal, {SensorIndex(0)}, start, eo), two(nominal, {SensorIndex(0), SensorIndex(1)}, start, eo);
    int at_receiver = 0, at_source = 0;
    for (int pass = 0; pass < 2; ++pass)
      for (const Edge& e : g.edges()) {
        const bool rcv = e.receiver.value == 0, src = e.source.is_sensor() && e.source.index == 0;
        const bool other = e.receiver.value == 1 || (e.source.is_sensor() && e.source.index == 1);
        if ((!rcv && !src) || other || e.source.is_head_coil()) continue;
        (rcv ? at_receiver : at_source) += 1;
        const UpdateLog a = one.update(e, poses), b = two.update(e, poses);
        ASSERT_EQ(a.accepted, b.accepted);
        EXPECT_NEAR(a.nis, b.nis, 1e-8 * (1 + b.nis));
        EXPECT_NEAR(a.log_likelihood, b.log_likelihood, 1e-8 * (1 + std::abs(b.log_likelihood)));
        const Pose pa = one.pose(SensorIndex(0)), pb = two.pose(SensorIndex(0));
        EXPECT_LT((pa.position - pb.position).norm(), 1e-10);
        EXPECT_LT(log_so3(Mat3d(pa.R * pb.R.transpose())).norm(), 1e-9);  // (acos: only ~1e-8)
        const Mat6d Ca = one.covariance(SensorIndex(0)), Cb = two.covariance(SensorIndex(0));
        EXPECT_LT((Ca - Cb).norm(), 1e-8 * Cb.norm());
        one.predict(0.01);
        two.predict(0.01);
      }
    EXPECT_GT(at_receiver, 4);
    EXPECT_GT(at_source, 4);
  }
}

// Head coils alone measure the head against the sensors, not the sensors: track says
// that no sensor was measured instead of reporting head positions relative to the
// layout's poses in silence.
// The smoother of a self-localizing network: the prediction it runs backwards through is
// the prediction alone (the gauge's pseudo-measurement is an update). Taken after the
// pseudo-measurement, its covariance had a 1e-15 direction beside 1e-3 ones, the gain
// came out ~1e8, and 381 rows of this case were NaN or metres away, labelled ok.
TEST(TrackCli, NetworkSmootherGivesFiniteRowsThatImproveOnTheFilter) {
  const std::string d = test::workdir("track_smooth_");
  std::string err;
  ASSERT_EQ(test::run_cli("layout --preset adult32 --seed 3 --output " + d + "/n.json --truth " + d + "/t.json", &err), 0)
      << err;
  ASSERT_EQ(test::run_cli("simulate --layout " + d + "/t.json --motion slip --duration 10 --seed 5 --output " + d + "/rec",
                          &err),
            0)
      << err;
  for (const char* extra : {"", " --smooth"})
    ASSERT_EQ(test::run_cli("track --layout " + d + "/n.json --recording " + d + "/rec --output " + d + "/t" +
                                (*extra ? "s" : "f") + ".tsv" + extra,
                            &err),
              0)
        << err;
  auto read_rows = [&](const std::string& path) {
    std::ifstream in(path);
    std::string line;
    std::getline(in, line);
    std::vector<std::pair<std::string, double>> rows;  // status, pos_std
    while (std::getline(in, line)) {
      std::vector<std::string> f;
      std::stringstream ss(line);
      for (std::string x; std::getline(ss, x, '\t');) f.push_back(x);
      rows.emplace_back(f.at(14), std::strtod(f.at(15).c_str(), nullptr));
    }
    return rows;
  };
  const auto filtered = read_rows(d + "/tf.tsv"), smoothed = read_rows(d + "/ts.tsv");
  ASSERT_EQ(filtered.size(), smoothed.size());
  int bad = 0;
  double sum_f = 0, sum_s = 0;
  for (size_t k = 0; k < smoothed.size(); ++k) {
    bad += !(std::isfinite(smoothed[k].second) && smoothed[k].second < 0.01);
    sum_f += filtered[k].second;
    sum_s += smoothed[k].second;
  }
  std::printf("[ track network smoother ] %d non-finite or absurd rows of %zu; mean pos_std %.1f um filtered, %.1f um "
              "smoothed\n",
              bad, smoothed.size(), 1e6 * sum_f / filtered.size(), 1e6 * sum_s / smoothed.size());
  EXPECT_EQ(bad, 0);
  EXPECT_LT(sum_s, sum_f);  // the smoother uses the future too
}

// adult16 with three external coil sets: d/n.json (nominal) and d/t.json (truth).
void external_layouts(const std::string& d) {
  std::string err;
  ASSERT_EQ(test::run_cli("layout --preset adult16 --external-sources 3 --seed 2 --output " + d + "/n.json --truth " + d +
                              "/t.json",
                          &err),
            0)
      << err;
}

// A sensor moved by --faults move: during a motion moves in the truth track too (it was
// the motion's alone, and the 2 mm jump showed up as a 2 mm tracking "error").
TEST(TrackCli, AMovedSensorsTruthTrackMovesWithIt) {
  const std::string d = test::workdir("track_move_");
  std::string err;
  ASSERT_NO_FATAL_FAILURE(external_layouts(d));
  for (const char* f : {"", " --faults move:S003/2mm@1.5"})
    ASSERT_EQ(test::run_cli("simulate --layout " + d + "/t.json --motion nod --duration 3 --output " + d + "/r" +
                                (*f ? "m" : "0") + f,
                            &err),
              0)
        << err;
  auto s003 = [&](const std::string& path) {
    std::ifstream in(path);
    std::string line;
    std::getline(in, line);
    std::map<double, Vec3d> out;
    while (std::getline(in, line)) {
      std::stringstream ss(line);
      double t;
      std::string id;
      Vec3d p;
      ss >> t >> id >> p(0) >> p(1) >> p(2);
      if (id == "S003") out[t] = p;
    }
    return out;
  };
  const auto moved = s003(d + "/rm/truth_track.tsv"), still = s003(d + "/r0/truth_track.tsv");
  ASSERT_EQ(moved.size(), still.size());
  double before = 0, after = 1;
  for (const auto& [t, p] : moved) {
    const double dd = (p - still.at(t)).norm();
    if (t < 1.49) before = std::max(before, dd);
    if (t > 1.51) after = std::min(after, dd);
  }
  EXPECT_LT(before, 1e-9);
  EXPECT_NEAR(after, 2e-3, 1e-6);
}

// What would pass silently: a window longer than the recording (refused), a hop longer
// than the window (samples never used), a recording that does not match its description
// (here its sample rate halved: 46 % of the updates rejected, exit 0 and a count only).
TEST(TrackCli, WindowsThatWasteTheDataAndAMismatchedRecordingAreNamed) {
  const std::string d = test::workdir("track_odd_");
  std::string err;
  ASSERT_NO_FATAL_FAILURE(external_layouts(d));
  ASSERT_EQ(test::run_cli("simulate --layout " + d + "/t.json --motion nod --duration 3 --output " + d + "/rec", &err), 0)
      << err;
  const std::string track = "track --layout " + d + "/n.json --output " + d + "/t.tsv --recording " + d + "/rec";
  EXPECT_EQ(test::run_cli(track + " --window 100", &err), 2);
  EXPECT_NE(err.find("--window: 100 s is longer than the recording (3 s)"), std::string::npos) << err;
  ASSERT_EQ(test::run_cli(track + " --hop 0.5", &err), 0) << err;
  EXPECT_NE(err.find("warning: --hop 0.5 s is longer than --window 0.2 s: 60 % of the samples are never used"),
            std::string::npos)
      << err;
  ASSERT_EQ(test::run_cli(track, &err), 0) << err;
  EXPECT_EQ(err.find("rejected by the gate: the recording does not seem to match"), std::string::npos) << err;
  {  // the description says 1000 Hz: every carrier is demodulated at half its frequency
    std::ifstream in(d + "/rec/recording.json");
    std::stringstream ss;
    ss << in.rdbuf();
    std::string j = ss.str();
    const auto at = j.find("\"sample_rate\": 2000");
    ASSERT_NE(at, std::string::npos) << j.substr(0, 200);
    j.replace(at, std::string("\"sample_rate\": 2000").size(), "\"sample_rate\": 1000");
    std::ofstream(d + "/rec/recording.json") << j;
  }
  ASSERT_EQ(test::run_cli(track, &err), 0) << err;
  EXPECT_NE(err.find("rejected by the gate: the recording does not seem to match the layout and its schedule"),
            std::string::npos)
      << err;
}

TEST(TrackCli, HeadCoilsAloneGiveAWarningThatNoSensorWasMeasured) {
  const std::string d = test::workdir("track_hc_");
  std::string err;
  ASSERT_EQ(test::run_cli("layout --preset adult16 --head-coils 3 --output " + d + "/n.json --truth " + d + "/t.json", &err),
            0)
      << err;
  ASSERT_EQ(test::run_cli("simulate --layout " + d + "/t.json --motion slip --duration 2 --output " + d + "/rec", &err), 0)
      << err;
  ASSERT_EQ(test::run_cli("track --layout " + d + "/n.json --recording " + d + "/rec --output " + d + "/t.tsv --head-pos " +
                              d + "/h.pos",
                          &err),
            0)
      << err;
  EXPECT_NE(err.find("warning: no sensor was measured in any window"), std::string::npos) << err;
  EXPECT_NE(err.find("relative to those poses"), std::string::npos) << err;
}
