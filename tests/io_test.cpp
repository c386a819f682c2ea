#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>

#include "acquisition/coupling_simulator.h"
#include "io/layout_json.h"
#include "io/fif_writer.h"
#include "io/helmet_presets.h"
#include "io/layout.h"
#include "test_util.h"

using namespace opmloc;

namespace {

const char* kGood = R"({
  "format": "opmloc.layout/1", "frame": "helmet",
  "sensor_model": {
    "measure_axes": [[1,0,0],[0,1,0],[0,0,1]],
    "coils": [
      {"axis": [1,0,0], "type": "helmholtz", "radius": 0.005, "turns": 1, "current": 0.001},
      {"axis": [0,1,0], "type": "loop", "radius": 0.005, "turns": 2, "current": 0.001},
      {"axis": [0,0,1], "type": "dipole", "moment": 1.5e-7, "offset": [0, 0, 0.001]}]},
  "sensors": [
    {"id": "S001", "position": [0.0, 0.0, 0.0965], "axes": [[1,0,0],[0,1,0],[0,0,1]]},
    {"id": "S002", "position": [0.03, 0.0, 0.09], "axes": [[0,1,0],[-1,0,0],[0,0,1]],
     "gains": [1.0, 1.1, 0.9]}],
  "sources": [{"id": "X1", "position": [0, 0, 0.2], "axes": [[1,0,0],[0,1,0],[0,0,1]],
               "coils": [{"axis": [0,0,1], "type": "loop", "radius": 0.02, "turns": 10}]}]
})";

// Parses kGood with one textual substitution; returns the error message or "".
std::string error_after(const std::string& from, const std::string& to) {
  std::string s = kGood;
  const auto pos = s.find(from);
  EXPECT_NE(pos, std::string::npos) << from;
  s.replace(pos, from.size(), to);
  try {
    const Json j = Json::parse(s);
    parse_layout(j, "L.json");
  } catch (const InputError& e) {
    return e.what();
  } catch (const Json::parse_error&) {
    return "json";
  }
  return "";
}

}  // namespace

TEST(LayoutParser, AcceptsTheFullFormat) {
  const Layout L = parse_layout(Json::parse(kGood), "L.json");
  ASSERT_EQ(L.sensors().size(), 2u);
  ASSERT_EQ(L.sources().size(), 1u);
  EXPECT_EQ(L.sensors()[1].gains[1], 1.1);
  EXPECT_EQ(L.sensors()[0].model.coils[1].turns, 2);
  EXPECT_EQ(L.sensors()[0].model.coils[2].type, CoilType::kDipole);
  EXPECT_DOUBLE_EQ(L.sensors()[0].model.coils[2].offset(2), 0.001);
  EXPECT_EQ(L.sources()[0].kind, ElementKind::kFixedSource);
  EXPECT_DOUBLE_EQ(L.sensors()[1].pose.R(1, 0), 1.0);  // x axis [0,1,0] is column 0
}

TEST(LayoutParser, RejectsNonJsonNamingTheFile) {
  const std::string path = testing::TempDir() + "/notjson.json";
  std::ofstream(path) << "{ not json";
  try {
    read_layout(path);
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(path + ": not valid JSON"), std::string::npos) << e.what();
  }
}

TEST(LayoutParser, RejectsMissingKey) {
  const std::string e = error_after(R"("id": "S002", "position": [0.03, 0.0, 0.09], )", R"("id": "S002", )");
  EXPECT_EQ(e, "L.json: sensors[1].position: missing required key");
}

TEST(LayoutParser, RejectsMistypedKey) {
  const std::string e = error_after(R"("radius": 0.005, "turns": 1,)", R"("radius": "5mm", "turns": 1,)");
  EXPECT_EQ(e, "L.json: sensor_model.coils[0].radius: expected a number, got a string");
}

TEST(LayoutParser, RejectsWrongVectorLength) {
  const std::string e = error_after("[0.03, 0.0, 0.09]", "[0.03, 0.0]");
  EXPECT_EQ(e, "L.json: sensors[1].position: expected 3 elements, got 2");
}

TEST(LayoutParser, RejectsDuplicateId) {
  const std::string e = error_after(R"("id": "X1")", R"("id": "S001")");
  EXPECT_EQ(e, "L.json: sources[0].id: duplicate id \"S001\"");
}

