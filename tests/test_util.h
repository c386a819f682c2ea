// Shared helpers for the tests: a seeded RNG, random rotations, numerical Biot–Savart.
#pragma once

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <random>
#include <string>

#include "estimation/crb.h"
#include "io/helmet_presets.h"
#include "io/json_util.h"
#include "physics/rotation.h"
#include "physics/scalar.h"
#include "physics/sensor_model.h"

namespace opmloc::test {

/// A typical OPM datasheet's tolerances: gains and moments 3 %, axes and coils 2 deg.
inline Tolerances datasheet() { return datasheet_tolerances(); }

/// A receiver estimate (with a key opmloc does not know) and a diagnostic, as the
/// demodulator adds them: what the couplings writers and readers must carry.
inline void add_receiver_and_diagnostic(CouplingSet* C) {
  C->receivers["S001"].delay = 1.25e-4;
  C->receivers["S001"].bandwidth = 0.1 + 0.2;
  C->receivers["S001"].extra = R"({"vendor_note":"kept as written"})";
  Diagnostic d;
  d.kind = FaultKind::kSaturated;
  d.sensors = {"S002"};
  d.axis = 1;
  C->diagnostics = {d};
}

inline Vec3d random_unit(std::mt19937_64& rng) {
  std::normal_distribution<double> g;
  return Vec3d(g(rng), g(rng), g(rng)).normalized();
}

inline Mat3d random_rotation(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> u(0.0, kPi);
  return exp_so3(Vec3d(random_unit(rng) * u(rng)));
}

/// Biot–Savart field of a loop (radius a, current I, axis u, centre 0) at d by the
/// trapezoidal rule over N points (spectrally accurate for a periodic integrand),
/// accumulated in long double.
inline Vec3d biot_savart_loop(double a, double I, const Vec3d& u, const Vec3d& d, int N = 4000) {
  Vec3d e1 = u.unitOrthogonal();
  Vec3d e2 = u.cross(e1);
  long double B[3] = {0, 0, 0};
  const long double dphi = 2.0L * 3.14159265358979323846264338327950288L / N;
  for (int k = 0; k < N; ++k) {
    const long double phi = dphi * k;
    const long double c = std::cos(phi), s = std::sin(phi);
    long double r[3], dl[3], R[3];
    for (int i = 0; i < 3; ++i) {
      r[i] = a * (c * e1(i) + s * e2(i));
      dl[i] = a * (-s * e1(i) + c * e2(i)) * dphi;
      R[i] = d(i) - r[i];
    }
    const long double n2 = R[0] * R[0] + R[1] * R[1] + R[2] * R[2];
    const long double inv3 = 1.0L / (n2 * std::sqrt(n2));
    B[0] += (dl[1] * R[2] - dl[2] * R[1]) * inv3;
    B[1] += (dl[2] * R[0] - dl[0] * R[2]) * inv3;
    B[2] += (dl[0] * R[1] - dl[1] * R[0]) * inv3;
  }
  const long double k = 1e-7L * I;  // mu0 / (4 pi)
  return Vec3d(double(k * B[0]), double(k * B[1]), double(k * B[2]));
}

/// The bound's options for white noise rho / sqrt(window) on every pair within max_distance.
inline CrbOptions crb_options(double rho, double window, double max_distance = 0.20,
                              CalibrationLevel calibration = CalibrationLevel::kNone) {
  CrbOptions o;
  o.noise_density = rho;
  o.window = window;
  o.max_distance = max_distance;
  o.calibration = calibration;
  return o;
}

inline std::string source_path(const std::string& rel) {
  return std::string(OPMLOC_SOURCE_DIR) + "/" + rel;
}

/// The independent implementation's example files (a copy of ../shared/examples kept in
/// tests/data so the suite does not depend on what lies beside the checkout).
inline std::string shared_examples(const std::string& file) {
  return std::string(OPMLOC_SOURCE_DIR) + "/tests/data/" + file;
}

/// Runs the CLI (`args` after the binary; may use shell syntax); returns the exit status
/// (-1 when killed by a signal) and stderr.
inline int run_cli(const std::string& args, std::string* err, const std::string& prefix = "") {
  // One file per test: ctest runs tests in parallel processes.
  const std::string errfile = testing::TempDir() + "/cli_err_" +
                              testing::UnitTest::GetInstance()->current_test_info()->name() + ".txt";
  const std::string cmd = prefix + std::string(OPMLOC_BINARY) + " " + args + " 2>" + errfile + " >/dev/null";
  const int rc = std::system(cmd.c_str());  // /bin/sh: `prefix` may be "ulimit -f 8; "
  std::ifstream in(errfile);
  err->assign(std::istreambuf_iterator<char>(in), {});
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

/// A fresh directory for the running test (ctest runs tests in parallel processes, and
/// two checkouts may run their suites at once: the process id keeps them apart).
inline std::string workdir(const std::string& prefix) {
  const std::string d = testing::TempDir() + "/" + prefix + testing::UnitTest::GetInstance()->current_test_info()->name() +
                        "_" + std::to_string(::getpid());
  std::filesystem::remove_all(d);
  std::filesystem::create_directories(d);
  return d;
}

inline Json load(const std::string& path) { return read_json_file(path); }
inline void save(const std::string& path, const Json& j) { std::ofstream(path) << j.dump(); }
inline std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

/// Exit 2, exactly one line, containing `needle`: the CLI's bad-input contract.
inline void expect_input_error(int rc, const std::string& err, const std::string& needle) {
  EXPECT_EQ(rc, 2) << err;
  EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << err;
  EXPECT_NE(err.find(needle), std::string::npos) << "expected \"" << needle << "\" in: " << err;
}

}  // namespace opmloc::test
