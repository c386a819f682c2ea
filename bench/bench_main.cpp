// opmloc benchmarks (targets from the issues; the numbers belong in notes, not in tests).
//   build/bench/opmloc_bench [--benchmark_filter=...]
#include <benchmark/benchmark.h>

#include <ceres/jet.h>

#include <random>

#include "acquisition/clean.h"
#include "acquisition/coupling_simulator.h"
#include "acquisition/demodulator.h"
#include "acquisition/recording_simulator.h"
#include "physics/cell.h"
#include "physics/coupling_jacobian.h"
#include "estimation/joint_solver.h"
#include "estimation/pair_estimator.h"
#include "io/couplings_bin.h"
#include "io/couplings_fast.h"
#include "io/helmet_presets.h"
#include "io/json_util.h"
#include "network/localize.h"
#include "acquisition/motion.h"
#include "tracking/tracker.h"

using namespace opmloc;

namespace {
const SensorModel& model(bool dipole) {
  static SensorModel h = helmet_preset("adult4").default_model;
  static SensorModel d = [] {
    SensorModel m = helmet_preset("adult4").default_model;
    for (auto& c : m.coils) { c.moment = c.dipole_moment(); c.type = CoilType::kDipole; }
    return m;
  }();
  return dipole ? d : h;
}
const Vec3d kP(0.021, -0.013, 0.017);
const Mat3d kR = exp_so3(Vec3d(0.3, -0.2, 0.5));
}  // namespace

static void BM_Coupling3x3(benchmark::State& state) {
  const SensorModel& m = model(state.range(0) == 1);
  Vec3d p = kP;
  for (auto _ : state) {
    benchmark::DoNotOptimize(p);
    CouplingMatrix<double> C = relative_coupling<double>(EmitterCoils::of(m), ReceiverAxes::of(m, {}), p, kR, FieldModel::kExact);
    benchmark::DoNotOptimize(C);
  }
  state.SetLabel(state.range(0) == 1 ? "dipole" : "exact helmholtz");
}
BENCHMARK(BM_Coupling3x3)->Arg(0)->Arg(1);

// Coupling with its Jacobians with respect to both poses (12 parameters): the analytic
// chain rule around the Jet<3> field gradient that the solvers use (arg 0/1), and the
// plain Jet<12> automatic differentiation of the whole coupling for reference (arg 2/3).
static void BM_Coupling3x3WithJacobians(benchmark::State& state) {
  const bool dipole = state.range(0) % 2 == 1;
  const SensorModel& m = model(dipole);
  const Pose ps, pr{kP, kR};
  const EmitterCoils src = EmitterCoils::of(m);
  const ReceiverAxes rcv = ReceiverAxes::of(m, {});
  if (state.range(0) < 2) {
    CouplingMatrix<double> C;
    CouplingDerivatives D;
    for (auto _ : state) {
      coupling_with_jacobians(src, rcv, ps, pr, FieldModel::kExact, false, &C, &D);
      benchmark::DoNotOptimize(D);
    }
    state.SetLabel(dipole ? "dipole, analytic chain" : "exact helmholtz, analytic chain");
    return;
  }
  using J12 = ceres::Jet<double, 12>;
  for (auto _ : state) {
    J12 x[12];
    for (int i = 0; i < 12; ++i) x[i] = J12(0.0, i);
    const Vec3<J12> p_s(x[0], x[1], x[2]), w_s(x[3], x[4], x[5]);
    const Vec3<J12> p_r = kP.cast<J12>() + Vec3<J12>(x[6], x[7], x[8]), w_r(x[9], x[10], x[11]);
    const CouplingMatrix<J12> C = coupling<J12>(src, rcv, p_s, exp_so3(w_s), p_r, Mat3<J12>(exp_so3(w_r) * kR.cast<J12>()),
                                                FieldModel::kExact);
    benchmark::DoNotOptimize(C);
  }
  state.SetLabel(dipole ? "dipole, Jet<12>" : "exact helmholtz, Jet<12>");
}
BENCHMARK(BM_Coupling3x3WithJacobians)->Arg(0)->Arg(1)->Arg(2)->Arg(3);