TEST(LayoutParser, RejectsNonOrthonormalAxes) {
  const std::string e = error_after("[[0,1,0],[-1,0,0],[0,0,1]]", "[[0,1,0],[-1,0.01,0],[0,0,1]]");
  EXPECT_NE(e.find("L.json: sensors[1].axes: axes are not orthonormal"), std::string::npos) << e;
}

TEST(LayoutParser, AcceptsAxesWithinTolerance) {
  const std::string e = error_after("[[0,1,0],[-1,0,0],[0,0,1]]", "[[0,1,0],[-1,0,0],[0,0,1.0000001]]");
  EXPECT_EQ(e, "");
}

TEST(LayoutParser, RejectsLeftHandedAxes) {
  const std::string e = error_after("[[0,1,0],[-1,0,0],[0,0,1]]", "[[0,1,0],[-1,0,0],[0,0,-1]]");
  EXPECT_EQ(e, "L.json: sensors[1].axes: axes are not right-handed (x cross y != z)");
}

TEST(LayoutParser, RejectsNonPositiveRadius) {
  const std::string e = error_after(R"("radius": 0.005, "turns": 2)", R"("radius": 0, "turns": 2)");
  EXPECT_NE(e.find("L.json: sensor_model.coils[1].radius: 0 m is out of range (0, 1] m"), std::string::npos) << e;
}

TEST(LayoutParser, RejectsNonPositiveTurns) {
  const std::string e = error_after(R"("turns": 10)", R"("turns": -1)");
  EXPECT_NE(e.find("L.json: sources[0].coils[0].turns: -1 turns is out of range (0, 1e+06] turns"), std::string::npos) << e;
}

TEST(LayoutParser, RejectsUnknownCoilType) {
  const std::string e = error_after(R"("type": "loop", "radius": 0.02)", R"("type": "solenoid", "radius": 0.02)");
  EXPECT_NE(e.find("L.json: sources[0].coils[0].type: unknown coil type \"solenoid\""), std::string::npos) << e;
}

TEST(LayoutParser, RejectsGainsOfWrongLength) {
  const std::string e = error_after("[1.0, 1.1, 0.9]", "[1.0, 1.1]");
  EXPECT_EQ(e, "L.json: sensors[1].gains: expected 3 elements, got 2");
}

TEST(LayoutParser, RejectsWrongFormat) {
  const std::string e = error_after("opmloc.layout/1", "opmloc.layout/2");
  EXPECT_NE(e.find("L.json: format: expected \"opmloc.layout/1\""), std::string::npos) << e;
}

TEST(LayoutParser, RoundTripsThroughJson) {
  const Layout L = parse_layout(Json::parse(kGood), "L.json");
  const Layout M = parse_layout(layout_to_json(L), "M.json");
  EXPECT_EQ(layout_to_json(L), layout_to_json(M));
}

TEST(CouplingsCommand, ReproducesTheIndependentExampleToRounding) {
  const Layout L = read_layout(test::shared_examples("mini8_true_layout.json"));
  const CouplingSet ref = read_couplings(test::shared_examples("mini8_couplings_exact.json"), L);
  const CouplingSet ours = simulate_couplings(L, CouplingSimOptions{});
  ASSERT_EQ(ours.measurements.size(), ref.measurements.size());
  double worst = 0;
  for (size_t k = 0; k < ref.measurements.size(); ++k) {
    const auto& a = ref.measurements[k];
    const auto& b = ours.measurements[k];
    ASSERT_EQ(a.source, b.source);
    ASSERT_EQ(a.receiver, b.receiver);
    worst = std::max(worst, (a.coupling - b.coupling).norm() / a.coupling.norm());
  }
  std::printf("[ mini8 ] worst relative difference to the independent couplings: %.3g\n", worst);
  EXPECT_LE(worst, 1e-9);
}

