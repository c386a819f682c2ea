// `opmloc demo`: the main job end to end on a built-in helmet.
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <optional>

#include "acquisition/demodulator.h"
#include "acquisition/recording_simulator.h"
#include "acquisition/schedule.h"
#include "cli/commands.h"
#include "io/file_util.h"
#include "estimation/crb.h"
#include "estimation/metrics.h"
#include "io/helmet_presets.h"
#include "network/localize.h"
#include "planning/plan.h"
#include "report/report.h"

namespace opmloc::cli {

namespace {

using Clock = std::chrono::steady_clock;
double since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

struct DemoOptions {
  std::string output = "out/demo";
  std::string preset = "adult64";
  std::string protocol = "plan";
  double plan_target_um = 30;
  std::string ambient = "unshielded";
  double duration_per_source = 0.5;
  std::uint64_t seed = 1;
  bool miscalibrated = false;
};

/// The miscalibration of `--miscalibrated`: ordinary data-sheet tolerances.
Tolerances demo_tolerances() { return datasheet_tolerances(); }

struct Row {
  std::string name;
  PosesFile poses;
  double seconds = 0;
};

// RMS angle (rad) between the estimated and the true sensing axes, rigidly aligned: the
// calibrated estimate's sensing axes, or the body frame's axes of an uncalibrated one.
double sensing_axis_error(const PosesFile& P, const Layout& truth) {
  const SE3 T = fit_to_layout(P.sensors, truth);
  double s = 0;
  int n = 0;
  for (const auto& e : P.sensors) {
    const auto r = truth.find(e.id);
    if (!e.ok() || !r) continue;
    const Element& t = truth.sensor(r->sensor());
    for (int k = 0; k < t.model.n(); ++k) {
      const Vec3d v = e.calibration ? Vec3d(T.R * e.calibration->sensing_axes[k]) : Vec3d(T.R * e.pose.R * truth.default_model.measure_axes[k]);
      s += std::pow(std::acos(std::clamp(v.normalized().dot(t.pose.R * t.model.measure_axes[k]), -1.0, 1.0)), 2);
      ++n;
    }
  }
  return n ? std::sqrt(s / n) : 0.0;
}

void print_row(const Row& r, const Layout& truth, double crb_p, double crb_o) {
  const ShapeError e = shape_error(r.poses.sensors, truth);
  double rp, ro;
  rms_std(r.poses.sensors, &rp, &ro);
  std::printf("%-16s %3d/%-3zu %13.2f %14.4f %15.4f %8.2f %8.2f %12.2f %9s %9.2f\n", r.name.c_str(), e.sensors,
              r.poses.sensors.size(), e.rms_position * 1e6, e.rms_orientation * 180 / kPi,
              sensing_axis_error(r.poses, truth) * 180 / kPi, e.rms_position / crb_p, e.rms_orientation / crb_o, rp * 1e6,
              r.poses.summary.model_mismatch() ? "yes" : "no", r.seconds);
}

// What the stages of the demo hand each other.
struct DemoRun {
  DemoRun(const DemoOptions& opt, std::string out) : o(opt), dir(std::move(out)) {}
  const DemoOptions& o;
  std::string dir;
  Json timing = Json::object();
  Layout nominal, truth;
  SimulatedRecording rec;
  std::optional<PlanResult> plan;
  DemodReport dr;
  CouplingSet C;
  CrbResult crb, crb_cal;
  std::vector<Row> rows;
};

void make_layouts(DemoRun* d) {
  const auto t0 = Clock::now();
  const DemoOptions& o = d->o;
  d->nominal = helmet_preset(o.preset);
  d->truth = perturb_layout(d->nominal, 0.004, 8.0 * kPi / 180.0, o.seed);
  if (o.miscalibrated) {
    d->truth = miscalibrate(d->truth, demo_tolerances(), o.seed);
    set_tolerances(&d->nominal, demo_tolerances());
    set_tolerances(&d->truth, demo_tolerances());
  }
  write_layout(d->dir + "/nominal_layout.json", d->nominal);
  write_layout(d->dir + "/true_layout.json", d->truth);
  d->timing["layout_s"] = since(t0);
}

// `--protocol plan` (the default): the drive program of `opmloc plan` for the nominal
// layout (targets: --plan-target-um, 0.1 deg; calibrated when --miscalibrated).
void make_plan(DemoRun* d, RecordingSimOptions* so) {
  const auto t0 = Clock::now();
  PlanOptions po;
  po.target_position = d->o.plan_target_um * 1e-6;
  po.calibration = d->o.miscalibrated ? CalibrationLevel::kFull : CalibrationLevel::kNone;
  po.ambient = d->o.ambient;
  d->plan = plan_drives(d->nominal, po);
  write_schedule(d->dir + "/plan.json", d->plan->schedule);
  so->program = d->plan->schedule;
  d->timing["plan_s"] = since(t0);
}

void simulate_and_demodulate(DemoRun* d) {
  auto t0 = Clock::now();
  RecordingSimOptions so;
  if (d->o.protocol == "plan") make_plan(d, &so);
  t0 = Clock::now();
  so.protocol = d->o.protocol == "plan" ? Protocol::kFdm : protocol_from_string(d->o.protocol, "--protocol");
  so.ambient = d->o.ambient;
  so.duration_per_source = d->o.duration_per_source;
  so.seed = d->o.seed + 1;
  so.progress = [](double f) { progress("simulate", f); };
  d->rec = simulate_recording(d->truth, so);
  write_recording(d->dir + "/recording", d->rec.info, d->rec.samples);
  write_schedule(d->dir + "/recording/schedule.json", schedule_of(d->rec.info));
  d->timing["simulate_s"] = since(t0);
  t0 = Clock::now();
  d->C = demodulate(d->rec.info, d->rec.samples, DemodOptions{}, &d->dr);
  write_couplings(d->dir + "/couplings.json", d->C);
  d->timing["demodulate_s"] = since(t0);
}

// The bound of this very acquisition: Fisher information with the demodulated sigmas
// at the true poses, in the rigid-fit gauge (the shape error's bound); with a
// miscalibrated array, also the Bayesian bound of the calibrated problem.
void bounds(DemoRun* d) {
  const auto t0 = Clock::now();
  const MeasurementGraph graph = MeasurementGraph::build(d->truth, d->C);
  d->crb = acquisition_crb(d->truth, graph, CrbOptions{});
  if (d->o.miscalibrated) {
    CrbOptions co;
    co.calibration = CalibrationLevel::kFull;
    d->crb_cal = acquisition_crb(d->truth, graph, co);
  }
  d->timing["crb_s"] = since(t0);
}

void print_plan(const DemoRun& d) {
  const PlanCandidate& c = d.plan->chosen;
  std::printf("plan: %d emitters in %d groups emitting at once, %.2f s of acquisition instead of %.1f s one source at a "
              "time (0.5 s each): %.1f s saved, %.3g x shorter; predicted %.1f um, %.4f deg (targets %.0f um, 0.1 deg%s)\n",
              c.emitters, c.groups, c.duration, d.plan->sequential_duration, d.plan->sequential_duration - c.duration,
              d.plan->sequential_duration / c.duration, c.rms_position * 1e6, c.rms_sensing_axis * 180 / kPi,
              d.o.plan_target_um, c.targets_met ? ", met" : ", NOT met");
}

void print_header(const DemoRun& d) {
  const DemoOptions& o = d.o;
  const std::string per = d.plan ? std::string("planned") : strformat("%.2f s per source", o.duration_per_source);
  std::printf("opmloc demo: %s (%d sensors%s), protocol %s, %s, %s: %.1f s of "
              "acquisition, %d couplings demodulated (%d dropped); response: %s\n",
              o.preset.c_str(), d.nominal.num_sensors(), o.miscalibrated ? ", miscalibrated 3 %/3 %/2 deg/2 deg" : "",
              o.protocol.c_str(), o.ambient.c_str(), per.c_str(), d.rec.acquisition_time, d.dr.pairs,
              d.dr.pairs_dropped, d.dr.response.c_str());
  if (d.plan) print_plan(d);
  std::printf("stages: layout %.2f s, simulate %.2f s, demodulate %.2f s, bound %.2f s\n", d.timing["layout_s"].get<double>(),
              d.timing["simulate_s"].get<double>(), d.timing["demodulate_s"].get<double>(), d.timing["crb_s"].get<double>());
  std::printf("Cramer-Rao bound of this acquisition (shape): %.2f um, %.4f deg", d.crb.rms_position * 1e6,
              d.crb.rms_orientation * 180 / kPi);
  if (o.miscalibrated)
    std::printf("; Bayesian bound with the calibration estimated: %.2f um, %.4f deg", d.crb_cal.rms_position * 1e6,
                d.crb_cal.rms_orientation * 180 / kPi);
  std::printf("\n\n%-16s %7s %13s %14s %15s %8s %8s %12s %9s %9s\n", "method", "ok", "rms pos (um)", "rms ori (deg)",
              "sensing (deg)", "pos/CRB", "ori/CRB", "std (um)", "mismatch", "time (s)");
}

void localize_all(DemoRun* d) {
  auto run = [&](const std::string& name, const std::string& method, CalibrationLevel cal) {
    LocalizeOptions lo;
    lo.method = localize_method(method, "method");
    lo.calibration = cal;
    lo.progress = [](const std::string& s, double f) { progress(s, f); };
    const auto t = Clock::now();
    Row r{name, localize(d->nominal, d->C, lo), 0};
    r.seconds = since(t);
    d->timing["localize_" + name + "_s"] = r.seconds;
    d->rows.push_back(std::move(r));
  };
  run("joint", "joint", CalibrationLevel::kNone);
  if (d->o.miscalibrated) run("joint-calibrated", "joint", CalibrationLevel::kFull);
  run("patent", "patent", CalibrationLevel::kNone);
  for (auto& r : d->rows) {
    const CrbResult& b = r.name == "joint-calibrated" ? d->crb_cal : d->crb;
    print_row(r, d->truth, b.rms_position, b.rms_orientation);
    const ShapeError e = shape_error(r.poses.sensors, d->truth);
    r.poses.summary.demo = TruthCheck{e.rms_position, e.rms_orientation, b.rms_position, b.rms_orientation};
    write_poses(d->dir + "/poses_" + r.name + ".json", r.poses);
  }
  if (d->o.miscalibrated)
    std::printf("(pos/CRB of joint-calibrated is against the Bayesian bound of the calibrated problem; the others against the "
                "bound with the calibration known)\n");
}

void report(DemoRun* d) {
  const auto t0 = Clock::now();
  const DemoOptions& o = d->o;
  const Row& shown = d->rows[o.miscalibrated ? 1 : 0];
  ReportInput in;
  in.nominal = &d->nominal;
  in.poses = &shown.poses;
  in.truth = &d->truth;
  in.title = "opmloc demo: " + o.preset + ", " + o.protocol + ", " + shown.name;
  in.extra = Json{{"CRB rms position (m)", d->crb.rms_position}, {"CRB rms orientation (rad)", d->crb.rms_orientation},
                  {"acquisition time (s)", d->rec.acquisition_time}, {"stage times (s)", d->timing}};
  if (o.miscalibrated) {
    in.extra["Bayesian CRB with calibration, rms position (m)"] = d->crb_cal.rms_position;
    in.extra["uncalibrated joint: rms position error (m)"] = shape_error(d->rows[0].poses.sensors, d->truth).rms_position;
  }
  write_report(d->dir + "/report.html", in);
  d->timing["report_s"] = since(t0);
}

int run_demo(const DemoOptions& o) {
  std::error_code ec;
  std::filesystem::create_directories(o.output, ec);
  if (ec) throw InputError("--output: cannot create directory " + o.output + ": " + ec.message());
  DemoRun d(o, o.output);
  make_layouts(&d);
  simulate_and_demodulate(&d);
  bounds(&d);
  print_header(d);
  localize_all(&d);
  report(&d);
  std::printf("\nwrote %s/: nominal_layout.json, true_layout.json, recording/, couplings.json, poses_*.json, report.html\n",
              d.dir.c_str());
  return 0;
}

}  // namespace

Command register_demo(CLI::App& app) {
  auto o = std::make_shared<DemoOptions>();
  auto* c = app.add_subcommand("demo",
      "end-to-end example on a built-in helmet: layout -> simulate -> demodulate -> localize (joint and patent) -> report; "
      "accuracy against the truth and the Cramer-Rao bound");
  c->add_option("--output", o->output, "directory for the layouts, recording, couplings, poses and report")->capture_default_str();
  c->add_option("--preset", o->preset, "helmet preset")->capture_default_str();
  c->add_option("--protocol", o->protocol, "plan (the program of `opmloc plan`: several sources at once), or one "
                                           "source at a time: tdm, fdm or cdm")->capture_default_str();
  c->add_option("--plan-target-um", o->plan_target_um, "um, the position target of the plan")->capture_default_str();
  c->add_option("--ambient", o->ambient, "unshielded, shielded or none")->capture_default_str();
  c->add_option("--duration-per-source", o->duration_per_source, "s of emission per source (tdm, fdm, cdm)")->capture_default_str();
  c->add_option("--seed", o->seed, "random seed")->check(CLI::NonNegativeNumber)->capture_default_str();
  c->add_flag("--miscalibrated", o->miscalibrated,
              "sensors off their model by 3 % gain, 3 % moment, 2 deg axes and coil axes: uncalibrated, calibrated "
              "(--calibrate full) and the bounds side by side");
  return {c, [o] { return run_demo(*o); }};
}

}  // namespace opmloc::cli