// The vapour cell (issue 27): one 3 x 3 coupling with its pose Jacobians for a receiver
// with MNE's 24-point 8101 cell against the point cell, at 2 cm (exact rule: 24 points)
// and 5 cm (far rule). Args: distance (mm), cell (0/1).
const SensorModel& cell_model() {
  static SensorModel m = [] {
    SensorModel c = helmet_preset("adult4").default_model;
    c.cell = mne_reference_cell(8101);
    return c;
  }();
  return m;
}
static void BM_CouplingCell(benchmark::State& state) {
  const SensorModel& m = state.range(1) ? cell_model() : model(false);
  const Pose ps, pr{kP.normalized() * (1e-3 * state.range(0)), kR};
  const EmitterCoils src = EmitterCoils::of(m);
  const ReceiverAxes rcv = ReceiverAxes::of(m, {});
  CouplingMatrix<double> C;
  CouplingDerivatives D;
  for (auto _ : state) {
    coupling_with_jacobians(src, rcv, ps, pr, FieldModel::kExact, false, &C, &D);
    benchmark::DoNotOptimize(D);
  }
  const int points = m.cell ? rcv.cell_rule(m.coils[0], pr.position, FieldModel::kExact).size() : 1;
  state.SetLabel(std::string(m.cell ? "8101 cell, " : "point cell, ") + std::to_string(points) + " points");
}
BENCHMARK(BM_CouplingCell)->Args({20, 0})->Args({20, 1})->Args({50, 0})->Args({50, 1});

// Pair solve: closed-form guess + LM on the exact model, both hemispheres (arg: 1 = the
// receiver has the 24-point 8101 cell, 3 cm apart: the exact rule).
static void BM_PairSolve(benchmark::State& state) {
  const SensorModel& m = state.range(0) ? cell_model() : model(false);
  const double sigma = 200e-15 / std::sqrt(0.2);
  std::mt19937_64 rng(1);
  std::normal_distribution<double> g;
  Eigen::MatrixXd C = relative_coupling<double>(EmitterCoils::of(m), ReceiverAxes::physical(m, {}), kP, kR, FieldModel::kExact);
  for (int i = 0; i < 9; ++i) C.data()[i] += sigma * g(rng);
  PairProblem P{&m, &m, {}, {C}, {Eigen::MatrixXd::Identity(9, 9) * sigma * sigma}};
  PairOptions o;
  o.prior_position = kP;
  int iters = 0;
  for (auto _ : state) {
    PairResult r = estimate_pair(P, o);
    iters = r.chosen.iterations + r.mirror.iterations;
    benchmark::DoNotOptimize(r);
  }
  state.counters["lm_iterations"] = iters;
  state.SetLabel(state.range(0) ? "8101 cell" : "point cell");
}
BENCHMARK(BM_PairSolve)->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond);

static void joint_bench(benchmark::State& state, bool full) {
  const std::string preset = "adult" + std::to_string(state.range(0));
  const Layout nominal = helmet_preset(preset);
  const Layout truth = perturb_layout(nominal, 0.004, 8.0 * kPi / 180, 1);
  CouplingSimOptions o;
  o.noise_density = 200e-15;
  o.window = 0.2;
  const CouplingSet C = simulate_couplings(truth, o);
  for (auto _ : state) {
    if (full) {
      PosesFile P = localize(nominal, C);
      benchmark::DoNotOptimize(P);
    } else {
      JointResult r = solve_joint(nominal, MeasurementGraph::build(nominal, C));
      benchmark::DoNotOptimize(r);
    }
  }
  state.counters["pairs"] = static_cast<double>(C.measurements.size());
}
// Joint ML solve from the nominal layout (no patent initialisation).
static void BM_JointSolve(benchmark::State& s) { joint_bench(s, false); }
// `opmloc localize` default: patent initialisation + joint solve + covariance.
static void BM_LocalizeJoint(benchmark::State& s) { joint_bench(s, true); }
BENCHMARK(BM_JointSolve)->Arg(64)->Arg(128)->Unit(benchmark::kMillisecond)->Iterations(3);
BENCHMARK(BM_LocalizeJoint)->Arg(64)->Arg(128)->Unit(benchmark::kMillisecond)->Iterations(3);

// `opmloc localize` on a miscalibrated 128-sensor helmet (tolerances 3 %, 2 degrees; the
// truth drawn within them), calibration none (Arg 0) or full (Arg 2): the diagnosis, the
// fault loop, the covariance and, with none, the model-error inflation included.
static void BM_LocalizeMiscalibrated128(benchmark::State& state) {
  static const auto data = [] {
    Tolerances t;
    t.gain = t.moment = 0.03;
    t.axis = t.coil_axis = 2.0 * kPi / 180;
    Layout nominal = helmet_preset("adult128");
    Layout truth = miscalibrate(perturb_layout(nominal, 0.004, 8.0 * kPi / 180, 1), t, 1);
    set_tolerances(&nominal, t);
    set_tolerances(&truth, t);
    CouplingSimOptions o;
    o.noise_density = 200e-15;
    o.window = 0.2;
    return std::make_pair(nominal, simulate_couplings(truth, o));
  }();
  LocalizeOptions lo;
  lo.calibration = state.range(0) == 2 ? CalibrationLevel::kFull : CalibrationLevel::kNone;
  for (auto _ : state) {
    PosesFile P = localize(data.first, data.second, lo);
    benchmark::DoNotOptimize(P);
  }
  state.SetLabel(state.range(0) == 2 ? "calibrate full" : "calibrate none");
}
BENCHMARK(BM_LocalizeMiscalibrated128)->Arg(0)->Arg(2)->Unit(benchmark::kMillisecond)->Iterations(2);