TEST(CouplingsCommand, NoiseHasTheRequestedSigma) {
  const Layout L = helmet_preset("adult32");
  CouplingSimOptions clean, noisy;
  noisy.noise_density = 200e-15;
  noisy.window = 0.2;
  const CouplingSet a = simulate_couplings(L, clean), b = simulate_couplings(L, noisy);
  double s2 = 0;
  int n = 0;
  for (size_t k = 0; k < a.measurements.size(); ++k) {
    s2 += (a.measurements[k].coupling - b.measurements[k].coupling).squaredNorm();
    n += static_cast<int>(a.measurements[k].coupling.size());
  }
  const double sigma = 200e-15 / std::sqrt(0.2);
  EXPECT_NEAR(std::sqrt(s2 / n) / sigma, 1.0, 0.03);  // 4 sigma of the ratio for ~9000 entries
  EXPECT_DOUBLE_EQ(std::sqrt(b.measurements[0].covariance(0, 0)), sigma);
}

using opmloc::test::run_cli;

TEST(Cli, BadLayoutGivesOneLineAndNonZeroExit) {
  const std::string path = testing::TempDir() + "/bad_layout.json";
  std::string s = kGood;
  s.replace(s.find("\"helmholtz\""), 11, "\"coil\"");
  std::ofstream(path) << s;
  std::string err;
  const int rc = run_cli("couplings --layout " + path + " --output " + testing::TempDir() + "/c_bad_layout.json", &err);
  EXPECT_EQ(rc, 2);
  EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << err;
  EXPECT_NE(err.find(path + ": sensor_model.coils[0].type: unknown coil type"), std::string::npos) << err;
}

TEST(Cli, MissingFileGivesOneLineAndNonZeroExit) {
  std::string err;
  const int rc = run_cli("couplings --layout /nonexistent/L.json --output " + testing::TempDir() + "/c_missing.json", &err);
  EXPECT_EQ(rc, 2);
  EXPECT_EQ(err, "opmloc: /nonexistent/L.json: cannot open file for reading\n");
}

// An option given with a value the command cannot use is refused by name, never replaced
// by the default (simulate --motion once took --duration -5 as "unset": 10 s); a file
// output that cannot be written is refused before the work, not after it.
TEST(Cli, OptionValuesAreRefusedByNameNeverReplacedByADefault) {
  const std::string d = test::workdir("cli_values_");
  write_layout(d + "/cli_mini.json", helmet_preset("adult16"));
  std::string err;
  for (const char* dur : {"-5", "0", "-0.001"}) {
    EXPECT_EQ(run_cli("simulate --layout " + d + "/cli_mini.json --motion slip --duration " + dur + " --output " + d +
                          "/cli_rec_bad",
                      &err),
              2)
        << dur;
    EXPECT_NE(err.find("--duration: with --motion, expected a positive duration"), std::string::npos) << err;
    EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << err;
  }
  EXPECT_FALSE(std::filesystem::exists(d + "/cli_rec_bad"));
  EXPECT_EQ(run_cli("plan --layout " + d + "/cli_mini.json --output " + d + "/no_such_dir/plan.json", &err), 2);
  EXPECT_NE(err.find("no_such_dir/plan.json: cannot write in"), std::string::npos) << err;
  EXPECT_EQ(err.find("planning"), std::string::npos) << err;  // refused before the search
  EXPECT_EQ(run_cli("plan --layout " + d + "/cli_mini.json --output " + d + "/p.json --waveforms " + d + "/cli_mini.json",
                    &err),
            2);
  EXPECT_NE(err.find("--waveforms: "), std::string::npos) << err;
  // The other long commands: refused on their output before reading their inputs (the
  // couplings and recordings named here do not exist).
  for (const std::string& cmd :
       {"localize --layout " + d + "/cli_mini.json --couplings " + d + "/none.json --output " + d + "/no_such_dir/p.json",
        "demodulate " + d + "/no_recording --output " + d + "/no_such_dir/c.json",
        "track --layout " + d + "/cli_mini.json --recording " + d + "/no_recording --output " + d + "/no_such_dir/t.tsv",
        "crb --layout " + d + "/cli_mini.json --output " + d + "/no_such_dir/b.json"}) {
    EXPECT_EQ(run_cli(cmd, &err), 2) << cmd;
    EXPECT_NE(err.find("no_such_dir/"), std::string::npos) << cmd << ": " << err;
    EXPECT_NE(err.find(": cannot write in "), std::string::npos) << cmd << ": " << err;
  }
  EXPECT_EQ(run_cli("localize --layout " + d + "/cli_mini.json --couplings " + d + "/none.json --output " + d +
                        "/same.json --write-layout " + d + "/same.json --calibrate full",
                    &err),
            2);
  EXPECT_NE(err.find("--write-layout: " + d + "/same.json is also the --output file"), std::string::npos) << err;
}

