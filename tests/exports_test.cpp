// The exports (issue 19): the calibration reaches FieldTrip (chanori, tra) and the FIL
// table; a FIL export beside a recording never touches the recording's files; names and
// units as the formats have them. Octave's view of the .mat: tests/check_fieldtrip.sh.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "acquisition/coupling_simulator.h"
#include "io/layout_json.h"
#include "estimation/gauge.h"
#include "io/exports.h"
#include "io/fil_reader.h"
#include "io/helmet_presets.h"
#include "io/tsv_table.h"
#include "network/localize.h"
#include "physics/loop_field.h"
#include "test_util.h"

using namespace opmloc;
using opmloc::test::datasheet;
using opmloc::test::run_cli;

namespace {

const std::string kNominal = test::shared_examples("mini8_nominal_layout.json");
const std::string kCouplings = test::shared_examples("mini8_couplings_noisy.json");

std::string workdir() { return test::workdir("export_"); }

std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

bool exists(const std::string& p) { return std::filesystem::exists(p); }

// Poses of the mini8 helmet (the example couplings), localized by the CLI.
std::string mini8_poses(const std::string& d) {
  std::string err;
  EXPECT_EQ(run_cli("localize --layout " + kNominal + " --couplings " + kCouplings + " --output " + d + "/p.json", &err), 0)
      << err;
  return d + "/p.json";
}

// A FIL recording of the mini8 helmet's channels plus a trigger, as a lab has it.
std::string fil_recording(const std::string& d) {
  const Layout L = read_layout(kNominal);
  FilRaw raw;
  raw.sample_rate = 1000;
  for (int s = 0; s < L.num_sensors(); ++s)
    for (int a = 0; a < L.sensors()[s].model.n(); ++a) {
      raw.names.push_back(L.channel_name(SensorIndex(s), a));
      raw.types.push_back("MEGMAG");
    }
  raw.names.push_back("TRIG1");
  raw.types.push_back("TRIG");
  raw.samples = 50;
  for (long k = 0; k < raw.samples * static_cast<long>(raw.names.size()); ++k) raw.data.push_back(1e-12 * std::sin(0.1 * k));
  std::filesystem::create_directories(d + "/meg");
  write_fil_raw(d + "/meg/sub-01_task-loc_meg.bin", raw);
  return d + "/meg/sub-01_task-loc";
}

// A 16-sensor helmet with 4 head coils (nasion, LPA, RPA and one more), localized:
// poses with a head frame. *nominal: the layout they were localized with.
PosesFile with_head_coils(std::uint64_t seed, Layout* nominal) {
  *nominal = helmet_preset("adult16");
  Layout truth = perturb_layout(*nominal, 0.002, 2 * kPi / 180, 5);
  add_head_coils(nominal, &truth, 4, 0.005, 6);
  CouplingSimOptions so;
  so.noise_density = 100e-15;
  so.seed = seed;
  return localize(*nominal, simulate_couplings(truth, so), LocalizeOptions{});
}

}  // namespace

