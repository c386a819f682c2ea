// Regression tests of the second hardening round (issue 22): every file a command reads
// is an input and is never overwritten; every file written is accepted by the command
// that reads it next; evidence is counted once and "ok" needs information; outputs go
// through links, keep their mode and legal names, leave no temporary behind a signal;
// vendor channel names are validated; resources are bounded before they are spent.
// CLI-level where the contract is the command's, on the 8-sensor helmet of tests/data.
#include <gtest/gtest.h>
#include <fcntl.h>
#include <signal.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <functional>
#include <thread>

#include "acquisition/recording.h"
#include "io/layout_json.h"
#include "io/couplings_io.h"
#include "io/fif_reader.h"
#include "io/fil_reader.h"
#include "io/file_guard.h"
#include "io/file_util.h"
#include "io/couplings_check.h"
#include "io/json_util.h"
#include "io/layout.h"
#include "network/localize.h"
#include "test_util.h"

using namespace opmloc;
using opmloc::test::expect_input_error;
using opmloc::test::load;
using opmloc::test::run_cli;
using opmloc::test::save;
using opmloc::test::slurp;
namespace fs = std::filesystem;

namespace {

const std::string kTrue = test::shared_examples("mini8_true_layout.json");
const std::string kNominal = test::shared_examples("mini8_nominal_layout.json");
const std::string kNoisy = test::shared_examples("mini8_couplings_noisy.json");

std::string workdir() { return test::workdir("hard2_"); }



std::string simulate(const std::string& dir, int seed = 1) {
  std::string err;
  const std::string rec = dir + "/rec";
  EXPECT_EQ(run_cli("simulate --layout " + kTrue + " --duration-per-source 0.2 --seed " + std::to_string(seed) +
                        " --output " + rec,
                    &err),
            0)
      << err;
  return rec;
}

// The recording as a FIL/BIDS _meg.bin (channels named by the nominal layout, a trigger
// channel rising at sample `trigger_at`), `edit` applied before writing.
std::string to_fil(const std::string& rec, const std::string& root, long trigger_at = 0,
                   const std::function<void(FilRaw*)>& edit = {}) {
  std::vector<double> y;
  const RecordingInfo info = read_recording(rec, &y);
  const Layout L = read_layout(kNominal);
  FilRaw raw;
  raw.sample_rate = info.sample_rate;
  raw.line_frequency = 50;
  raw.samples = info.samples;
  const size_t C = info.channels.size();
  for (const auto& ch : info.channels) {
    raw.names.push_back(L.channel_name(L.sensor_index(ch.sensor, "test"), ch.axis));
    raw.types.push_back("MEGMAG");
    raw.status.push_back("good");
  }
  raw.names.push_back("TRIG");
  raw.types.push_back("TRIG");
  raw.status.push_back("good");
  raw.data.resize(static_cast<size_t>(info.samples) * (C + 1));
  for (long n = 0; n < info.samples; ++n) {
    for (size_t c = 0; c < C; ++c) raw.data[n * (C + 1) + c] = y[n * C + c];
    raw.data[n * (C + 1) + C] = n >= trigger_at ? 1.0 : 0.0;
  }
  if (edit) edit(&raw);
  const std::string bin = root + "_meg.bin";
  write_fil_raw(bin, raw);
  return bin;
}

std::string demod_fil(const std::string& bin, const std::string& rec, const std::string& out, const std::string& time0) {
  return "demodulate " + bin + " --layout " + kNominal + " --schedule " + rec + "/schedule.json " + time0 + " --output " + out;
}

}  // namespace

// --- 1. every file a command reads is an input ----------------------------------------

