// Regression tests of the hardening issue: every reproducer of a bad input, a failed
// write or a failed solve ends with exit 2 and one line naming file, key and reason, and
// nothing the user had is lost. CLI-level (the contract users and scripts see), on the
// 8-sensor helmet of tests/data; each test works in its own temporary directory.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <regex>

#include "acquisition/coupling_simulator.h"
#include "io/layout_json.h"
#include "io/helmet_presets.h"
#include "io/json_util.h"
#include "network/localize.h"
#include "test_util.h"

using namespace opmloc;
using opmloc::test::expect_input_error;
using opmloc::test::load;
using opmloc::test::run_cli;
using opmloc::test::save;
using opmloc::test::slurp;

namespace {

const std::string kTrue = test::shared_examples("mini8_true_layout.json");
const std::string kNominal = test::shared_examples("mini8_nominal_layout.json");

// A fresh directory per test (ctest runs tests as parallel processes).
std::string workdir() { return test::workdir("hard_"); }



// A small fdm recording of the mini8 helmet (0.2 s per source).
std::string simulate(const std::string& dir) {
  std::string err;
  const std::string rec = dir + "/rec";
  EXPECT_EQ(run_cli("simulate --layout " + kTrue + " --duration-per-source 0.2 --output " + rec, &err), 0) << err;
  return rec;
}

// Rewrites the recording's sidecar with `edit` applied.
template <class F>
void edit_sidecar(const std::string& rec, F edit) {
  Json j = load(rec + "/recording.json");
  edit(j);
  save(rec + "/recording.json", j);
}

std::string npy_with_header(const std::string& shape) {
  std::string header = "{'descr': '<f8', 'fortran_order': False, 'shape': (" + shape + "), }";
  header.append((64 - (10 + header.size() + 1) % 64) % 64, ' ');
  header.push_back('\n');
  std::string b("\x93NUMPY\x01\x00", 8);
  b.push_back(static_cast<char>(header.size() & 0xff));
  b.push_back(static_cast<char>(header.size() >> 8));
  return b + header;
}

}  // namespace

// --- memory safety: shapes the tracker and the demodulator used to trust -------------

TEST(Hardening, TrackRejectsASpanWithoutDrives) {
  const std::string rec = simulate(workdir());
  edit_sidecar(rec, [](Json& j) { j["schedule"][0]["drives"] = Json::array(); });
  std::string err;
  const int rc = run_cli("track --layout " + kNominal + " --recording " + rec + " --output " + rec + "/../t.tsv", &err);
  expect_input_error(rc, err, rec + "/recording.json: schedule[0].drives: no drive");
}

TEST(Hardening, TrackRejectsOneDriveForAThreeCoilSource) {
  const std::string rec = simulate(workdir());
  edit_sidecar(rec, [](Json& j) { j["schedule"][0]["drives"] = Json::array({j["schedule"][0]["drives"][0]}); });
  std::string err;
  const int rc = run_cli("track --layout " + kNominal + " --recording " + rec + " --output " + rec + "/../t.tsv", &err);
  expect_input_error(rc, err, "schedule[0].drives: 1 of the source's 3 coils are driven");
}

TEST(Hardening, LayoutRejectsFourChannelNamesForThreeAxes) {
  const std::string d = workdir();
  Json L = load(kNominal);
  L["sensors"][0]["channels"] = {"a", "b", "c", "d"};
  save(d + "/L.json", L);
  std::string err;
  expect_input_error(run_cli("crb --layout " + d + "/L.json", &err), err, "sensors[0].channels: expected 3 elements, got 4");
}

TEST(Hardening, DemodulateRejectsNegativeAndHugeSizes) {
  const std::string rec = simulate(workdir());
  for (const std::string opt : {"--harmonics -1", "--harmonics -3", "--harmonics 100000", "--poly-degree -5",
                                "--poly-degree 1000000"}) {
    std::string err;
    expect_input_error(run_cli("demodulate " + rec + " --output " + rec + "/../c.json " + opt, &err), err,
                       opt.substr(0, opt.find(' ')) + ": expected");
  }
}