// The acceptance figure of the issue: a miscalibrated 32-sensor helmet localized with
// --calibrate full; the exported sensing axes and gains against the truth.
TEST(Export, FieldTripChanoriAndTraCarryTheCalibration) {
  Layout nominal = helmet_preset("adult32");
  set_tolerances(&nominal, datasheet());
  const Layout truth = miscalibrate(perturb_layout(nominal, 0.004, 8 * kPi / 180, 19), datasheet(), 1919);
  CouplingSimOptions so;
  so.noise_density = 200e-15;
  so.window = 0.5;
  so.seed = 191;
  LocalizeOptions lo;
  lo.calibration = CalibrationLevel::kFull;
  const PosesFile P = localize(nominal, simulate_couplings(truth, so), lo);
  ASSERT_EQ(P.summary.sensors_ok.value_or(-1), 32);
  const std::vector<ExportChannel> ch = export_channels(P, &nominal);
  ASSERT_EQ(ch.size(), 96u);
  const SE3 T = fit_to_layout(P.sensors, truth);  // the estimate's frame onto the truth's
  double a2 = 0, g2 = 0, n2 = 0, g1 = 0, s2 = 0;
  for (size_t i = 0; i < ch.size(); ++i) {
    g1 += ch[i].gain / truth.sensors()[i / 3].gains[i % 3] - 1;
    s2 += ch[i].gain_std * ch[i].gain_std;
    const Element& t = truth.sensors()[i / 3];
    const Vec3d want = t.pose.R * t.model.measure_axes[i % 3];
    a2 += std::pow(std::acos(std::clamp((T.R * ch[i].direction).dot(want), -1.0, 1.0)), 2);
    g2 += std::pow(ch[i].gain / t.gains[i % 3] - 1, 2);
    const Vec3d nominal_axis = T.R * P.sensors[i / 3].pose.R * nominal.sensors()[i / 3].model.measure_axes[i % 3];
    n2 += std::pow(std::acos(std::clamp(nominal_axis.dot(want), -1.0, 1.0)), 2);
  }
  const double axis_deg = std::sqrt(a2 / ch.size()) * 180 / kPi, gain = std::sqrt(g2 / ch.size());
  const double nominal_deg = std::sqrt(n2 / ch.size()) * 180 / kPi;
  std::printf("[ export ] chanori %.4f deg RMS (nominal axes rotated by the pose: %.3f deg), diag(tra) %.4f %% RMS "
              "(common part %.4f %%; posterior std %.4f %% RMS)\n",
              axis_deg, nominal_deg, 100 * gain, 100 * g1 / ch.size(), 100 * std::sqrt(s2 / ch.size()));
  EXPECT_LT(axis_deg, 0.1);
  EXPECT_GT(nominal_deg, 0.5);  // the calibration is what makes the difference
  // The gains' common scale is not in the couplings (moment x gain against the array's
  // size: docs/calibration.md, weak modes); the priors fix it, and the posterior says so.
  // Beside it the gains are exact to 0.3 %; in all, within twice the posterior std.
  const double common = g1 / ch.size(), rest = std::sqrt(std::max(0.0, gain * gain - common * common));
  EXPECT_LT(rest, 0.003);
  EXPECT_LT(gain, 2 * std::sqrt(s2 / ch.size()));
  // What is exported is the poses file's calibration itself.
  for (size_t i = 0; i < ch.size(); ++i) {
    const CalibrationEstimate& c = *P.sensors[i / 3].calibration;
    EXPECT_EQ(ch[i].gain, c.gains[i % 3]);
    EXPECT_LT((ch[i].direction - c.sensing_axes[i % 3].normalized()).norm(), 1e-15);
  }
  // tra * leadfield predicts the recorded data: a channel reads gain x the field along
  // its sensing axis (here of a magnetic dipole inside the head, in the truth's frame).
  const Vec3d src(0.01, 0.02, 0.04), mom(2e-9, -1e-9, 1e-9);
  double d2 = 0, r2 = 0, u2 = 0;
  for (size_t i = 0; i < ch.size(); ++i) {
    const Element& t = truth.sensors()[i / 3];
    const double rec = t.gains[i % 3] * dipole_field(mom, Vec3d(t.pose.position - src)).dot(t.pose.R * t.model.measure_axes[i % 3]);
    const Vec3d p = T.R * ch[i].position + T.t;
    const double pred = ch[i].gain * dipole_field(mom, Vec3d(p - src)).dot(T.R * ch[i].direction);
    const Vec3d nominal_axis = T.R * P.sensors[i / 3].pose.R * nominal.sensors()[i / 3].model.measure_axes[i % 3];
    const double uncal = dipole_field(mom, Vec3d(p - src)).dot(nominal_axis);
    d2 += rec * rec;
    r2 += (rec - pred) * (rec - pred);
    u2 += (rec - uncal) * (rec - uncal);
  }
  std::printf("[ export ] tra * leadfield explains the data to %.3f %% (nominal axes, tra = identity: %.2f %%)\n",
              100 * std::sqrt(r2 / d2), 100 * std::sqrt(u2 / d2));
  EXPECT_LT(std::sqrt(r2 / d2), 0.01);
  EXPECT_GT(std::sqrt(u2 / d2), 3 * std::sqrt(r2 / d2));
  // The .mat is written from these channels (its content in Octave: check_fieldtrip.sh).
  const std::string d = workdir();
  ExportOptions o{ExportFormat::kFieldTrip, d + "/grad.mat"};
  EXPECT_EQ(export_poses(P, &nominal, o).written, std::vector<std::string>{d + "/grad.mat"});
  // The sensing axes' std is the calibration's (well below the 1 deg prior), and the
  // command exports the same from the poses file (its reader keeps every calibration key).
  write_poses(d + "/p.json", P);
  const std::vector<ExportChannel> again = export_channels(read_poses(d + "/p.json"), &nominal);
  ASSERT_EQ(again.size(), ch.size());
  for (size_t i = 0; i < ch.size(); ++i) {
    const CalibrationEstimate& c = *P.sensors[i / 3].calibration;
    EXPECT_EQ(ch[i].orientation_std, c.sensing_axis_std[i % 3]);
    EXPECT_LT(ch[i].orientation_std, 0.2 * kPi / 180);
    EXPECT_EQ(again[i].orientation_std, ch[i].orientation_std) << i;
    EXPECT_EQ(again[i].gain_std, ch[i].gain_std) << i;
    EXPECT_EQ(again[i].gain, ch[i].gain) << i;
  }
  const CalibrationEstimate& c0 = *P.sensors[0].calibration;
  const PosesFile read_back = read_poses(d + "/p.json");
  const CalibrationEstimate& r0 = *read_back.sensors[0].calibration;
  EXPECT_EQ(r0.coil_moments.size(), c0.coil_moments.size());
  EXPECT_EQ(r0.moment_std, c0.moment_std);
  EXPECT_EQ(r0.coil_axis_std, c0.coil_axis_std);
}