// Options that contradict each other are refused, never one of them silently dropped:
// a trigger and a t0 for time 0, a played program and the protocol options it fixes.
TEST(Cli, ContradictoryOptionsAreRefusedNotDropped) {
  const std::string d = test::workdir("cli_contra_");
  write_layout(d + "/cli_mini.json", helmet_preset("adult16"));
  std::string err;
  ASSERT_EQ(run_cli("schedule --layout " + d + "/cli_mini.json --output " + d + "/s.json", &err), 0) << err;
  for (const char* flag : {"--protocol tdm", "--band 1,45", "--duration-per-source 0.1", "--fdm-frequencies 20,30,40"}) {
    EXPECT_EQ(run_cli("simulate --layout " + d + "/cli_mini.json --schedule " + d + "/s.json " + flag + " --output " + d +
                          "/rec",
                      &err),
              2)
        << flag;
    EXPECT_NE(err.find("excludes --schedule"), std::string::npos) << err;
    EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << err;
  }
  EXPECT_FALSE(std::filesystem::exists(d + "/rec"));
  for (const char* cmd : {"demodulate x.fif --output c.json", "clean x.fif --layout l.json --schedule s.json --output c.fif"}) {
    EXPECT_EQ(run_cli(std::string(cmd) + " --trigger STI101 --t0 0.3", &err), 2) << cmd;
    EXPECT_NE(err.find("--trigger excludes --t0"), std::string::npos) << err;
  }
}

// Options that would silently do nothing, or something else than asked, are refused
// naming the flag: a duration too short for every source to emit once, a move after the
// recording's end, a negative seed (it wrapped to 2^64 - 1), a scale reference of a
// sensor's calibration when nothing is calibrated.
TEST(Cli, OptionsThatWouldSilentlyDoNothingAreRefused) {
  const std::string d = test::workdir("cli_nothing_");
  write_layout(d + "/l.json", helmet_preset("adult16"));
  std::string err;
  EXPECT_EQ(run_cli("simulate --layout " + d + "/l.json --duration 5 --output " + d + "/rec", &err), 2);
  EXPECT_NE(err.find("--duration: 5 s holds the spans of 10 of the 16 sources"), std::string::npos) << err;
  // Fixed sources emit continuously with --motion: no protocol to set.
  ASSERT_EQ(run_cli("layout --preset adult16 --external-sources 3 --output " + d + "/x.json --truth " + d + "/xt.json",
                    &err),
            0)
      << err;
  EXPECT_EQ(run_cli("simulate --layout " + d + "/xt.json --motion nod --duration 1 --protocol tdm --output " + d + "/rec",
                    &err),
            2);
  EXPECT_NE(err.find("--protocol: with --motion, the layout's fixed sources"), std::string::npos) << err;
  // Moving, the sources rotate for as long as asked (a network tracked through 2 s).
  EXPECT_EQ(run_cli("simulate --layout " + d + "/l.json --motion drift --duration 2 --output " + d + "/mov", &err), 0)
      << err;
  EXPECT_EQ(run_cli("simulate --layout " + d + "/l.json --faults move:S003/2mm@30 --output " + d + "/rec", &err), 2);
  EXPECT_NE(err.find("--faults: move:S003 at 30 s: the recording ends at 8 s"), std::string::npos) << err;
  EXPECT_FALSE(std::filesystem::exists(d + "/rec"));
  EXPECT_EQ(run_cli("layout --preset adult16 --seed -1 --output " + d + "/x.json", &err), 2);
  EXPECT_NE(err.find("--seed"), std::string::npos) << err;
  EXPECT_EQ(run_cli("layout --preset adult16 --output " + d + "/x.json --truth " + d + "/x.json", &err), 2);
  EXPECT_NE(err.find("--truth: the same file as --output"), std::string::npos) << err;
  EXPECT_EQ(run_cli("layout --preset adult16 --flex-mm 3 --output " + d + "/x.json", &err), 0) << err;
  EXPECT_NE(err.find("warning: --flex-mm shapes the true layout, which only --truth writes"), std::string::npos) << err;
  ASSERT_EQ(run_cli("simulate --layout " + d + "/l.json --duration 9 --output " + d + "/rec", &err), 0) << err;
  ASSERT_EQ(run_cli("demodulate " + d + "/rec --output " + d + "/c.json", &err), 0) << err;
  EXPECT_EQ(run_cli("localize --layout " + d + "/l.json --couplings " + d + "/c.json --scale-reference S001 --output " +
                        d + "/p.json",
                    &err),
            2);
  EXPECT_NE(err.find("--scale-reference: \"S001\" trusts that sensor's gains"), std::string::npos) << err;
  EXPECT_EQ(run_cli("localize --layout " + d + "/l.json --couplings " + d + "/c.json --scale-reference S001,S002=0.03 "
                        "--output " + d + "/p.json",
                    &err),
            0)
      << err;
}