// --- exit status ----------------------------------------------------------------------

TEST(Hardening, NumberOverflowIsAnInputError) {
  const std::string d = workdir();
  std::string s = slurp(kNominal);
  s.replace(s.find("0.005"), 5, "1e400");
  std::ofstream(d + "/L.json") << s;
  std::string err;
  expect_input_error(run_cli("crb --layout " + d + "/L.json", &err), err, d + "/L.json: not valid JSON: number overflow");
}

TEST(Hardening, DirectoryGivenAsAnInputFile) {
  const std::string d = workdir();
  std::string err;
  expect_input_error(run_cli("crb --layout " + d, &err), err, d + ": is a directory, not a file");
  expect_input_error(run_cli("localize --layout " + kNominal + " --couplings " + d + " --output " + d + "/../p.json", &err),
                     err, d + ": is a directory, not a file");
}

TEST(Hardening, WrongTypeUnderTheSidecarsSimulationKey) {
  const std::string rec = simulate(workdir());
  edit_sidecar(rec, [](Json& j) { j["simulation"]["line_frequency"] = "fifty"; });
  std::string err;
  expect_input_error(run_cli("demodulate " + rec + " --output " + rec + "/../c.json", &err), err,
                     "recording.json: simulation.line_frequency: expected a number");
}

TEST(Hardening, NpyShapesTooLongOrTooLargeAreInputErrors) {
  const std::string rec = simulate(workdir());
  const std::string cols = std::to_string(load(rec + "/recording.json")["channels"].size());
  std::string err;
  std::ofstream(rec + "/samples.npy", std::ios::binary) << npy_with_header("123456789012345678901234567890, " + cols);
  expect_input_error(run_cli("demodulate " + rec + " --output " + rec + "/../c.json", &err), err,
                     "samples.npy: shape: dimension");
  // Allowed dimensions, but no data behind them: refused before allocating 200 GB.
  std::ofstream(rec + "/samples.npy", std::ios::binary) << npy_with_header("1000000000, " + cols);
  expect_input_error(run_cli("demodulate " + rec + " --output " + rec + "/../c.json", &err), err,
                     "samples.npy: truncated data");
}

TEST(Hardening, HugeDurationsAreInputErrorsNotBadAlloc) {
  const std::string d = workdir();
  std::string err;
  expect_input_error(run_cli("simulate --layout " + kTrue + " --duration-per-source 1e9 --output " + d + "/r", &err), err,
                     "--duration-per-source");
}

TEST(Hardening, CommandLineParseErrorsAreOneLineExitTwo) {
  std::string err;
  expect_input_error(run_cli("crb --layout " + kTrue + " --window abc", &err), err, "--window");
  expect_input_error(run_cli("crb --layout " + kTrue + " --no-such-flag", &err), err, "no-such-flag");
  expect_input_error(run_cli("no-such-command", &err), err, "no-such-command");
}

TEST(Hardening, SolverLibrariesStaySilentUnlessVerbose) {
  const std::string d = workdir();
  std::string err;
  ASSERT_EQ(run_cli("localize --layout " + kNominal + " --couplings " + test::shared_examples("mini8_couplings_noisy.json") +
                        " --output " + d + "/p.json",
                    &err),
            0)
      << err;
  EXPECT_FALSE(std::regex_search(err, std::regex(R"((^|\n)[IWEF]\d{4} )"))) << "glog output: " << err;
}

// --- silent wrong output ----------------------------------------------------------------

