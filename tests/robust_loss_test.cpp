// Robust losses end to end (localize --loss): seeded Monte-Carlo draws of a 32-sensor
// helmet, the simulator used as a library, errors against the Cramér–Rao bound.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <set>

#include "acquisition/coupling_simulator.h"
#include "estimation/crb.h"
#include "estimation/metrics.h"
#include "io/helmet_presets.h"
#include "network/localize.h"
#include "test_util.h"

using namespace opmloc;

namespace {

constexpr double kRho = 200e-15;  // T/sqrt(Hz)
constexpr double kWindow = 0.2;   // s
constexpr int kCleanDraws = 6;
// Against a per-edge Huber of k = 1.5 (below an inlier's sqrt(9): every edge on its linear
// part, an outlier pulls as hard as an inlier, no harder) the gain of the redescending
// loss is small: fewer draws do not resolve it.
constexpr int kOutlierDraws = 12;

struct Draw {
  Layout truth;
  CouplingSet couplings;
  double crb_position = 0;      ///< RMS position bound (m)
  std::set<std::string> hit;    ///< sensors with an outlier coupling
};

// One draw; `outliers` of the couplings (a fraction) replaced by a matrix of the size of
// the coupling itself (a gross error: a wrong channel, a glitch in the demodulation).
Draw draw(const Layout& nominal, int k, double outliers) {
  Draw d{perturb_layout(nominal, 0.004, 8.0 * kPi / 180, 300 + k), {}, 0, {}};
  CouplingSimOptions o;
  o.noise_density = kRho;
  o.window = kWindow;
  o.seed = 7000 + k;
  d.couplings = simulate_couplings(d.truth, o);
  d.crb_position = layout_crb(d.truth, test::crb_options(kRho, kWindow)).rms_position;
  std::mt19937_64 rng(900 + k);
  std::normal_distribution<double> g;
  std::vector<size_t> order(d.couplings.measurements.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::shuffle(order.begin(), order.end(), rng);
  const size_t n = static_cast<size_t>(std::lround(outliers * order.size()));
  for (size_t i = 0; i < n; ++i) {
    Measurement& m = d.couplings.measurements[order[i]];
    const double size = std::sqrt(m.coupling.squaredNorm() / m.coupling.size());
    for (int e = 0; e < m.coupling.size(); ++e) m.coupling.data()[e] = size * g(rng);
    d.hit.insert(m.source);
    d.hit.insert(m.receiver);
  }
  return d;
}

struct LossRun {
  double rms_error = 0;   ///< m, over draws and sensors
  double ratio = 0;       ///< RMS over draws of (RMS error / RMS bound)
  int not_ok = 0;         ///< sensors not ok among those without an outlier coupling
  int outliers_found = 0; ///< "outlier" diagnostics
};

LossRun run_loss(const std::vector<Draw>& draws, const Layout& nominal, const Loss& loss) {
  LossRun r;
  LocalizeOptions lo;
  lo.loss = loss;
  double se = 0, sr = 0;
  for (const Draw& d : draws) {
    const PosesFile P = localize(nominal, d.couplings, lo);
    for (const PoseEstimate& e : P.sensors) r.not_ok += !e.ok() && !d.hit.count(e.id);
    for (const Diagnostic& g : P.diagnostics) r.outliers_found += g.kind == FaultKind::kOutlier;
    const ShapeError err = shape_error(P.sensors, d.truth);
    se += err.rms_position * err.rms_position;
    sr += std::pow(err.rms_position / d.crb_position, 2);
  }
  r.rms_error = std::sqrt(se / draws.size());
  r.ratio = std::sqrt(sr / draws.size());
  return r;
}

}  // namespace

TEST(RobustLoss, StudentLossIsWithinTheBoundOnCleanDataWithEverySensorOk) {
  const Layout nominal = helmet_preset("adult32");
  std::vector<Draw> draws;
  for (int k = 0; k < kCleanDraws; ++k) draws.push_back(draw(nominal, k, 0.0));
  const LossRun st = run_loss(draws, nominal, Loss::student_t(4));
  const LossRun ls = run_loss(draws, nominal, Loss::gaussian());
  std::printf("[ clean adult32, %d draws ] RMS position error/CRB: student:4 %.3f, least squares %.3f\n", kCleanDraws, st.ratio,
              ls.ratio);
  EXPECT_EQ(st.not_ok, 0);
  EXPECT_LE(st.ratio, 1.2);
}

TEST(RobustLoss, StudentLossBeatsHuberWithTwoPercentOutlierCouplings) {
  const Layout nominal = helmet_preset("adult32");
  std::vector<Draw> draws;
  for (int k = 0; k < kOutlierDraws; ++k) draws.push_back(draw(nominal, 10 + k, 0.02));
  const LossRun st = run_loss(draws, nominal, Loss::student_t(4));
  const LossRun hu = run_loss(draws, nominal, Loss::huber(1.5));
  // The bound is the full data's: a sensor whose nearest pair is an outlier lost most of
  // its information, so both sit above it.
  std::printf("[ 2 %% outliers adult32, %d draws ] RMS position error: student:4 %.2f um (%.3f CRB), huber:1.5 %.2f um "
              "(%.3f CRB); outliers named %d / %d\n",
              kOutlierDraws, st.rms_error * 1e6, st.ratio, hu.rms_error * 1e6, hu.ratio, st.outliers_found, hu.outliers_found);
  EXPECT_EQ(st.not_ok, 0);
  EXPECT_LT(st.rms_error, hu.rms_error);
}