// Errors name the flag or the file they come from, alone on their line: a sample rate
// too low for the program (before anything is written), a poses value, a file of another
// kind given as a layout (no warnings about its keys first).
TEST(Cli, ErrorsNameTheirFlagOrFileAndComeAlone) {
  const std::string d = test::workdir("cli_names_");
  write_layout(d + "/l.json", helmet_preset("adult16"));
  std::string err;
  ASSERT_EQ(run_cli("plan --layout " + d + "/l.json --output " + d + "/p.json --target-axis-deg 0.5", &err), 0) << err;
  EXPECT_EQ(run_cli("simulate --layout " + d + "/l.json --schedule " + d + "/p.json --sample-rate 150 --output " + d +
                        "/rec",
                    &err),
            2);
  EXPECT_NE(err.find("--sample-rate: 150 Hz cannot play " + d + "/p.json"), std::string::npos) << err;
  EXPECT_FALSE(std::filesystem::exists(d + "/rec"));
  EXPECT_EQ(run_cli("localize --layout " + d + "/p.json --couplings " + d + "/p.json --output " + d + "/x.json", &err), 2);
  EXPECT_NE(err.find("p.json: format: expected \"opmloc.layout/1\""), std::string::npos) << err;
  EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << err;
  EXPECT_EQ(run_cli("plan --layout " + d + "/l.json --output " + d + "/q.json --target-position-um 1e5", &err), 2);
  EXPECT_NE(err.find("--target-position-um: "), std::string::npos) << err;
  EXPECT_EQ(run_cli("clean x.fif --layout " + d + "/l.json --schedule " + d + "/p.json --t0 0 --output " + d + "/c.json",
                    &err),
            2);
  EXPECT_NE(err.find("--output: the cleaned recording is a FIF file"), std::string::npos) << err;
}

// A new FIF file (a FIL recording cleaned): what the reader gets back is what was written
// (names longer than the struct's 15 characters through the extended channel info,
// float32 samples, calibration), and bad input is refused by name.
TEST(FifWriter, NewFileReadsBackWithLongNamesAndFloat32Samples) {
  NewFifRaw f;
  f.sample_rate = 1200;
  f.line_frequency = 60;
  const std::vector<std::string> names{"G2-17-TAN", "a-channel-name-of-24-chs", "TRIG1"};
  for (size_t k = 0; k < names.size(); ++k) {
    FifChannel c;
    c.name = names[k];
    c.kind = k < 2 ? 1 : 3;
    c.unit = k < 2 ? 112 : 107;
    c.coil_type = k < 2 ? 8002 : 0;
    c.cal = k == 2 ? 0.5f : 1.0f;
    c.loc[2] = 0.09f;
    f.channels.push_back(c);
  }
  f.samples = 2500;  // three data buffers of at most one second
  std::vector<double> x(f.samples * names.size());
  for (size_t i = 0; i < x.size(); ++i) x[i] = (i % 3 == 2 ? 5.0 : 1e-12) * std::sin(0.01 * static_cast<double>(i));
  f.data = &x;
  f.bads = {"G2-17-TAN"};
  const std::string bytes = new_fif_raw(f, {{0.5, 0.25, "BAD_x", {"G2-17-TAN"}}}, "new.fif");
  const FifRaw back = parse_fif_raw(bytes, "new.fif");
  ASSERT_EQ(back.channels.size(), names.size());
  for (size_t k = 0; k < names.size(); ++k) EXPECT_EQ(back.channels[k].name, names[k]);
  EXPECT_EQ(back.channels[0].coil_type, 8002);
  EXPECT_FLOAT_EQ(back.channels[0].loc[2], 0.09f);
  EXPECT_EQ(back.sample_rate, 1200);
  ASSERT_EQ(back.samples, f.samples);
  for (size_t i = 0; i < x.size(); ++i) ASSERT_NEAR(back.data[i], x[i], 1e-7 * std::abs(x[i]) + 1e-30) << i;
  f.channels[1].name = "has:colon";
  EXPECT_THROW(new_fif_raw(f, {}, "new.fif"), InputError);
  f.channels[1].name = "ok";
  f.samples = 10;
  EXPECT_THROW(new_fif_raw(f, {}, "new.fif"), InputError);
}