TEST(Hardening2, DemodulateNeverOverwritesTheRecordingsSidecars) {
  const std::string d = workdir();
  const std::string rec = simulate(d);
  const std::string bin = to_fil(rec, d + "/sub-01");
  const std::string json = slurp(d + "/sub-01_meg.json"), tsv = slurp(d + "/sub-01_channels.tsv");
  std::string err;
  for (const std::string& out : {d + "/sub-01_meg.json", d + "/sub-01_channels.tsv", bin})
    expect_input_error(run_cli(demod_fil(bin, rec, out, "--t0 0"), &err), err, "is also an input");
  // Through a symbolic link and a hard link as well.
  fs::create_symlink(d + "/sub-01_meg.json", d + "/link.json");
  expect_input_error(run_cli(demod_fil(bin, rec, d + "/link.json", "--t0 0"), &err), err, "is also an input");
  fs::create_hard_link(d + "/sub-01_channels.tsv", d + "/hard.json");
  expect_input_error(run_cli(demod_fil(bin, rec, d + "/hard.json", "--t0 0"), &err), err, "is also an input");
  EXPECT_EQ(slurp(d + "/sub-01_meg.json"), json);
  EXPECT_EQ(slurp(d + "/sub-01_channels.tsv"), tsv);
  EXPECT_EQ(run_cli(demod_fil(bin, rec, d + "/c.json", "--t0 0"), &err), 0) << err;
}

TEST(Hardening2, AWriteRefusesAnyFileTheProcessRead) {
  const std::string d = workdir();
  save(d + "/a.json", Json{{"x", 1}});
  guard_inputs(true);
  read_file(d + "/a.json");
  EXPECT_THROW(write_text_file(d + "/a.json", "{}"), InputError);
  guard_inputs(false);
  EXPECT_EQ(load(d + "/a.json")["x"], 1);
  EXPECT_NO_THROW(write_text_file(d + "/a.json", "{}"));  // off (a Python session): allowed
}

// --- 2. the next stage accepts every output -------------------------------------------

TEST(Hardening2, ALayoutChannelMissingFromTheFileGivesCouplingsLocalizeAccepts) {
  const std::string d = workdir();
  const std::string rec = simulate(d);
  const std::string bin = to_fil(rec, d + "/sub-01", 0, [](FilRaw* r) {
    r->names[4] = "UNUSED";  // S002's second axis is not in the file
  });
  std::string err;
  ASSERT_EQ(run_cli(demod_fil(bin, rec, d + "/c.json", "--t0 0"), &err), 0) << err;
  const int rc = run_cli("localize --layout " + kNominal + " --couplings " + d + "/c.json --output " + d + "/p.json", &err);
  EXPECT_EQ(err.find("measurements["), std::string::npos) << err;
  EXPECT_EQ(rc, 0) << err;
}

TEST(Hardening2, AGlitchedTriggerGivesCouplingsLocalizeAcceptsOrExitTwo) {
  const std::string d = workdir();
  const std::string rec = simulate(d);
  // A one-sample spike (10x the level) before the real edge: half its peak is above the
  // trigger's level, so time 0 falls elsewhere.
  const std::string bin = to_fil(rec, d + "/sub-01", 0, [](FilRaw* r) {
    const size_t C = r->names.size();
    for (long n = 0; n < r->samples; ++n) r->data[n * C + C - 1] = n >= 400 ? 1.0 : 0.0;
    r->data[37 * C + C - 1] = 10.0;
  });
  std::string err;
  const int rc = run_cli(demod_fil(bin, rec, d + "/c.json", "--trigger TRIG"), &err);
  if (rc != 0) {
    expect_input_error(rc, err, "");
    return;
  }
  const int rc2 = run_cli("localize --layout " + kNominal + " --couplings " + d + "/c.json --output " + d + "/p.json", &err);
  EXPECT_EQ(err.find("measurements["), std::string::npos) << err;  // the reader accepted the file
  if (rc2 != 0) expect_input_error(rc2, err, "");
}

// A trigger named after one of the layout's sensor channels (a typo) is refused: its
// drive's first swing would pass for time 0 and the delay would absorb the offset.
TEST(Hardening2, ASensorChannelGivenAsTheTriggerIsRefused) {
  const std::string d = workdir();
  const std::string rec = simulate(d);
  std::string name;
  const std::string bin = to_fil(rec, d + "/sub-01", 0, [&](FilRaw* r) { name = r->names[0]; });
  std::string err;
  EXPECT_EQ(run_cli(demod_fil(bin, rec, d + "/c.json", "--trigger " + name), &err), 2);
  EXPECT_NE(err.find("--trigger: \"" + name + "\" is one of the layout's sensor channels"), std::string::npos) << err;
  EXPECT_FALSE(std::filesystem::exists(d + "/c.json"));
}