// The regression of the issue: the export overwrote the recording's _channels.tsv and
// dropped its trigger row.
TEST(Export, FilBesideARecordingLeavesItsChannelsTsvByteIdentical) {
  const std::string d = workdir(), P = mini8_poses(d), root = fil_recording(d);
  const std::string before = slurp(root + "_channels.tsv"), json = slurp(root + "_meg.json"), bin = slurp(root + "_meg.bin");
  std::string err;
  ASSERT_EQ(run_cli("export --poses " + P + " --layout " + kNominal + " --format fil --output " + root + "_positions.tsv", &err),
            0)
      << err;
  EXPECT_EQ(slurp(root + "_channels.tsv"), before);
  EXPECT_EQ(slurp(root + "_meg.json"), json);
  EXPECT_EQ(slurp(root + "_meg.bin"), bin);
  EXPECT_NE(err.find("left " + root + "_channels.tsv as it was"), std::string::npos) << err;
  // The recording still reads as it was written: 25 channels (the trigger too), 50 samples;
  // every positions row names one of its channels (MNE's read_raw_fil requires it).
  const FilRaw raw = read_fil_raw(root + "_meg.bin");
  EXPECT_EQ(raw.names.size(), 25u);
  EXPECT_EQ(raw.names.back(), "TRIG1");
  EXPECT_EQ(raw.samples, 50);
  const TsvTable pos = parse_tsv(slurp(root + "_positions.tsv"), "positions");
  ASSERT_EQ(pos.rows.size(), 24u);
  for (size_t k = 0; k < pos.rows.size(); ++k) EXPECT_EQ(pos.rows[k][0], raw.names[k]);
  EXPECT_FALSE(exists(root + "_coordsystem.json"));  // no head coils: no file MNE would stop on
}