// Demodulation of a 128-sensor tri-axial recording at 2 kHz (fdm, 0.2 s per source:
// 25.6 s of recording, 384 channels). Reports the real-time factor on one core.
static void BM_Demodulate128(benchmark::State& state) {
  static const SimulatedRecording rec = [] {
    RecordingSimOptions o;
    o.duration_per_source = 0.2;
    return simulate_recording(helmet_preset("adult128"), o);
  }();
  for (auto _ : state) {
    CouplingSet C = demodulate(rec.info, rec.samples);
    benchmark::DoNotOptimize(C);
  }
  state.counters["realtime_x"] = benchmark::Counter(rec.acquisition_time * state.iterations(),
                                                    benchmark::Counter::kIsRate);
}
BENCHMARK(BM_Demodulate128)->Unit(benchmark::kMillisecond)->Iterations(3);

// Cleaning the same recording (`opmloc clean`: response identification, every window's
// fit, the subtraction through each receiver's response); goal >= 100 x real time.
static void BM_Clean128(benchmark::State& state) {
  static const SimulatedRecording rec = [] {
    RecordingSimOptions o;
    o.duration_per_source = 0.2;
    o.bandwidth_lo = 100;
    o.bandwidth_hi = 300;
    o.delay = 1.5e-3;
    return simulate_recording(helmet_preset("adult128"), o);
  }();
  std::vector<double> y;
  for (auto _ : state) {
    state.PauseTiming();  // the copy of the input (157 MB) is not the cleaning
    y = rec.samples;
    state.ResumeTiming();
    CleanReport r = clean_recording(rec.info, &y);
    benchmark::DoNotOptimize(r);
    benchmark::DoNotOptimize(y.data());
  }
  state.counters["realtime_x"] = benchmark::Counter(rec.acquisition_time * state.iterations(),
                                                    benchmark::Counter::kIsRate);
}
// Wall clock (both cores by default: OPMLOC_JOBS); realtime_x = recorded s per wall s.
BENCHMARK(BM_Clean128)->Unit(benchmark::kMillisecond)->Iterations(3)->UseRealTime();