TEST(Hardening2, SamplesScaledByATinyCalibrationGiveNoPairsAndExitTwo) {
  const std::string d = workdir();
  const std::string rec = simulate(d);
  const std::string bin = to_fil(rec, d + "/sub-01", 0, [](FilRaw* r) {
    const size_t C = r->names.size();
    for (size_t k = 0; k < r->data.size(); ++k)
      if (k % C != C - 1) r->data[k] *= 1e-28;  // variances far below (1e-24 T)^2
  });
  std::string err;
  expect_input_error(run_cli(demod_fil(bin, rec, d + "/c.json", "--t0 0"), &err), err, "no pair could be demodulated");
  EXPECT_FALSE(fs::exists(d + "/c.json"));
}

TEST(Hardening2, AllNaNSamplesGiveNoPairsAndExitTwo) {
  const std::string d = workdir();
  const std::string rec = simulate(d);
  const std::string bin = to_fil(rec, d + "/sub-01", 0, [](FilRaw* r) {
    const size_t C = r->names.size();
    for (size_t k = 0; k < r->data.size(); ++k)
      if (k % C != C - 1) r->data[k] = std::nan("");
  });
  std::string err;
  expect_input_error(run_cli(demod_fil(bin, rec, d + "/c.json", "--t0 0"), &err), err, "");
  EXPECT_FALSE(fs::exists(d + "/c.json"));
}

TEST(Hardening2, APowerLineFrequencyAtNyquistGivesCouplingsOrExitTwoNeverAnEmptyFile) {
  const std::string d = workdir();
  const std::string rec = simulate(d);
  const std::string bin = to_fil(rec, d + "/sub-01", 0, [](FilRaw* r) { r->line_frequency = r->sample_rate / 2; });
  std::string err;
  const int rc = run_cli(demod_fil(bin, rec, d + "/c.json", "--t0 0"), &err);
  if (rc != 0) {
    expect_input_error(rc, err, "");
    EXPECT_FALSE(fs::exists(d + "/c.json"));
  } else {
    EXPECT_EQ(run_cli("localize --layout " + kNominal + " --couplings " + d + "/c.json --output " + d + "/p.json", &err), 0)
        << err;
  }
}

TEST(Hardening2, CouplingsOutOfTheReadersBoundsAreNeverWritten) {
  const std::string d = workdir();
  const Layout L = read_layout(kNominal);
  CouplingSet set = read_couplings(kNoisy, L);
  set.measurements[3].covariance *= 1e40;  // sigma ~ 1e7 T
  EXPECT_THROW(write_couplings(d + "/c.json", set, &L), InputError);
  EXPECT_THROW(write_couplings(d + "/c.json", set), InputError);
  EXPECT_FALSE(fs::exists(d + "/c.json"));
}

// --- 3. evidence counted once; no "ok" without information ----------------------------

TEST(Hardening2, RepeatedMeasurementsDoNotShrinkTheStdSilently) {
  const std::string d = workdir();
  Json c = load(kNoisy);
  Json many = c;
  many["measurements"] = Json::array();
  for (int k = 0; k < 10; ++k)
    for (const auto& m : c["measurements"]) many["measurements"].push_back(m);
  save(d + "/c10.json", many);
  std::string err;
  ASSERT_EQ(run_cli("localize --layout " + kNominal + " --couplings " + kNoisy + " --output " + d + "/p1.json", &err), 0) << err;
  ASSERT_EQ(run_cli("localize --layout " + kNominal + " --couplings " + d + "/c10.json --output " + d + "/p10.json", &err), 0)
      << err;
  EXPECT_NE(err.find("duplicate_measurements"), std::string::npos) << err;
  const Json p1 = load(d + "/p1.json"), p10 = load(d + "/p10.json");
  bool diagnosed = false;
  for (const auto& g : p10["diagnostics"]) diagnosed = diagnosed || g["kind"] == "duplicate_measurements";
  EXPECT_TRUE(diagnosed);
  for (size_t i = 0; i < p1["sensors"].size(); ++i) {
    if (p1["sensors"][i]["status"] != "ok") continue;
    const double s1 = p1["sensors"][i]["position_std"][0].get<double>();
    const double s10 = p10["sensors"][i]["position_std"][0].get<double>();
    EXPECT_NEAR(s10 / s1, 1.0, 1e-6) << i;
  }
}