// ---------------------------------------------------------------------------------------
// The poses file's summary (io/run_summary.h): typed in memory, the same keys on disk.

#include "io/poses_io.h"

namespace {

opmloc::RunSummary joint_run() {
  using namespace opmloc;
  RunSummary s;
  s.method = "joint";
  JointSummary j;
  j.termination = "CONVERGENCE: next Gauss-Newton step";
  j.usable = true;
  j.initial_cost = 1.5e6;
  j.final_cost = 2345.25;
  j.chi2 = 4690.5;
  j.chi2_per_dof = 1.0125;
  j.dof = 4633;
  j.chi2_quantile = 1.068;
  j.inflation = 1.0;
  j.model_error = "chi2";
  j.worst = {{"S003", 1.7}, {"S017", 1.4}};
  j.iterations = 4;
  j.residuals = 4800;
  j.parameters = 384;
  j.gauge = "centroid";
  j.seconds = 0.75;
  s.joint = j;
  PatentSummary p;
  p.pairs_ok = 700;
  p.pairs_ambiguous = 3;
  p.frames_placed = 64;
  p.frames_total = 64;
  p.reference = "S001";
  p.seconds = 0.25;
  s.patent = p;
  s.calibration = "full";
  s.bound_rms_position = 4.3e-5;
  s.bound_rms_position_known_calibration = 2.6e-5;
  s.weak_modes = "a common scale";
  s.warnings = {"one", "two"};
  s.sensors_ok = 63;
  s.sensors_total = 64;
  s.measurements = 4032;
  s.time_s = 1.0;
  s.demo = TruthCheck{3e-5, 1e-3, 2.9e-5, 9e-4};
  return s;
}

}  // namespace

TEST(RunSummary, AJointRunWritesTheContractsKeysAndReadsBackToTheSameDocument) {
  using namespace opmloc;
  const Json j = run_summary_to_json(joint_run());
  EXPECT_EQ(j["method"], "joint");
  EXPECT_EQ(j["sensors_ok"], 63);
  EXPECT_EQ(j["initialisation"]["pairs_hemisphere_ambiguous"], 3);
  EXPECT_EQ(j["initialisation"]["time_s"], 0.25);
  EXPECT_EQ(j["worst_sensors"][1]["id"], "S017");
  EXPECT_EQ(j["chi2_quantile_999"], 1.068);
  EXPECT_EQ(j["demo"]["crb_rms_orientation"], 9e-4);
  const RunSummary r = run_summary_from_json(j);
  ASSERT_TRUE(r.joint && r.patent && r.demo);
  EXPECT_TRUE(r.other.empty()) << r.other;
  EXPECT_EQ(r.joint->worst.size(), 2u);
  EXPECT_EQ(r.patent->reference, "S001");
  EXPECT_DOUBLE_EQ(r.joint->seconds, 0.75);
  EXPECT_EQ(run_summary_to_json(r), j);
}

TEST(RunSummary, PatentAndBoundRunsReadBackToTheSameDocument) {
  using namespace opmloc;
  RunSummary p;
  p.method = "patent";
  p.patent = PatentSummary{10, 1, 2, 3, 8, 9, "S002", 0.5};
  p.patent_fit = FitConsistency{3.5, true, 3.5};
  p.time_s = 0.5;
  p.sensors_ok = 8;
  p.sensors_total = 9;
  p.measurements = 72;
  const Json jp = run_summary_to_json(p);
  EXPECT_EQ(jp["pairs_failed"], 3);
  EXPECT_EQ(jp["model_mismatch"], true);
  const RunSummary rp = run_summary_from_json(jp);
  EXPECT_TRUE(rp.model_mismatch());
  EXPECT_TRUE(rp.other.empty()) << rp.other;
  EXPECT_EQ(run_summary_to_json(rp), jp);
  RunSummary b;
  b.bound = BoundSummary{2e-13, 0.5, 0.08, "gains", "centroid", 2.5e-5, 4e-4, 0.0, 1e-3};
  const Json jb = run_summary_to_json(b);
  EXPECT_EQ(jb["calibration"], "gains");
  EXPECT_EQ(jb["noise_density"], 2e-13);
  const RunSummary rb = run_summary_from_json(jb);
  ASSERT_TRUE(rb.bound);
  EXPECT_FALSE(rb.joint || rb.patent);
  EXPECT_EQ(run_summary_to_json(rb), jb);
}

