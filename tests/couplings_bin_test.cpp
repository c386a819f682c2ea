// Issue 25: the couplings file's binary companion (io/couplings_bin.h). What it must not
// change: read_couplings gives, bit for bit, what parsing the JSON on disk gives — with
// the companion, without it, with a stale, truncated or corrupt one — and a companion
// that cannot be written never fails the write of the JSON.
#include <gtest/gtest.h>

#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>

#include "acquisition/coupling_simulator.h"
#include "io/couplings_bin.h"
#include "io/couplings_check.h"
#include "io/couplings_fast.h"
#include "io/file_util.h"
#include "io/helmet_presets.h"
#include "io/json_util.h"
#include "test_util.h"

using namespace opmloc;
using opmloc::test::add_receiver_and_diagnostic;
using opmloc::test::slurp;
using opmloc::test::workdir;

namespace {

// Every kind of block: quadrature, frequencies, sigma only, full covariances, receivers
// and diagnostics.
CouplingSet varied_set(const Layout& L) {
  CouplingSimOptions o;
  o.noise_density = 2e-13;
  o.window = 0.2;
  CouplingSet C = simulate_couplings(L, o);
  for (size_t i = 0; i < C.measurements.size(); ++i) {
    Measurement& m = C.measurements[i];
    if (i % 2 == 0) m.quadrature = m.coupling * 1e-3;
    if (i % 5 != 1) m.frequency.assign(m.coupling.cols(), 22.0 + static_cast<double>(i % 7) / 3.0);
    if (i % 3 == 0) {  // a correlated covariance: written in full
      const int q = static_cast<int>(m.coupling.size());
      m.covariance = Eigen::MatrixXd::Identity(q, q) * 4e-26;
      m.covariance(0, 1) = m.covariance(1, 0) = 1e-26;
      m.diagonal = false;
    }
    if (i % 7 == 4) m.covariance.resize(0, 0);  // no noise model at all
  }
  add_receiver_and_diagnostic(&C);
  return C;
}

bool same_bits(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) {
  return a.rows() == b.rows() && a.cols() == b.cols() &&
         (a.size() == 0 || std::memcmp(a.data(), b.data(), sizeof(double) * a.size()) == 0);
}

void expect_identical(const CouplingSet& a, const CouplingSet& b) {
  ASSERT_EQ(a.measurements.size(), b.measurements.size());
  for (size_t i = 0; i < a.measurements.size(); ++i) {
    const Measurement &x = a.measurements[i], &y = b.measurements[i];
    EXPECT_EQ(x.source, y.source) << i;
    EXPECT_EQ(x.receiver, y.receiver) << i;
    EXPECT_EQ(x.source_ref.kind, y.source_ref.kind) << i;
    EXPECT_EQ(x.source_ref.index, y.source_ref.index) << i;
    EXPECT_EQ(x.receiver_ref.value, y.receiver_ref.value) << i;
    EXPECT_TRUE(same_bits(x.coupling, y.coupling)) << i;
    EXPECT_TRUE(same_bits(x.covariance, y.covariance)) << i;
    EXPECT_TRUE(same_bits(x.quadrature, y.quadrature)) << i;
    ASSERT_EQ(x.frequency.size(), y.frequency.size()) << i;
    EXPECT_TRUE(x.frequency.empty() ||
                std::memcmp(x.frequency.data(), y.frequency.data(), sizeof(double) * x.frequency.size()) == 0) << i;
    EXPECT_EQ(x.diagonal, y.diagonal) << i;
  }
  EXPECT_EQ(receivers_to_json(a.receivers).dump(), receivers_to_json(b.receivers).dump());
  EXPECT_EQ(diagnostics_to_json(a.diagnostics).dump(), diagnostics_to_json(b.diagnostics).dump());
}

// What the JSON alone says (the truth the companion must agree with).
CouplingSet json_only(const std::string& path, const Layout& L) {
  return parse_couplings(parse_json_text(slurp(path), path), path, L);
}

void put(const std::string& path, const std::string& bytes) { std::ofstream(path, std::ios::binary) << bytes; }

}  // namespace