TEST(Hardening2, SigmaOfTenMillitelsaEverywhereIsNeverOk) {
  const std::string d = workdir();
  Json c = load(kNoisy);
  for (auto& m : c["measurements"]) {
    for (auto& row : m["sigma"])
      for (auto& v : row) v = 1e-2;
    m.erase("covariance");
  }
  save(d + "/c.json", c);
  std::string err;
  const int rc = run_cli("localize --layout " + kNominal + " --couplings " + d + "/c.json --output " + d + "/p.json", &err);
  if (rc == 0) {
    const Json poses = load(d + "/p.json");  // the range of the loop must outlive it
    for (const auto& s : poses["sensors"]) EXPECT_NE(s["status"], "ok") << s.dump();
  } else {
    expect_input_error(rc, err, "");
  }
}

TEST(Hardening2, EveryNominalSensorAtOnePointIsNeverOkWithZeroStd) {
  const std::string d = workdir();
  Json L = load(kNominal);
  for (auto& s : L["sensors"]) s["position"] = {0.0, 0.0, 0.09};
  save(d + "/L.json", L);
  std::string err;
  const int rc = run_cli("localize --layout " + d + "/L.json --couplings " + kNoisy + " --output " + d + "/p.json", &err);
  if (rc != 0) {
    expect_input_error(rc, err, "");
    return;
  }
  const Json poses = load(d + "/p.json");  // the range of the loop must outlive it
  for (const auto& s : poses["sensors"]) {
    if (s["status"] != "ok") continue;
    for (const auto& v : s["position_std"]) EXPECT_GT(v.get<double>(), 0.0) << s.dump();
    for (const auto& v : s["position_std"]) EXPECT_LT(v.get<double>(), kImplausibleDistance) << s.dump();
  }
}

// --- 4. outputs ---------------------------------------------------------------------

TEST(Hardening2, AnOutputLinkToADescriptorIsWrittenThrough) {
  const std::string d = workdir();
  fs::create_symlink("/proc/self/fd/1", d + "/out.json");
  const std::string cmd = std::string(OPMLOC_BINARY) + " couplings --layout " + kTrue + " --output " + d +
                          "/out.json > " + d + "/captured.json 2>/dev/null";
  ASSERT_EQ(std::system(cmd.c_str()), 0);
  EXPECT_TRUE(fs::is_symlink(d + "/out.json"));
  EXPECT_EQ(load(d + "/captured.json")["format"], "opmloc.couplings/1");
  // Through a pipe too (what /dev/stdout is under `| wc -c`).
  const std::string piped = std::string(OPMLOC_BINARY) + " couplings --layout " + kTrue + " --output " + d +
                            "/out.json 2>/dev/null | cat > " + d + "/piped.json";
  ASSERT_EQ(std::system(piped.c_str()), 0);
  EXPECT_EQ(slurp(d + "/piped.json"), slurp(d + "/captured.json"));
  EXPECT_TRUE(fs::is_symlink(d + "/out.json"));
}

TEST(Hardening2, AnOutputSymlinkReplacesItsTargetAndKeepsTheLink) {
  const std::string d = workdir();
  fs::create_directories(d + "/real");
  std::ofstream(d + "/real/c.json") << "old";
  fs::create_symlink("real/c.json", d + "/c.json");
  std::string err;
  ASSERT_EQ(run_cli("couplings --layout " + kTrue + " --output " + d + "/c.json", &err), 0) << err;
  EXPECT_TRUE(fs::is_symlink(d + "/c.json"));
  EXPECT_EQ(load(d + "/real/c.json")["format"], "opmloc.couplings/1");
}