// Simulation of the same recording (exact couplings, ambient, white + 1/f noise).
static void BM_Simulate128(benchmark::State& state) {
  RecordingSimOptions o;
  o.duration_per_source = 0.2;
  const Layout L = helmet_preset("adult128");
  double acq = 0;
  for (auto _ : state) {
    SimulatedRecording r = simulate_recording(L, o);
    acq = r.acquisition_time;
    benchmark::DoNotOptimize(r);
  }
  state.counters["realtime_x"] = benchmark::Counter(acq * state.iterations(), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_Simulate128)->Unit(benchmark::kMillisecond)->Iterations(1);

// The tracking input of BM_Track128 and BM_TrackJobs128: 128 sensors, 3 fixed external
// coil sets emitting continuously (fdm), 10 s of nodding at 2 kHz; built once.
struct Track128Input {
  Layout truth;
  SimulatedRecording rec;
};
static const Track128Input& track128_input() {
  static const Track128Input in = [] {
    Track128Input x;
    x.truth = helmet_preset("adult128");
    add_external_sources(&x.truth, 3);
    RecordingSimOptions o;
    o.duration = 10;
    o.continuous_fixed_sources = true;
    MotionSpec m;
    const Layout& L = x.truth;
    o.layout_at = [m, &L](double t) { return moved_layout(L, m, t); };
    x.rec = simulate_recording(x.truth, o);
    return x;
  }();
  return in;
}

// Tracking 128 sensors with 3 fixed external coil sets (fdm, nod), 10 s at 2 kHz: sliding
// 0.2 s windows every 0.1 s, demodulation + EKF updates; reports the real-time factor.
static void BM_Track128(benchmark::State& state) {
  const Layout& truth = track128_input().truth;
  const SimulatedRecording& rec = track128_input().rec;
  TrackerOptions t;
  for (auto _ : state) {
    TrackResult r = track_recording(truth, rec.info, rec.samples, t);
    benchmark::DoNotOptimize(r);
  }
  state.counters["realtime_x"] = benchmark::Counter(rec.acquisition_time * state.iterations(), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_Track128)->Unit(benchmark::kMillisecond)->Iterations(2);

// ---- issue 25: whole-command pieces, the same work with 1 and 2 threads (Arg: jobs).
namespace {
const SimulatedRecording& rec128() {
  static const SimulatedRecording rec = [] {
    RecordingSimOptions o;
    o.duration_per_source = 0.1;  // 12.8 s, 384 channels: bench/commands.sh's recording
    return simulate_recording(helmet_preset("adult128"), o);
  }();
  return rec;
}
const CouplingSet& couplings128() {
  static const CouplingSet C = demodulate(rec128().info, rec128().samples);
  return C;
}
}  // namespace

static void BM_DemodulateJobs128(benchmark::State& state) {
  DemodOptions d;
  d.jobs = static_cast<int>(state.range(0));
  rec128();  // simulated outside the timed loop
  for (auto _ : state) {
    CouplingSet C = demodulate(rec128().info, rec128().samples, d);
    benchmark::DoNotOptimize(C);
  }
  state.counters["realtime_x"] = benchmark::Counter(rec128().acquisition_time * state.iterations(),
                                                    benchmark::Counter::kIsRate);
}
// UseRealTime: with threads, x real time is per second of wall clock, not of CPU.
BENCHMARK(BM_DemodulateJobs128)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->Iterations(3)->UseRealTime();

// The couplings file's text: the JSON tree dumped (before issue 25) against the direct writer.
static void BM_CouplingsTextTree128(benchmark::State& state) {
  couplings128();  // demodulated outside the timed loop
  for (auto _ : state) {
    std::string t = couplings_to_json(couplings128()).dump(1);
    benchmark::DoNotOptimize(t);
  }
}
BENCHMARK(BM_CouplingsTextTree128)->Unit(benchmark::kMillisecond)->Iterations(2);

static void BM_CouplingsTextDirect128(benchmark::State& state) {
  couplings128();
  size_t bytes = 0;
  for (auto _ : state) {
    std::string t = couplings_text(couplings128(), "bench");
    bytes = t.size();
    benchmark::DoNotOptimize(t);
  }
  state.counters["MB"] = static_cast<double>(bytes) / 1e6;
}
BENCHMARK(BM_CouplingsTextDirect128)->Unit(benchmark::kMillisecond)->Iterations(3);

// Reading it back (what localize does with C.json).
static void BM_CouplingsParse128(benchmark::State& state) {
  const std::string text = couplings_text(couplings128(), "bench");
  const Layout L = helmet_preset("adult128");
  for (auto _ : state) {
    CouplingSet C = parse_couplings(parse_json_text(text, "bench"), "bench", L);
    benchmark::DoNotOptimize(C);
  }
}
BENCHMARK(BM_CouplingsParse128)->Unit(benchmark::kMillisecond)->Iterations(2);

// Its twin from the binary companion C.json.bin (what read_couplings does when the
// companion matches): the JSON's bytes hashed, the companion's decoded and checked by the
// same rules against the layout.
static void BM_CouplingsCompanionRead128(benchmark::State& state) {
  const std::string text = couplings_text(couplings128(), "bench");
  const std::string bin = couplings_bin_bytes(couplings128(), text);
  const Layout L = helmet_preset("adult128");
  for (auto _ : state) {
    std::optional<CouplingSet> C = couplings_from_bin(bin, text, L);
    if (!C) state.SkipWithError("the companion was refused");
    benchmark::DoNotOptimize(C);
  }
  state.counters["MB"] = static_cast<double>(bin.size()) / 1e6;
  state.counters["json_MB"] = static_cast<double>(text.size()) / 1e6;
}
BENCHMARK(BM_CouplingsCompanionRead128)->Unit(benchmark::kMillisecond)->Iterations(5);

static void BM_TrackJobs128(benchmark::State& state) {
  const Layout& truth = track128_input().truth;
  const SimulatedRecording& rec = track128_input().rec;
  TrackerOptions t;
  t.demod.jobs = static_cast<int>(state.range(0));
  for (auto _ : state) {
    TrackResult r = track_recording(truth, rec.info, rec.samples, t);
    benchmark::DoNotOptimize(r);
  }
  state.counters["realtime_x"] = benchmark::Counter(rec.acquisition_time * state.iterations(), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_TrackJobs128)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->Iterations(2)->UseRealTime();

BENCHMARK_MAIN();