TEST(Hardening, AbsurdPhysicalValuesAreInputErrors) {
  const std::string d = workdir();
  std::string err;
  Json L = load(kTrue);
  L["sensor_model"]["coils"][0]["radius"] = 1e308;
  save(d + "/radius.json", L);
  expect_input_error(run_cli("couplings --layout " + d + "/radius.json --output " + d + "/c.json", &err), err,
                     "sensor_model.coils[0].radius: 1e+308 m is out of range");
  for (const std::string v : {"inf", "nan", "-1", "1e300"})
    expect_input_error(run_cli("couplings --layout " + kTrue + " --noise-density " + v + " --output " + d + "/c.json", &err),
                       err, "--noise-density");
  expect_input_error(run_cli("crb --layout " + kTrue + " --window 1e300", &err), err, "--window");
}

TEST(Hardening, AbsurdSamplesAndSampleRatesAreInputErrors) {
  const std::string rec = simulate(workdir());
  std::string err;
  edit_sidecar(rec, [](Json& j) { j["sample_rate"] = 1e-308; });
  expect_input_error(run_cli("demodulate " + rec + " --output " + rec + "/../c.json", &err), err,
                     "recording.json: sample_rate: 1e-308 Hz is out of range");
  const std::string rec2 = rec + "2";
  ASSERT_EQ(run_cli("simulate --layout " + kTrue + " --duration-per-source 0.2 --output " + rec2, &err), 0) << err;
  std::string npy = slurp(rec2 + "/samples.npy");
  const double huge = 1e308;
  std::memcpy(npy.data() + npy.size() - 8, &huge, 8);
  std::ofstream(rec2 + "/samples.npy", std::ios::binary) << npy;
  expect_input_error(run_cli("demodulate " + rec2 + " --output " + rec + "/../c.json", &err), err,
                     "samples.npy: sample");
}

TEST(Hardening, FailedSolveIsNotOkAndExitsTwo) {
  const std::string d = workdir();
  std::string err;
  expect_input_error(run_cli("localize --layout " + kNominal + " --couplings " +
                                 test::shared_examples("mini8_couplings_noisy.json") + " --output " + d +
                                 "/p.json --max-iterations -1",
                             &err),
                     err, "--max-iterations");
  // Couplings that no placement explains (every entry scaled by 1e6, still within the
  // bounds): no sensor may be reported `ok` far from where it can be.
  Json c = load(test::shared_examples("mini8_couplings_noisy.json"));
  for (auto& m : c["measurements"])
    for (auto& row : m["coupling"])
      for (auto& v : row) v = v.get<double>() * 1e6;
  save(d + "/c.json", c);
  const int rc = run_cli("localize --layout " + kNominal + " --couplings " + d + "/c.json --output " + d + "/p.json", &err);
  if (rc == 0) {
    const Json P = load(d + "/p.json");
    const Layout N = read_layout(kNominal);
    for (const auto& s : P["sensors"]) {
      if (s["status"] != "ok") continue;
      const Vec3d p(s["position"][0].get<double>(), s["position"][1].get<double>(), s["position"][2].get<double>());
      double dmin = 1e9;
      for (const auto& e : N.sensors()) dmin = std::min(dmin, (p - e.pose.position).norm());
      EXPECT_LT(dmin, kImplausibleDistance) << s.dump();
    }
  } else {
    expect_input_error(rc, err, "");
  }
}

// Fuzz finding: a sigma of 1e-183 T was accepted, its square underflowed to 0, and the
// file opmloc wrote back (sigma 0) was refused. Such sigmas are input errors now.
TEST(Hardening, SigmasSoSmallTheirSquareUnderflowsAreInputErrors) {
  const std::string d = workdir();
  std::string err;
  Json c = load(test::shared_examples("mini8_couplings_noisy.json"));
  c["measurements"][3]["sigma"][2][0] = 4.8e-183;
  save(d + "/sigma.json", c);
  expect_input_error(run_cli("localize --layout " + kNominal + " --couplings " + d + "/sigma.json --output " + d + "/p.json", &err),
                     err, "measurements[3].sigma[2][0]: sigma must be in [1e-24, 0.01] T");
  Json k = load(test::shared_examples("mini8_couplings_noisy.json"));
  Json& m = k["measurements"][3];
  m.erase("sigma");
  Json cov = Json::array();
  for (int r = 0; r < 9; ++r) {
    Json row = Json::array();
    for (int q = 0; q < 9; ++q) row.push_back(r == q ? 1e-300 : 0.0);
    cov.push_back(row);
  }
  m["covariance"] = cov;
  save(d + "/cov.json", k);
  expect_input_error(run_cli("localize --layout " + kNominal + " --couplings " + d + "/cov.json --output " + d + "/p.json", &err),
                     err, "measurements[3].covariance: variances below (1e-24 T)^2");
}