TEST(CouplingsCompanion, RoundTripIsBitIdenticalToTheJsonParse) {
  const Layout L = helmet_preset("adult16");
  const std::string d = workdir("cbin"), C = d + "/C.json";
  write_couplings(C, varied_set(L), &L);
  ASSERT_TRUE(std::filesystem::exists(C + ".bin"));
  EXPECT_EQ(couplings_bin_path(C), C + ".bin");
  // The companion itself decodes (read_couplings does not merely fall back) ...
  const std::optional<CouplingSet> fast = couplings_from_bin(slurp(C + ".bin"), slurp(C), L);
  ASSERT_TRUE(fast.has_value());
  const CouplingSet truth = json_only(C, L);
  ASSERT_FALSE(truth.receivers.empty());
  ASSERT_FALSE(truth.diagnostics.empty());
  expect_identical(*fast, truth);
  expect_identical(read_couplings(C, L), truth);  // ... and is what read_couplings returns
}

TEST(CouplingsCompanion, UsedExactlyWhenItsHeaderMatchesTheJsonOnDisk) {
  // A companion framed for C.json's text but holding another set: read_couplings returns
  // that set, which shows the companion is what is read (and that the tie is the JSON's
  // size and hash, nothing else).
  const Layout L = helmet_preset("adult16");
  const std::string d = workdir("cbin"), C = d + "/C.json";
  CouplingSet a = varied_set(L), b = varied_set(L);
  b.measurements.resize(5);
  write_couplings(C, a, &L);
  put(C + ".bin", couplings_bin_bytes(b, slurp(C)));
  EXPECT_EQ(read_couplings(C, L).measurements.size(), 5u);
  put(C + ".bin", couplings_bin_bytes(b, slurp(C) + " "));  // tied to other JSON text
  expect_identical(read_couplings(C, L), json_only(C, L));
}

TEST(CouplingsCompanion, StaleAfterTheJsonIsEditedTheJsonIsRead) {
  const Layout L = helmet_preset("adult16");
  const std::string d = workdir("cbin"), C = d + "/C.json";
  write_couplings(C, varied_set(L), &L);
  const std::string bin = slurp(C + ".bin"), original = slurp(C);
  // Same size: one digit of the first coupling changed by hand.
  std::string text = original;
  const size_t at = text.find_first_of("123456789", text.find("\"coupling\":[["));
  text[at] = text[at] == '1' ? '2' : '1';
  put(C, text);
  ASSERT_EQ(slurp(C).size(), original.size());
  const CouplingSet edited = read_couplings(C, L);
  expect_identical(edited, json_only(C, L));
  const std::optional<CouplingSet> before = couplings_from_bin(bin, original, L);
  ASSERT_TRUE(before.has_value());
  EXPECT_FALSE(same_bits(edited.measurements[0].coupling, before->measurements[0].coupling));
  // Another size: a measurement removed (rewritten by another tool).
  Json j = parse_json_text(slurp(C), C);
  j["measurements"].erase(j["measurements"].begin() + 3);
  put(C, j.dump(2));
  ASSERT_EQ(slurp(C + ".bin"), bin);  // the companion is still the old one
  const CouplingSet shorter = read_couplings(C, L);
  expect_identical(shorter, json_only(C, L));
  EXPECT_EQ(shorter.measurements.size(), varied_set(L).measurements.size() - 1);
}

TEST(CouplingsCompanion, TruncatedOrCorruptTheJsonIsReadWithoutCrash) {
  const Layout L = helmet_preset("adult16");
  const std::string d = workdir("cbin"), C = d + "/C.json";
  write_couplings(C, varied_set(L), &L);
  const std::string bin = slurp(C + ".bin"), json = slurp(C);
  const CouplingSet truth = json_only(C, L);
  for (size_t n : {size_t(0), size_t(1), size_t(8), size_t(47), size_t(48), size_t(49), bin.size() / 2, bin.size() - 1}) {
    EXPECT_FALSE(couplings_from_bin(bin.substr(0, n), json, L).has_value()) << n;
    put(C + ".bin", bin.substr(0, n));
    expect_identical(read_couplings(C, L), truth);
  }
  for (size_t at : {size_t(0), size_t(9), size_t(20), size_t(44), size_t(60), bin.size() / 3, bin.size() - 3}) {
    std::string bad = bin;
    bad[at] = static_cast<char>(bad[at] ^ 0x40);
    EXPECT_FALSE(couplings_from_bin(bad, json, L).has_value()) << at;
    put(C + ".bin", bad);
    expect_identical(read_couplings(C, L), truth);
  }
  put(C + ".bin", std::string(100000, '\xff'));
  expect_identical(read_couplings(C, L), truth);
  std::filesystem::remove(C + ".bin");
  std::filesystem::create_directory(C + ".bin");  // not even a file
  expect_identical(read_couplings(C, L), truth);
}