TEST(Export, FilUpdateChannelsKeepsEveryRowAndColumn) {
  const std::string d = workdir(), root = fil_recording(d);
  // A lab's table: an extra column, a channel the lab marked bad.
  TsvTable lab = parse_tsv(slurp(root + "_channels.tsv"), "channels");
  const int st = lab.column("status");
  lab.add_column("description", "lab note");
  lab.rows[5][st] = "bad";
  std::ofstream(root + "_channels.tsv", std::ios::binary) << lab.str();
  // One sensor not ok (S003 -> moved): its channels are marked bad by opmloc.
  Json pj = read_json_file(mini8_poses(d));
  pj["sensors"][2]["status"] = "moved";
  std::ofstream(d + "/p2.json") << pj.dump();
  std::string err;
  ASSERT_EQ(run_cli("export --poses " + d + "/p2.json --layout " + kNominal + " --format fil --update-channels --output " +
                        root + "_positions.tsv",
                    &err),
            0)
      << err;
  const TsvTable got = parse_tsv(slurp(root + "_channels.tsv"), "channels");
  ASSERT_EQ(got.rows.size(), lab.rows.size());
  for (size_t c = 0; c < lab.header.size(); ++c) EXPECT_EQ(got.header[c], lab.header[c]);
  for (const char* col : {"status_description", "pos_std_mm", "ori_std_deg", "gain"}) EXPECT_GE(got.column(col), 0) << col;
  const int sd = got.column("status_description"), g = got.column("gain");
  for (size_t r = 0; r < got.rows.size(); ++r) {
    for (const char* keep : {"name", "type", "units", "description"})
      EXPECT_EQ(got.rows[r][got.column(keep)], lab.rows[r][lab.column(keep)]) << r;
    const bool s003 = r >= 6 && r < 9;
    const std::string want_status = s003 ? "bad" : lab.rows[r][st];  // the lab's bad stays bad
    EXPECT_EQ(got.rows[r][st], want_status) << r;
    if (s003) {
      EXPECT_EQ(got.rows[r][sd], "opmloc: sensor moved");
      EXPECT_EQ(got.rows[r][got.column("pos_std_mm")], "n/a");  // no estimate, no std
      EXPECT_EQ(got.rows[r][got.column("ori_std_deg")], "n/a");
    } else if (r < 24) {
      EXPECT_NE(got.rows[r][got.column("pos_std_mm")], "n/a") << r;
    }
  }
  EXPECT_EQ(got.rows.back()[0], "TRIG1");
  EXPECT_EQ(got.rows.back()[g], "n/a");  // not opmloc's channel
  EXPECT_EQ(read_fil_raw(root + "_meg.bin").names.size(), 25u);
  // Again with S003 ok: opmloc's own mark is lifted, the lab's stays.
  ASSERT_EQ(run_cli("export --poses " + d + "/p.json --layout " + kNominal + " --format fil --update-channels --output " +
                        root + "_positions.tsv",
                    &err),
            0)
      << err;
  const TsvTable again = parse_tsv(slurp(root + "_channels.tsv"), "channels");
  EXPECT_EQ(again.rows[6][st], "good");
  EXPECT_EQ(again.rows[5][st], "bad");
  EXPECT_EQ(again.header.size(), got.header.size());
}

TEST(Export, FilRefusesChannelsTheRecordingDoesNotHave) {
  const std::string d = workdir(), P = mini8_poses(d), root = fil_recording(d);
  const std::string before = slurp(root + "_channels.tsv");
  std::string err;
  // The recording's channels are the nominal layout's (S001-X...), not a vendor's.
  Json L = read_json_file(kNominal);
  for (auto& s : L["sensors"]) {
    const std::string id = s["id"];
    s["channels"] = {"FL-" + id + "-bx", "FL-" + id + "-by", "FL-" + id + "-bz"};
  }
  std::ofstream(d + "/vendor.json") << L.dump();
  EXPECT_EQ(run_cli("export --poses " + P + " --layout " + d + "/vendor.json --format fil --output " + root +
                        "_positions.tsv",
                    &err),
            2);
  EXPECT_NE(err.find("_channels.tsv: has no channel \"FL-"), std::string::npos) << err;
  EXPECT_EQ(slurp(root + "_channels.tsv"), before);
  EXPECT_FALSE(exists(root + "_positions.tsv"));  // nothing written on an error
}