TEST(Hardening2, LongLegalNamesAndTheModeOfAReplacedFileAreKept) {
  const std::string d = workdir();
  const std::string name = d + "/" + std::string(241, 'c') + ".json";  // 246 characters
  std::string err;
  ASSERT_EQ(run_cli("couplings --layout " + kTrue + " --output " + name, &err), 0) << err;
  ASSERT_TRUE(fs::exists(name));
  ::chmod(name.c_str(), 0600);
  ASSERT_EQ(run_cli("couplings --layout " + kTrue + " --output " + name, &err), 0) << err;
  struct stat st;
  ASSERT_EQ(::stat(name.c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0600u);
  for (const auto& e : fs::directory_iterator(d)) EXPECT_EQ(e.path().filename().string().rfind(".opmloc.", 0), std::string::npos);
}

TEST(Hardening2, AFifoWithNoReaderIsRefusedNotWaitedFor) {
  const std::string d = workdir();
  ASSERT_EQ(::mkfifo((d + "/fifo").c_str(), 0600), 0);
  std::string err;
  expect_input_error(run_cli("couplings --layout " + kTrue + " --output " + d + "/fifo", &err, "timeout 20 "), err,
                     "FIFO with no reader");
}

TEST(Hardening2, SigtermDuringAWriteLeavesNoTemporary) {
  const std::string d = workdir();
  constexpr size_t kBytes = size_t(2) << 30;  // zero pages: no memory, seconds to write
  const pid_t pid = ::fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    remove_temporaries_on_signals();
    void* p = ::mmap(nullptr, kBytes, PROT_READ, MAP_PRIVATE | MAP_ANONYMOUS | MAP_NORESERVE, -1, 0);
    if (p == MAP_FAILED) ::_exit(3);
    try {
      write_file_parts(d + "/big.bin", {std::string_view(static_cast<const char*>(p), kBytes)});
    } catch (...) {
      ::_exit(4);
    }
    ::_exit(0);
  }
  bool seen = false;
  for (int k = 0; k < 20000 && !seen; ++k) {
    for (const auto& e : fs::directory_iterator(d)) seen = seen || e.path().filename().string().rfind(".opmloc.", 0) == 0;
    if (!seen) std::this_thread::sleep_for(std::chrono::microseconds(500));
  }
  ::kill(pid, SIGTERM);
  int status = 0;
  ::waitpid(pid, &status, 0);
  ASSERT_TRUE(seen) << "the temporary never appeared";
  EXPECT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGTERM) << status;
  for (const auto& e : fs::directory_iterator(d)) ADD_FAILURE() << "left behind: " << e.path();
}

TEST(Hardening2, SigtermDuringTheCommandsWriteLeavesNoTemporary) {
  const std::string d = workdir();
  const pid_t pid = ::fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    const std::string out = d + "/big";
    ::execl(OPMLOC_BINARY, OPMLOC_BINARY, "simulate", "--layout", kTrue.c_str(), "--duration-per-source", "20", "--output",
            out.c_str(), "-q", static_cast<char*>(nullptr));
    ::_exit(127);
  }
  bool seen = false;
  for (int k = 0; k < 120000 && !seen; ++k) {  // at most a minute
    std::error_code ec;
    for (const auto& e : fs::directory_iterator(d + "/big", ec))
      seen = seen || e.path().filename().string().rfind(".opmloc.", 0) == 0;
    if (!seen) std::this_thread::sleep_for(std::chrono::microseconds(500));
  }
  ::kill(pid, SIGTERM);
  int status = 0;
  ::waitpid(pid, &status, 0);
  ASSERT_TRUE(seen) << "the temporary never appeared";
  // (the signal may land just after the last, tiny write: then the command has finished)
  EXPECT_TRUE((WIFSIGNALED(status) && WTERMSIG(status) == SIGTERM) || (WIFEXITED(status) && WEXITSTATUS(status) == 0))
      << status;
  for (const auto& e : fs::directory_iterator(d + "/big"))
    EXPECT_NE(e.path().filename().string().rfind(".opmloc.", 0), 0u) << "left behind: " << e.path();
}