TEST(CouplingsCompanion, GarbagePayloadWithAValidFrameIsRefusedOrAccepted) {
  // The payload's hash is recomputed for every mutation (couplings_bin_header), so the
  // decoder itself meets the garbage: every length is checked against what is left, and
  // whatever it accepts, written as JSON, parses back to the same set.
  const Layout L = helmet_preset("adult16");
  const std::string payload = couplings_bin_bytes(varied_set(L), "").substr(48);
  std::mt19937_64 rng(7);
  int accepted = 0;
  constexpr int kTrials = 250;
  for (int trial = 0; trial < kTrials; ++trial) {
    std::string p = payload.substr(0, trial % 3 == 0 ? rng() % payload.size() : payload.size());
    for (int k = 0; k < 1 + trial % 4; ++k)
      if (!p.empty()) p[rng() % p.size()] = static_cast<char>(rng());
    const std::optional<CouplingSet> got = couplings_from_bin(couplings_bin_header(p, "") + p, "", L);
    if (!got) continue;
    ++accepted;  // what it accepts, the JSON reader accepts: the same set
    expect_identical(parse_couplings(parse_json_text(couplings_text(*got, "rt"), "rt"), "rt", L), *got);
  }
  EXPECT_GT(accepted, 0);  // low bits of a number: still a valid set
  EXPECT_LT(accepted, kTrials);
}

TEST(CouplingsCompanion, UnwritableLocationWarnsOnceAndTheJsonIsWritten) {
  const Layout L = helmet_preset("adult16");
  const std::string d = workdir("cbin"), C = d + "/C.json";
  std::filesystem::create_directory(C + ".bin");  // the companion's name taken by a directory
  testing::internal::CaptureStderr();
  EXPECT_NO_THROW(write_couplings(C, varied_set(L), &L));
  EXPECT_NO_THROW(write_couplings(C, varied_set(L), &L));
  const std::string err = testing::internal::GetCapturedStderr();
  EXPECT_NE(err.find("warning:"), std::string::npos) << err;
  EXPECT_NE(err.find("C.json.bin"), std::string::npos) << err;
  EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << err;  // once
  expect_identical(read_couplings(C, L), json_only(C, L));
  EXPECT_EQ(slurp(C), couplings_text(varied_set(L), C));  // the JSON as always
}

TEST(CouplingsCompanion, OptOutEnvironmentNeitherWritesNorReadsIt) {
  const Layout L = helmet_preset("adult16");
  const std::string d = workdir("cbin"), C = d + "/C.json";
  ::setenv("OPMLOC_NO_COUPLINGS_BIN", "1", 1);
  write_couplings(C, varied_set(L), &L);
  EXPECT_FALSE(std::filesystem::exists(C + ".bin"));
  CouplingSet b = varied_set(L);
  b.measurements.resize(5);
  put(C + ".bin", couplings_bin_bytes(b, slurp(C)));  // would be read if it were enabled
  EXPECT_EQ(read_couplings(C, L).measurements.size(), varied_set(L).measurements.size());
  ::setenv("OPMLOC_NO_COUPLINGS_BIN", "0", 1);
  EXPECT_EQ(read_couplings(C, L).measurements.size(), 5u);
  ::unsetenv("OPMLOC_NO_COUPLINGS_BIN");
}

TEST(CouplingsCompanion, UnresolvableAgainstTheLayoutGivesTheJsonReadersError) {
  // The companion resolves ids at read time, against the layout given: an id the layout
  // does not know falls back to the JSON, whose reader names the key as ever.
  const Layout L = helmet_preset("adult16");
  const std::string d = workdir("cbin"), C = d + "/C.json";
  write_couplings(C, varied_set(L), &L);
  std::string companion_error, json_error;
  try {
    read_couplings(C, helmet_preset("adult16_single"));
  } catch (const InputError& e) {
    companion_error = e.what();
  }
  try {
    json_only(C, helmet_preset("adult16_single"));
  } catch (const InputError& e) {
    json_error = e.what();
  }
  EXPECT_FALSE(json_error.empty());
  EXPECT_EQ(companion_error, json_error);
}