TEST(Export, FilNeverRewritesTheRecordingsFiles) {
  const std::string d = workdir(), P = mini8_poses(d), root = fil_recording(d);
  std::string err;
  for (const char* format : {"fil", "spm"})
    for (const char* own : {"_channels.tsv", "_meg.json", "_meg.bin"}) {
      if (std::string(format) == "spm" && std::string(own) != "_channels.tsv") continue;  // spm writes .tsv only
      const std::string before = slurp(root + own);
      EXPECT_EQ(run_cli("export --poses " + P + " --format " + format + " --output " + root + own, &err), 2) << own;
      EXPECT_NE(err.find("--output: \"" + root + own + "\" is the recording's own"), std::string::npos) << err;
      EXPECT_EQ(slurp(root + own), before) << format << " " << own;
    }
  // A coordsystem.json opmloc did not write (the lab's digitization) is the recording's.
  const std::string lab = "{\"MEGCoordinateSystem\": \"Other\", \"HeadCoilCoordinates\": {}}\n";
  std::ofstream(root + "_coordsystem.json") << lab;
  EXPECT_EQ(run_cli("export --poses " + P + " --layout " + kNominal + " --format fil --output " + root + "_positions.tsv", &err),
            2);
  EXPECT_NE(err.find("_coordsystem.json: exists and opmloc did not write it"), std::string::npos) << err;
  EXPECT_EQ(slurp(root + "_coordsystem.json"), lab);
}

// A sensor that is not ok and has no pose in the poses file is exported at its nominal
// pose (marked bad) when the layout is given; without it there is no pose to write, and
// the export is refused instead of putting the sensor at the origin.
TEST(Export, ASensorWithoutAPoseTakesTheNominalOneOrTheExportIsRefused) {
  const std::string d = workdir(), P = mini8_poses(d);
  PosesFile poses = read_poses(P);
  poses.sensors[2].status = Status::kMoved;
  poses.sensors[2].pose = Pose{};
  poses.sensors[2].pose.position.setZero();
  write_poses(d + "/moved.json", poses);
  std::string err;
  for (const char* format : {"fieldtrip", "fil", "spm"}) {
    const std::string out = d + "/m_" + format + (std::string(format) == "fieldtrip" ? ".mat" : "_positions.tsv");
    EXPECT_EQ(run_cli(std::string("export --poses ") + d + "/moved.json --format " + format + " --output " + out, &err), 2);
    EXPECT_NE(err.find(d + "/moved.json: sensors[2] (" + poses.sensors[2].id + "): moved, without a pose"),
              std::string::npos)
        << err;
    EXPECT_FALSE(exists(out));
  }
  const Layout L = read_layout(kNominal);
  const auto ch = export_channels(poses, &L);
  const Vec3d nominal = L.sensor(L.ref(poses.sensors[2].id).sensor()).pose.position;
  int bad = 0;
  for (const auto& c : ch)
    if (c.sensor == poses.sensors[2].id) {
      ++bad;
      EXPECT_FALSE(c.good);
      EXPECT_TRUE(c.position.isApprox(nominal));
      EXPECT_TRUE(std::isnan(c.position_std));
    }
  EXPECT_GT(bad, 0);
}