TEST(Hardening2, NewSamplesBesideAnOldSidecarAreRefused) {
  const std::string d = workdir();
  const std::string rec = simulate(d, 1);
  fs::create_directories(d + "/other");
  std::string err;
  ASSERT_EQ(run_cli("simulate --layout " + kTrue + " --duration-per-source 0.2 --seed 2 --output " + d + "/other/rec", &err), 0);
  fs::copy_file(d + "/other/rec/samples.npy", rec + "/samples.npy", fs::copy_options::overwrite_existing);
  expect_input_error(run_cli("demodulate " + rec + " --output " + d + "/c.json", &err), err, "not the samples");
}

TEST(Hardening2, ControlBytesOfAPathAreEscapedInMessages) {
  const std::string d = workdir();
  std::string err;
  const int rc = run_cli("localize --layout '" + d + "/\x1b[31mred.json' --couplings " + kNoisy + " --output " + d + "/p.json", &err);
  expect_input_error(rc, err, "\\x1b[31mred.json");
  EXPECT_EQ(err.find('\x1b'), std::string::npos);
}

// --- 5. names -------------------------------------------------------------------------

TEST(Hardening2, VendorChannelNamesMustBeUniquePrintableAndNonEmpty) {
  const std::string d = workdir();
  const std::string rec = simulate(d);
  std::string err;
  const std::string b1 = to_fil(rec, d + "/dup", 0, [](FilRaw* r) { r->names[5] = r->names[2]; });
  expect_input_error(run_cli(demod_fil(b1, rec, d + "/c.json", "--t0 0"), &err), err, "is not unique");
  const std::string b2 = to_fil(rec, d + "/ctl", 0, [](FilRaw* r) { r->names[5] = "A\x1b" "B"; });
  expect_input_error(run_cli(demod_fil(b2, rec, d + "/c.json", "--t0 0"), &err), err, "control character");
  // An empty name: its line in _channels.tsv starts with the tab.
  const std::string b3 = to_fil(rec, d + "/emp");
  std::string tsv = slurp(d + "/emp_channels.tsv");
  tsv.replace(tsv.find('\n') + 1, tsv.find('\t', tsv.find('\n')) - tsv.find('\n') - 1, "");
  std::ofstream(d + "/emp_channels.tsv") << tsv;
  expect_input_error(run_cli(demod_fil(b3, rec, d + "/c.json", "--t0 0"), &err), err, "empty name");
}

TEST(Hardening2, FilChannelsMarkedBadAreLeftOutAndReported) {
  const std::string d = workdir();
  const std::string rec = simulate(d);
  std::string first;
  const std::string bin = to_fil(rec, d + "/sub-01", 0, [&](FilRaw* r) {
    r->status[0] = "bad";
    first = r->names[0];
  });
  std::string err;
  ASSERT_EQ(run_cli(demod_fil(bin, rec, d + "/c.json", "--t0 0"), &err), 0) << err;
  EXPECT_NE(err.find("marked bad"), std::string::npos) << err;
  EXPECT_NE(err.find(first), std::string::npos) << err;
  // S001 axis 0 was left out: it is no reading (sigma 0.01 T) in every coupling of S001.
  const Json couplings = load(d + "/c.json");
  for (const auto& m : couplings["measurements"])
    if (m["receiver"] == "S001") {
      EXPECT_EQ(m["sigma"][0][0].get<double>(), 1e-2);
    }
}

TEST(Hardening2, PosesWithATabInAnIdOrAPositionBeyondTenMetresAreRefused) {
  const std::string d = workdir();
  std::string err;
  ASSERT_EQ(run_cli("localize --layout " + kNominal + " --couplings " + kNoisy + " --output " + d + "/p.json", &err), 0) << err;
  Json p = load(d + "/p.json");
  Json tab = p;
  tab["sensors"][0]["id"] = "S\t001";
  save(d + "/tab.json", tab);
  expect_input_error(run_cli("export --poses " + d + "/tab.json --format fil --output " + d + "/x_positions.tsv", &err), err,
                     "control character");
  Json far = p;
  far["sensors"][0]["position"] = {1.7e308, 0.0, 0.0};
  save(d + "/far.json", far);
  expect_input_error(run_cli("export --poses " + d + "/far.json --format fil --output " + d + "/y_positions.tsv", &err), err,
                     "beyond 10 m");
}