TEST(CouplingsCompanionCli, CouplingsWritesItAndLocalizeGivesTheSamePosesWithoutIt) {
  using opmloc::test::run_cli;
  using opmloc::test::shared_examples;
  const std::string d = workdir("cbin_cli"), C = d + "/C.json";
  std::string err;
  ASSERT_EQ(run_cli("couplings --layout " + shared_examples("mini8_true_layout.json") +
                    " --noise-density 2e-13 --window 0.2 --output " + C, &err), 0) << err;
  ASSERT_TRUE(std::filesystem::exists(C + ".bin"));
  const std::string localize = "localize --layout " + shared_examples("mini8_nominal_layout.json") + " --couplings " + C;
  ASSERT_EQ(run_cli(localize + " --output " + d + "/fast.json", &err), 0) << err;
  ASSERT_EQ(run_cli(localize + " --output " + d + "/json.json", &err, "OPMLOC_NO_COUPLINGS_BIN=1 "), 0) << err;
  EXPECT_EQ(test::load(d + "/fast.json")["sensors"], test::load(d + "/json.json")["sensors"]);
  std::filesystem::remove(C + ".bin");
  ASSERT_EQ(run_cli("couplings --layout " + shared_examples("mini8_true_layout.json") + " --output " + C, &err,
                    "OPMLOC_NO_COUPLINGS_BIN=1 "), 0) << err;
  EXPECT_FALSE(std::filesystem::exists(C + ".bin"));
}

TEST(CouplingsCompanionCli, NoneBesideADescriptorEvenWhenItIsAFile) {
  // --output /dev/fd/3 with descriptor 3 a regular file (as /dev/stdout redirected to
  // one): the JSON goes there, and no companion is tried beside /dev/fd (no warning).
  using opmloc::test::run_cli;
  const std::string d = workdir("cbin_cli");
  std::string err;
  ASSERT_EQ(run_cli("couplings --layout " + test::shared_examples("mini8_true_layout.json") +
                    " --output /dev/fd/3 -q 3>" + d + "/C.json", &err), 0) << err;
  EXPECT_EQ(err, "");
  EXPECT_GT(std::filesystem::file_size(d + "/C.json"), 1000u);
}

// The receivers' estimates are typed in the model (io/coupling_set.h): a key opmloc knows
// is read into its field or refused naming it; a key it does not know is kept as written.
TEST(CouplingsReceivers, KnownKeysAreTypedUnknownKeysKeptAndWrongTypesRefused) {
  const Layout L = helmet_preset("adult16");
  Json j = couplings_to_json(varied_set(L));
  j["receivers"]["S003"] = Json{{"delay_s", 2e-4}, {"gain_curvature_bound", 3e-6}, {"site", {{"room", 2}}}};
  const CouplingSet C = parse_couplings(j, "C.json", L);
  const ReceiverEstimate& r = C.receivers.at("S003");
  EXPECT_EQ(r.delay, 2e-4);
  EXPECT_EQ(r.gain_curvature_bound, 3e-6);
  EXPECT_EQ(receivers_to_json(C.receivers)["S003"]["site"], (Json{{"room", 2}}));
  EXPECT_EQ(C.receivers.at("S001").extra, R"({"vendor_note":"kept as written"})");
  // What the entry did not give is not written back as if estimated (fits, a 0 s delay).
  const Json back = receivers_to_json(C.receivers)["S003"];
  EXPECT_FALSE(back.contains("fits"));
  EXPECT_FALSE(back.contains("bandwidth_hz"));
  EXPECT_EQ(back["delay_s"], 2e-4);
  j["receivers"]["S003"]["frequencies"] = 3.5;
  EXPECT_THROW(parse_couplings(j, "C.json", L), InputError);
  j["receivers"]["S003"].erase("frequencies");
  j["receivers"]["S003"]["gain_curvature_std"] = "large";
  try {
    parse_couplings(j, "C.json", L);
    ADD_FAILURE() << "a string curvature was accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("receivers.S003.gain_curvature_std"), std::string::npos) << e.what();
  }
  j["receivers"]["S003"] = 5;
  EXPECT_THROW(parse_couplings(j, "C.json", L), InputError);
}