TEST(Export, NamesFollowTheFormat) {
  const std::string d = workdir(), P = mini8_poses(d);
  std::string err;
  struct Case {
    std::string format, output, needle;
  };
  const std::vector<Case> bad = {{"spm", d + "/x.mat", "--output: the spm format is the positions table"},
                                 {"fieldtrip", d + "/x.tsv", "--output: the fieldtrip format is a MATLAB file"},
                                 {"fil", d + "/foo.tsv", "--output: expected a name ending in _positions.tsv"},
                                 {"fil", d + "/sub-01_meg", "ends in _meg"},
                                 {"fil", d + "/x.mat", "expected a name ending in _positions.tsv"}};
  for (const auto& c : bad) {
    EXPECT_EQ(run_cli("export --poses " + P + " --format " + c.format + " --output " + c.output, &err), 2) << c.output;
    EXPECT_NE(err.find(c.needle), std::string::npos) << err;
    EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << err;
    EXPECT_FALSE(exists(c.output));
  }
  EXPECT_EQ(run_cli("export --poses " + P + " --format fil --output " + d + "/a_positions.tsv", &err), 0) << err;
  EXPECT_TRUE(exists(d + "/a_positions.tsv"));
  EXPECT_FALSE(exists(d + "/a_positions.tsv_positions.tsv"));
  EXPECT_FALSE(exists(d + "/a_channels.tsv"));  // only opmloc's own files
  EXPECT_EQ(run_cli("export --poses " + P + " --format fil --output " + d + "/sub-02", &err), 0) << err;
  EXPECT_TRUE(exists(d + "/sub-02_positions.tsv"));
  EXPECT_EQ(run_cli("export --poses " + P + " --format spm --output " + d + "/s.tsv", &err), 0) << err;
  EXPECT_EQ(slurp(d + "/s.tsv"), slurp(d + "/a_positions.tsv"));
  EXPECT_EQ(run_cli("export --poses " + P + " --format fil --frame head --output " + d + "/h_positions.tsv", &err), 2);
  EXPECT_NE(err.find("--frame: head coordinates are for fieldtrip only"), std::string::npos) << err;
  EXPECT_EQ(run_cli("export --poses " + P + " --format fieldtrip --frame head --output " + d + "/h.mat", &err), 2);
  EXPECT_NE(err.find("--frame: the poses file has no device_to_head"), std::string::npos) << err;
}

// FIL's convention (its recordings, spm_opm_create, MNE's read_raw_fil, FieldTrip's
// opm_fil taking grad.unit from MEGCoordinateUnits): mm, as the sidecar says.
TEST(Export, PositionsTableIsInMillimetresAsItsSidecarSays) {
  const std::string d = workdir(), P = mini8_poses(d);
  std::string err;
  ASSERT_EQ(run_cli("export --poses " + P + " --format fil --output " + d + "/a_positions.tsv", &err), 0) << err;
  const PosesFile poses = read_poses(P);
  const TsvTable t = parse_tsv(slurp(d + "/a_positions.tsv"), "positions");
  ASSERT_EQ(t.header, (std::vector<std::string>{"name", "Px", "Py", "Pz", "Ox", "Oy", "Oz"}));
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(std::stod(t.rows[0][1 + k]), poses.sensors[0].pose.position(k) * 1e3, 1e-6);
  const Json side = read_json_file(d + "/a_positions.json");
  for (const char* c : {"Px", "Py", "Pz"}) EXPECT_EQ(side[c]["Units"], "mm") << c;
}

// With head coils: the coordsystem.json (NAS/LPA/RPA in mm, as MNE reads them) and, for
// FieldTrip, the head frame on request.
TEST(Export, HeadCoilsGiveTheCoordsystemAndTheNeuromagFrame) {
  const std::string d = workdir();
  Layout nominal;
  const PosesFile P = with_head_coils(7, &nominal);
  ASSERT_TRUE(P.device_to_head.has_value());
  ExportOptions o{ExportFormat::kFil, d + "/s_positions.tsv"};
  const ExportResult r = export_poses(P, &nominal, o);
  ASSERT_EQ(r.written.back(), d + "/s_coordsystem.json");
  const Json cs = read_json_file(d + "/s_coordsystem.json");
  EXPECT_EQ(cs["MEGCoordinateUnits"], "mm");
  EXPECT_NEAR(cs["HeadCoilCoordinates"]["NAS"][0].get<double>(), P.head_coils[0].position(0) * 1e3, 1e-9);
  export_poses(P, &nominal, o);  // its own coordsystem.json: rewritten without complaint
  EXPECT_TRUE(exists(d + "/s_coordsystem.json"));
  PosesFile headless = P;  // poses without a head frame: no stale one left from before
  headless.head_coils.clear();
  headless.device_to_head.reset();
  export_poses(headless, &nominal, o);
  EXPECT_FALSE(exists(d + "/s_coordsystem.json"));
  ExportOptions h{ExportFormat::kFieldTrip, d + "/g.mat"};
  h.head_frame = true;
  EXPECT_EQ(export_poses(P, &nominal, h).written.size(), 1u);
}