// --- 6. bounded resources ----------------------------------------------------------------

TEST(Hardening2, ASparseSamplesFileWhoseHeaderMismatchesIsRefusedBeforeReading) {
  const std::string d = workdir();
  const std::string rec = simulate(d);
  // A 2 GB sparse samples.npy whose header says one column too many: refused from the
  // header, under a 300 MB address-space limit that reading it would exceed.
  std::vector<double> y;
  const RecordingInfo info = read_recording(rec, &y);
  const long rows = (2L << 30) / 8 / static_cast<long>(info.channels.size() + 1);
  std::string header = "{'descr': '<f8', 'fortran_order': False, 'shape': (" + std::to_string(rows) + ", " +
                       std::to_string(info.channels.size() + 1) + "), }";
  header.append((64 - (10 + header.size() + 1) % 64) % 64, ' ');
  header.push_back('\n');
  std::string b("\x93NUMPY\x01\x00", 8);
  b.push_back(static_cast<char>(header.size() & 0xff));
  b.push_back(static_cast<char>(header.size() >> 8));
  {
    std::ofstream(rec + "/samples.npy", std::ios::binary) << b << header;
  }
  fs::resize_file(rec + "/samples.npy", b.size() + header.size() + static_cast<size_t>(rows) * (info.channels.size() + 1) * 8);
  std::string err;
  expect_input_error(run_cli("demodulate " + rec + " --output " + d + "/c.json", &err, "ulimit -v 300000; "), err,
                     "does not match recording.json");
}

TEST(Hardening2, MoreSensorsThanTheLimitAreRefusedAtOnce) {
  const std::string d = workdir();
  Json L = load(kNominal);
  const Json s0 = L["sensors"][0];
  L["sensors"] = Json::array();
  for (int k = 0; k <= 10000; ++k) {
    Json s = s0;
    std::string id = "X";  // (step by step: GCC 12 warns falsely on "X" + string, -Wrestrict)
    id += std::to_string(k);
    s["id"] = id;
    s["position"] = {0.001 * (k % 100), 0.001 * ((k / 100) % 100), 0.09 + 0.001 * (k / 10000)};
    L["sensors"].push_back(s);
  }
  save(d + "/L.json", L);
  std::string err;
  expect_input_error(run_cli("couplings --layout " + d + "/L.json --output " + d + "/c.json", &err), err, "at most 10000");
  expect_input_error(run_cli("schedule --layout " + d + "/L.json --output " + d + "/s.json", &err), err, "at most 10000");
}

