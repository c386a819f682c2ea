// Issue 25: what the speed-ups must not change — the couplings text reads back as the
// JSON tree did, the demodulator and the tracker give the same result on any number of
// threads, the samples' fast hash ties a recording together as FNV-1a did.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>

#include "acquisition/coupling_simulator.h"
#include "acquisition/demodulator.h"
#include "acquisition/recording.h"
#include "acquisition/recording_simulator.h"
#include "io/couplings_check.h"
#include "io/couplings_fast.h"
#include "io/file_util.h"
#include "io/helmet_presets.h"
#include "io/json_util.h"
#include "io/parallel.h"
#include "test_util.h"

using namespace opmloc;
using opmloc::test::add_receiver_and_diagnostic;
using opmloc::test::load;
using opmloc::test::save;
using opmloc::test::workdir;

namespace {

CouplingSet varied_set(const Layout& L) {
  CouplingSimOptions o;
  o.noise_density = 2e-13;
  o.window = 0.2;
  CouplingSet C = simulate_couplings(L, o);
  for (size_t i = 0; i < C.measurements.size(); ++i) {
    Measurement& m = C.measurements[i];
    m.quadrature = m.coupling * 1e-3;
    m.frequency.assign(m.coupling.cols(), 22.0 + static_cast<double>(i % 7));
    if (i % 3 == 0) {  // a correlated covariance: written in full
      const int q = static_cast<int>(m.coupling.size());
      m.covariance = Eigen::MatrixXd::Identity(q, q) * 4e-26;
      m.covariance(0, 1) = m.covariance(1, 0) = 1e-26;
      m.diagonal = false;
    }
  }
  add_receiver_and_diagnostic(&C);
  return C;
}

void expect_same_set(const CouplingSet& a, const CouplingSet& b) {
  ASSERT_EQ(a.measurements.size(), b.measurements.size());
  for (size_t i = 0; i < a.measurements.size(); ++i) {
    const Measurement &x = a.measurements[i], &y = b.measurements[i];
    EXPECT_EQ(x.source, y.source);
    EXPECT_EQ(x.receiver, y.receiver);
    EXPECT_EQ(x.coupling, y.coupling) << i;  // bit for bit
    EXPECT_EQ(x.covariance, y.covariance) << i;
    EXPECT_EQ(x.quadrature, y.quadrature) << i;
    EXPECT_EQ(x.frequency, y.frequency) << i;
    EXPECT_EQ(x.diagonal, y.diagonal) << i;
  }
  EXPECT_EQ(receivers_to_json(a.receivers), receivers_to_json(b.receivers));
  EXPECT_EQ(diagnostics_to_json(a.diagnostics), diagnostics_to_json(b.diagnostics));
}

}  // namespace

TEST(CouplingsText, ParsesBitForBitToWhatTheJsonTreeParsesTo) {
  const Layout L = helmet_preset("adult16");
  const CouplingSet C = varied_set(L);
  const Json tree = couplings_to_json(C);
  const Json direct = parse_json_text(couplings_text(C, "C.json"), "C.json");
  EXPECT_EQ(direct, tree);  // the same document, value for value
  expect_same_set(parse_couplings(direct, "C.json", L), parse_couplings(tree, "C.json", L));
}

TEST(CouplingsText, NonFiniteValueIsRefusedNamingTheMeasurementAndKey) {
  const Layout L = helmet_preset("adult16");
  CouplingSet C = varied_set(L);
  C.measurements[4].quadrature(1, 2) = std::nan("");
  try {
    couplings_text(C, "C.json");
    FAIL() << "a NaN was written";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("C.json: measurements[4].quadrature"), std::string::npos) << e.what();
  }
}