// Through the command (which guards its inputs): exporting again into the same ROOT
// replaces the earlier export's files, with and without --update-channels; an export
// refused on one of its files writes none (a recording's _channels.tsv stays
// byte-identical); a file given as an input is never replaced, even one an earlier export
// could have written.
TEST(Export, FilExportAgainIntoTheSameRootReplacesItsOwnFilesAndARefusalWritesNothing) {
  const std::string d = workdir();
  Layout nominal;
  PosesFile P = with_head_coils(8, &nominal);
  ASSERT_TRUE(P.device_to_head.has_value());
  write_poses(d + "/p.json", P);
  P.sensors[0].pose.position.x() += 1e-3;  // a second localization, 1 mm apart
  P.head_coils[0].position.x() += 1e-3;
  write_poses(d + "/q.json", P);
  write_layout(d + "/n.json", nominal);
  const auto cmd = [&](const std::string& poses, const std::string& layout) {
    return "export --poses " + d + "/" + poses + " --layout " + layout + " --format fil --output " + d;
  };
  std::string err;
  std::vector<std::string> positions, systems;
  for (const char* run : {"p", "q", "p --update-channels", "q --update-channels"}) {
    const std::string r(run), poses = r.substr(0, 1) + ".json", extra = r.substr(1);
    ASSERT_EQ(run_cli(cmd(poses, d + "/n.json") + "/r_positions.tsv" + extra, &err), 0) << run << ": " << err;
    positions.push_back(slurp(d + "/r_positions.tsv"));
    systems.push_back(slurp(d + "/r_coordsystem.json"));
  }
  EXPECT_NE(positions[0], positions[1]);  // replaced, not kept
  EXPECT_NE(systems[0], systems[1]);
  EXPECT_EQ(positions[0], positions[2]);
  EXPECT_EQ(positions[1], positions[3]);
  // A recording's table beside a root whose sidecar cannot be written (a directory):
  // refused before the first write, the table byte-identical, no positions table.
  const std::string root = fil_recording(d), channels = slurp(root + "_channels.tsv");
  std::filesystem::create_directories(root + "_positions.json");
  const std::string mini8 = mini8_poses(root.substr(0, root.rfind('/')));
  EXPECT_EQ(run_cli("export --poses " + mini8 + " --layout " + kNominal + " --format fil --update-channels --output " +
                        root + "_positions.tsv",
                    &err),
            2);
  EXPECT_NE(err.find("_positions.json: is a directory"), std::string::npos) << err;
  EXPECT_FALSE(exists(root + "_positions.tsv"));
  EXPECT_EQ(slurp(root + "_channels.tsv"), channels);
  // The layout given is the file the export would write as its coordsystem (and looks
  // like an earlier export's): refused, the layout untouched.
  Json lj = read_json_file(d + "/n.json");
  lj["MEGCoordinateSystemDescription"] = "opmloc device frame";
  std::ofstream(d + "/t_coordsystem.json") << lj.dump();
  const std::string layout_text = slurp(d + "/t_coordsystem.json");
  EXPECT_EQ(run_cli(cmd("p.json", d + "/t_coordsystem.json") + "/t_positions.tsv", &err), 2) << err;
  EXPECT_NE(err.find("is also an input"), std::string::npos) << err;
  EXPECT_EQ(slurp(d + "/t_coordsystem.json"), layout_text);
}