TEST(Hardening, PatentOnAWeakFourSensorHelmetIsNeverOkFarOutside) {
  // Property over seeded draws: a sensor the patent method calls `ok` lies within the
  // implausibility distance of a nominal place (the reproducer placed them 25-190 m away).
  const Layout nominal = helmet_preset("adult4");
  for (std::uint64_t seed = 1; seed <= 20; ++seed) {
    const Layout truth = perturb_layout(nominal, 0.004, 8 * kPi / 180, seed);
    CouplingSimOptions sim;
    sim.noise_density = 200e-15;
    sim.window = 0.5;
    sim.seed = seed;
    LocalizeOptions o;
    o.method = LocalizeMethod::kPatent;
    const PosesFile P = localize(nominal, simulate_couplings(truth, sim), o);
    for (const auto& e : P.sensors) {
      if (!e.ok()) continue;
      double dmin = 1e9;
      for (const auto& s : nominal.sensors()) dmin = std::min(dmin, (e.pose.position - s.pose.position).norm());
      EXPECT_LT(dmin, kImplausibleDistance) << "seed " << seed;
    }
  }
}

TEST(Hardening, IdsThatWouldBreakAFormatAreRejected) {
  const std::string d = workdir();
  std::string err;
  const std::vector<std::pair<std::string, std::string>> cases = {
      {std::string(300, 'S'), "id longer than 256 characters"},
      {"S\t001", "id contains a control character"},
      {"S\n001", "id contains a control character"},
      {"S\xc3\xa9", "id contains a non-ASCII character"}};
  for (const auto& [id, why] : cases) {
    Json L = load(kNominal);
    L["sensors"][0]["id"] = id;
    save(d + "/L.json", L);
    expect_input_error(run_cli("crb --layout " + d + "/L.json", &err), err, "sensors[0].id: " + why);
  }
}

TEST(Hardening, ExportRejectsNonOrthonormalAxes) {
  const std::string d = workdir();
  std::string err;
  ASSERT_EQ(run_cli("localize --layout " + kNominal + " --couplings " + test::shared_examples("mini8_couplings_noisy.json") +
                        " --output " + d + "/p.json",
                    &err),
            0);
  Json P = load(d + "/p.json");
  P["sensors"][0]["axes"][0] = {2.0, 0.0, 0.0};
  save(d + "/p.json", P);
  expect_input_error(run_cli("export --poses " + d + "/p.json --format fil --output " + d + "/x_positions.tsv", &err), err,
                     "sensors[0].axes");
}

// --- nothing lost -----------------------------------------------------------------------

TEST(Hardening, WritesToAFullDeviceFail) {
  ASSERT_TRUE(std::filesystem::is_character_file("/dev/full")) << "this machine's /dev/full is not the device";
  const std::string rec = simulate(workdir());
  const std::string P = rec + "/../p.json";
  std::string err;
  ASSERT_EQ(run_cli("localize --layout " + kNominal + " --couplings " + test::shared_examples("mini8_couplings_noisy.json") +
                        " --output " + P,
                    &err),
            0);
  expect_input_error(run_cli("track --layout " + kNominal + " --recording " + rec + " --output /dev/full", &err), err,
                     "/dev/full: write failed");
  for (const std::string f : {"fil", "spm", "fieldtrip"})
    expect_input_error(run_cli("export --poses " + P + " --format " + f + " --output /dev/full", &err), err, "/dev/full");
  expect_input_error(run_cli("localize --layout " + kNominal + " --couplings " +
                                 test::shared_examples("mini8_couplings_noisy.json") + " --output /dev/full",
                             &err),
                     err, "/dev/full: write failed");
  // The device itself is left alone (a rename over it would replace it with a file).
  EXPECT_TRUE(std::filesystem::is_character_file("/dev/full"));
  EXPECT_FALSE(std::filesystem::exists("/dev/full_positions.tsv"));
}