TEST(CouplingsCheck, InMemoryCheckRefusesWhatTheReaderRefuses) {
  const Layout L = helmet_preset("adult16");
  CouplingSet C = varied_set(L);
  C.measurements[3].covariance(0, 1) *= 2;  // a full covariance (i % 3 == 0) no longer symmetric
  EXPECT_THROW(check_readable(C, &L, "C.json"), InputError);
  EXPECT_THROW(parse_couplings(couplings_to_json(C), "C.json", L), InputError);
  C = varied_set(L);
  C.measurements[5].receiver = "NOPE";
  EXPECT_THROW(check_readable(C, &L, "C.json"), InputError);
  C = varied_set(L);
  EXPECT_NO_THROW(check_readable(C, &L, "C.json"));
}

TEST(Demodulator, SameCouplingsOnOneAndTwoThreads) {
  RecordingSimOptions o;
  o.duration_per_source = 0.1;
  const SimulatedRecording rec = simulate_recording(helmet_preset("adult16"), o);
  DemodOptions one, two;
  one.jobs = 1;
  two.jobs = 2;
  const CouplingSet a = demodulate(rec.info, rec.samples, one), b = demodulate(rec.info, rec.samples, two);
  ASSERT_GT(a.measurements.size(), 100u);
  expect_same_set(a, b);
}

TEST(ParallelFor, EveryIndexOnceAndTheFirstErrorRethrown) {
  std::vector<int> hits(1000, 0);
  parallel_for(hits.size(), 2, [&](size_t i) { ++hits[i]; });
  for (int h : hits) EXPECT_EQ(h, 1);
  EXPECT_THROW(parallel_for(50, 2, [](size_t i) {
                 if (i == 17) throw InputError("item 17");
               }),
               InputError);
}

TEST(ContentHash, ChangesWithOneBitAndWithTheLength) {
  std::vector<double> x(1001, 1.5);
  const uint64_t h = content_hash64(x.data(), x.size() * 8);
  EXPECT_EQ(h, content_hash64(x.data(), x.size() * 8));
  x[500] = std::nextafter(1.5, 2.0);
  EXPECT_NE(h, content_hash64(x.data(), x.size() * 8));
  x[500] = 1.5;
  EXPECT_NE(h, content_hash64(x.data(), x.size() * 8 - 1));
  EXPECT_EQ(content_hash_hex(x.data(), 0).size(), 16u);
}

TEST(Recording, SidecarWithOnlyFnvStillReadsAndChangedSamplesAreRefused) {
  RecordingSimOptions o;
  o.duration_per_source = 0.1;  // at least one cycle of the lowest carrier (span_check.h)
  const SimulatedRecording rec = simulate_recording(helmet_preset("adult16"), o);
  const std::string dir = workdir("perf_tie");
  write_recording(dir, rec.info, rec.samples);
  Json j = load(dir + "/recording.json");
  ASSERT_TRUE(j.contains("samples_hash64"));
  ASSERT_EQ(j["samples_npy"].size(), 2u);  // bytes and fnv1a64 only: older readers compare it whole
  std::vector<double> y;
  EXPECT_NO_THROW(read_recording(dir, &y));
  ASSERT_EQ(y.size(), rec.samples.size());
  EXPECT_EQ(std::memcmp(y.data(), rec.samples.data(), y.size() * sizeof(double)), 0);  // NaNs included
  j.erase("samples_hash64");  // a recording written before issue 25
  save(dir + "/recording.json", j);
  EXPECT_NO_THROW(read_recording(dir, &y));
  std::vector<double> changed = rec.samples;
  changed[7] += 1e-15;
  write_recording(dir + "_b", rec.info, changed);
  std::filesystem::copy_file(dir + "_b/samples.npy", dir + "/samples.npy",
                             std::filesystem::copy_options::overwrite_existing);
  EXPECT_THROW(read_recording(dir, &y), InputError);  // checked with FNV-1a
  Json k = load(dir + "_b/recording.json");
  k["samples_hash64"] = "0000000000000000";
  save(dir + "_b/recording.json", k);
  EXPECT_THROW(read_recording(dir + "_b", &y), InputError);  // checked with the fast hash
}