TEST(RunSummary, KeysItCannotReadAreKeptWhenTheFileIsWrittenAgain) {
  using namespace opmloc;
  Json j = run_summary_to_json(joint_run());
  j["vendor"] = Json{{"site", "Saclay"}, {"nothing", nullptr}};
  j["sensors_ok"] = "many";                       // a known key with a value it cannot read
  j["initialisation"]["seed_of_the_lab"] = 7;      // an unknown key inside a known object
  j["demo"]["extra"] = true;
  const RunSummary r = run_summary_from_json(j);
  EXPECT_FALSE(r.sensors_ok);
  EXPECT_FALSE(r.other.empty());
  EXPECT_EQ(run_summary_to_json(r), j);
  Json old = run_summary_to_json(joint_run());  // an earlier version's keys: fewer of them
  for (const char* k : {"chi2_quantile_999", "model_error", "worst_sensors", "covariance_inflation"}) old.erase(k);
  old["initialisation"].erase("time_s");
  old["warnings"] = Json::array();        // empty values opmloc itself never writes
  old["weak_modes"] = "";
  old["dof"] = 1LL << 40;                 // beyond an int
  old["chi2"] = 4690;                     // an integer where opmloc writes a float
  const RunSummary ro = run_summary_from_json(old);
  EXPECT_EQ(run_summary_to_json(ro), old) << run_summary_to_json(ro).dump() << "\n" << old.dump();
  for (const Json& odd : {Json(5), Json::array({1, 2}), Json("text")}) {
    const RunSummary o = run_summary_from_json(odd);
    EXPECT_EQ(run_summary_to_json(o), odd);
  }
}

// Python's json.dump writes NaN and Infinity, which JSON does not have: refused with the
// reason, and only then (an ordinary typo gets no such hint).
TEST(Json, NaNAndInfinityLiteralsAreRefusedWithTheReason) {
  for (const char* text : {"{\"x\": NaN}", "{\"x\": [1, Infinity]}", "{\"x\": [1,-Infinity]}"}) {
    try {
      parse_json_text(text, "f.json");
      ADD_FAILURE() << text;
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find("f.json: not valid JSON"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("JSON has no NaN or Infinity"), std::string::npos) << e.what();
    }
  }
  try {
    parse_json_text("{\"x\": nope}", "f.json");
    ADD_FAILURE();
  } catch (const InputError& e) {
    EXPECT_EQ(std::string(e.what()).find("NaN"), std::string::npos) << e.what();
  }
}

// --quiet mutes progress and summaries, not what went wrong: a fault line survives it.
TEST(Cli, QuietKeepsFaultAndWarningLines) {
  const std::string d = test::workdir("cli_quiet_");
  std::string err;
  ASSERT_EQ(run_cli("layout --preset adult16 --output " + d + "/n.json --truth " + d + "/t.json", &err), 0) << err;
  ASSERT_EQ(run_cli("-q simulate --layout " + d + "/t.json --ambient shielded --duration-per-source 0.2 --faults "
                    "swap:S003,S009 --output " + d + "/rec",
                    &err),
            0)
      << err;
  ASSERT_EQ(run_cli("-q demodulate " + d + "/rec --output " + d + "/c.json", &err), 0) << err;
  ASSERT_EQ(run_cli("-q localize --layout " + d + "/n.json --couplings " + d + "/c.json --output " + d + "/p.json", &err), 0)
      << err;
  EXPECT_NE(err.find("fault: swapped S003,S009"), std::string::npos) << err;
  EXPECT_EQ(err.find("joint:"), std::string::npos) << err;  // the summary stays muted
}