TEST(Hardening2, AFifDataSkipTagCannotCostGigabytes) {
  // The seed's first data buffer, a DATA_SKIP of a million buffers, the buffer again.
  const std::string f = slurp(test::source_path("tests/fuzz/corpus/fif/single.fif"));
  auto i32 = [&](size_t at) {
    uint32_t v = 0;
    for (int k = 0; k < 4; ++k) v = (v << 8) | static_cast<unsigned char>(f[at + k]);
    return static_cast<int32_t>(v);
  };
  auto be = [](int32_t v) {
    std::string s(4, '\0');
    for (int k = 0; k < 4; ++k) s[k] = static_cast<char>((static_cast<uint32_t>(v) >> (24 - 8 * k)) & 0xff);
    return s;
  };
  size_t pos = 0, buf = std::string::npos, buf_len = 0;
  while (pos + 16 <= f.size()) {
    ASSERT_EQ(i32(pos + 12), 0) << "the seed's tags are expected sequential";
    const int size = i32(pos + 8);
    if (i32(pos) == 300) {
      buf = pos;
      buf_len = 16 + static_cast<size_t>(size);
      break;
    }
    pos += 16 + static_cast<size_t>(size);
  }
  ASSERT_NE(buf, std::string::npos);
  const std::string skip = be(301) + be(3) + be(4) + be(0) + be(1000000);  // 20 bytes
  const std::string g = f.substr(0, buf + buf_len) + skip + f.substr(buf, buf_len) + f.substr(buf + buf_len);
  EXPECT_NO_THROW(parse_fif_raw(f, "seed.fif"));
  try {
    parse_fif_raw(g, "skip.fif");
    ADD_FAILURE() << "a 20-byte tag announcing a million buffers of gap was filled";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("FIFF_DATA_SKIP"), std::string::npos) << e.what();
  }
  // The limit counts values (samples x channels, 4e6: 32 MB), not samples: a gap just
  // under it is filled, one just over it refused.
  const FifRaw F = parse_fif_raw(f, "seed.fif");
  const long nch = static_cast<long>(F.channels.size());
  const long ns = i32(buf + 8) / (fif_sample_bytes(i32(buf + 4)) * nch);
  auto with_gap = [&](long k) {
    const std::string sk = be(301) + be(3) + be(4) + be(0) + be(static_cast<int32_t>(k));
    return f.substr(0, buf + buf_len) + sk + f.substr(buf, buf_len) + f.substr(buf + buf_len);
  };
  const long k_over = 4'000'000 / (nch * ns) + 1, k_under = 4'000'000 / (nch * ns) - 1;
  ASSERT_GT(k_under * ns, 10 * F.samples + 10 * ns) << "the seed is too long for this case";
  EXPECT_EQ(parse_fif_raw(with_gap(k_under), "under.fif").samples, F.samples + ns + k_under * ns);
  EXPECT_THROW(parse_fif_raw(with_gap(k_over), "over.fif"), InputError);
}

TEST(Hardening2, EmptyFifDataBuffersAreSkippedAndNoSamplesAtAllIsAnInputError) {
  // Fuzz finding (tests/fuzz/regressions/fif/empty_data_buffer-*): a zero-length
  // FIFF_DATA_BUFFER pointed one past the data (or into an empty vector).
  const std::string f = slurp(test::source_path("tests/fuzz/corpus/fif/single.fif"));
  auto i32_of = [](const std::string& s, size_t at) {
    uint32_t v = 0;
    for (int k = 0; k < 4; ++k) v = (v << 8) | static_cast<unsigned char>(s[at + k]);
    return static_cast<int32_t>(v);
  };
  auto i32 = [&](size_t at) { return i32_of(f, at); };
  size_t pos = 0, buf = std::string::npos, buf_len = 0;
  while (pos + 16 <= f.size()) {
    if (i32(pos) == 300) {
      buf = pos;
      buf_len = 16 + static_cast<size_t>(i32(pos + 8));
      break;
    }
    pos += 16 + static_cast<size_t>(i32(pos + 8));
  }
  ASSERT_NE(buf, std::string::npos);
  const std::string empty_buf = f.substr(buf, 8) + std::string(8, '\0');  // kind, type; size 0, next 0
  const FifRaw F = parse_fif_raw(f, "seed.fif");
  const FifRaw G = parse_fif_raw(f.substr(0, buf) + empty_buf + f.substr(buf), "empty_first.fif");
  EXPECT_EQ(G.samples, F.samples);
  EXPECT_EQ(G.data, F.data);
  const FifRaw H = parse_fif_raw(f.substr(0, buf + buf_len) + empty_buf + f.substr(buf + buf_len), "empty_last.fif");
  EXPECT_EQ(H.data, F.data);
  // Every buffer empty: a one-line error, not a recording of no samples.
  std::string none = f;
  for (size_t p = 0; p + 16 <= none.size();) {
    const size_t len = 16 + static_cast<size_t>(i32_of(none, p + 8));
    if (i32_of(none, p) == 300) {
      none = none.substr(0, p) + empty_buf + none.substr(p + len);
      p += 16;
      continue;
    }
    p += len;
  }
  try {
    parse_fif_raw(none, "none.fif");
    ADD_FAILURE() << "a FIF of empty data buffers was accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("no samples"), std::string::npos) << e.what();
  }
}