TEST(Hardening, AWriteFailingHalfWayLeavesTheOldFileUnchanged) {
  const std::string rec = simulate(workdir());
  std::string err;
  for (const std::string out : {"/../t.tsv", "/../c.json"}) {
    const std::string path = rec + out;
    std::ofstream(path) << "the user's previous file\n";
    const std::string cmd = out == "/../t.tsv" ? "track --layout " + kNominal + " --recording " + rec + " --output " + path
                                               : "demodulate " + rec + " --output " + path;
    // A file-size limit of 8 blocks: the write fails after a few kB.
    expect_input_error(run_cli(cmd, &err, "ulimit -f 8; "), err, path + ": write failed");
    EXPECT_EQ(slurp(path), "the user's previous file\n");
    for (const auto& e : std::filesystem::directory_iterator(rec + "/.."))
      EXPECT_EQ(e.path().filename().string().find(".tmp"), std::string::npos) << e.path();
  }
  // A recording whose samples cannot be written leaves no sidecar announcing them.
  expect_input_error(run_cli("simulate --layout " + kTrue + " --duration-per-source 0.2 --output " + rec + "/../r2", &err,
                             "ulimit -f 8; "),
                     err, "samples.npy: write failed");
  EXPECT_FALSE(std::filesystem::exists(rec + "/../r2/recording.json"));
}

TEST(Hardening, AnOutputThatIsAnInputIsRefused) {
  const std::string rec = simulate(workdir());
  const std::string sidecar = slurp(rec + "/recording.json");
  std::string err;
  expect_input_error(run_cli("demodulate " + rec + " --output " + rec + "/recording.json", &err), err,
                     "lies inside the input");
  EXPECT_EQ(slurp(rec + "/recording.json"), sidecar);
  const std::string C = rec + "/../c.json";
  ASSERT_EQ(run_cli("demodulate " + rec + " --output " + C, &err), 0) << err;
  const std::string couplings = slurp(C);
  expect_input_error(run_cli("localize --layout " + kNominal + " --couplings " + C + " --output " + C, &err), err,
                     "is also an input");
  const std::string L = rec + "/../L.json";
  std::filesystem::copy_file(kNominal, L);
  expect_input_error(run_cli("localize --layout " + L + " --couplings " + C + " --output " + L, &err), err,
                     "is also an input");
  EXPECT_EQ(slurp(C), couplings);
  EXPECT_EQ(slurp(L), slurp(kNominal));
}

TEST(Hardening, TrackOverSpansThatOverlapWritesNoNaN) {
  // CLI mutation-fuzz finding: a span moved to start at 0 overlaps all the others; some
  // window fits came out non-finite and their NIS was written as -nan with exit 0.
  const std::string rec = simulate(workdir());
  edit_sidecar(rec, [](Json& j) { j["schedule"][7]["start"] = 0; });
  std::string err;
  const std::string out = rec + "/../t.tsv";
  const int rc = run_cli("track --layout " + kNominal + " --recording " + rec + " --output " + out, &err);
  ASSERT_TRUE(rc == 0 || rc == 2) << err;
  if (rc == 0) {
    const std::string tsv = slurp(out);
    EXPECT_FALSE(std::regex_search(tsv, std::regex("nan|inf", std::regex::icase))) << tsv.substr(0, 2000);
  }
}
