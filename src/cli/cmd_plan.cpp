// `opmloc plan`: the drive program that meets position and sensing-axis targets in the
// least time (planning/plan.h; INTERFACES.md, third release).
#include <algorithm>
#include <cmath>

#include "cli/commands.h"
#include "io/file_util.h"
#include "physics/scalar.h"
#include "planning/plan.h"

namespace opmloc::cli {

namespace {

void print_summary(const Layout& L, const PlanResult& r, const PlanOptions& o, const std::string& output) {
  const PlanCandidate& c = r.chosen;
  const int others = L.num_sources() + L.num_head_coils();
  const std::string with = others > 0 ? strformat(", with the %d fixed sources and head coils in every group,", others) : "";
  info("plan: %d of %d sensors emit (%d coils each)%s in %d groups, carriers %.3g Hz apart, drives down to %.2f x "
       "nominal\n",
       c.emitters, L.num_sensors(), c.coils, with.c_str(), c.groups, r.carrier_spacing, r.min_amplitude);
  const std::string held = o.confidence > 0 ? strformat(" (one acquisition at %.0f %%: %.1f um)", 100 * o.confidence,
                                                        c.position_figure * 1e6)
                                              : std::string();
  info("predicted: position %.1f um RMS%s (target %.1f), sensing axis %.4f deg RMS (target %.4f): %s\n",
       c.rms_position * 1e6, held.c_str(), o.target_position * 1e6, c.rms_sensing_axis * 180 / kPi,
       o.target_axis * 180 / kPi, c.targets_met ? "targets met" : "targets NOT met");
  if (r.rms_position_scale_known > 0)
    info("of the position bound, %.1f um is the common scale of all gains and moments (one number for the whole "
         "array, fixed by the priors; %.1f um if it were known, e.g. with --scale-reference in localize)\n",
         std::sqrt(std::max(0.0, c.rms_position * c.rms_position - r.rms_position_scale_known * r.rms_position_scale_known)) * 1e6,
         r.rms_position_scale_known * 1e6);
  info("one acquisition: RMS position error within %.1f-%.1f um with 90 %% probability; under the target with "
       "probability %.2f\n",
       c.rms_position_low * 1e6, c.rms_position_high * 1e6, c.position_target_probability);
  const double ratio = r.sequential_duration / c.duration;
  const std::string versus = ratio >= 1 ? strformat("%.0f x shorter", ratio) : strformat("%.1f x longer", 1 / ratio);
  info("duration %.3f s (one source at a time, 0.5 s each: %.1f s; %s) -> %s\n", c.duration, r.sequential_duration,
       versus.c_str(), output.c_str());
  for (const auto& w : r.warnings) warn("warning: %s\n", w.c_str());
}

}  // namespace

Command register_plan(CLI::App& app) {
  struct Opt {
    std::string layout, output, calibrate = "none", band, carriers, waveforms;
    double waveform_rate = 10000;
    double target_um = 100, target_deg = 0.1, settle_ms = 20;
    PlanOptions plan;
  };
  auto o = std::make_shared<Opt>();
  auto* c = app.add_subcommand(
      "plan", "the drive program (opmloc.schedule/1) that meets position and sensing-axis targets in the least time: "
              "several sources emitting at once on their own carriers, a subset of emitters, windows as short as the "
              "carriers allow; the predicted Cramer-Rao bound written in its \"plan\" key (docs/plan.md)");
  c->add_option("--layout", o->layout, "nominal layout (opmloc.layout/1; tolerances are the priors of --calibrate)")->required();
  c->add_option("--output", o->output, "schedule file to write")->required();
  c->add_option("--target-position-um", o->target_um, "um, RMS position bound to reach")->capture_default_str();
  c->add_option("--target-axis-deg", o->target_deg, "deg, RMS sensing-axis bound to reach")->capture_default_str();
  c->add_option("--calibrate", o->calibrate, "none, gains or full: the bound of the calibrated problem")->capture_default_str();
  c->add_option("--noise-density", o->plan.noise_density, "T/sqrt(Hz), white noise per axis")->capture_default_str();
  c->add_option("--corner-frequency", o->plan.corner_frequency, "Hz, 1/f corner of the noise")->capture_default_str();
  c->add_option("--ambient", o->plan.ambient, "shielded, unshielded or none: the guard kept at the line harmonics")
      ->capture_default_str();
  c->add_option("--line-frequency", o->plan.line_frequency, "Hz")->capture_default_str();
  c->add_option("--band", o->band, "LO,HI Hz: keep every carrier outside this band (the brain band stays free)");
  c->add_option("--carriers", o->carriers, "LO,HI Hz: the usable carriers (default 10,100: where a 100 Hz low-pass "
                                           "still passes 70 %)");
  c->add_option("--bandwidth-hz", o->plan.bandwidth, "Hz, receivers' first-order cut-off assumed by the prediction "
                                                     "(0: flat)")->capture_default_str();
  c->add_option("--sample-rate", o->plan.sample_rate, "Hz")->capture_default_str();
  c->add_option("--settle-ms", o->settle_ms, "ms left out after each switch")->capture_default_str();
  auto* range = c->add_option("--linear-range", o->plan.linear_range, "T, receivers' linear range (default: the layout's, else 4e-9)");
  c->add_option("--headroom", o->plan.headroom, "fraction of the linear range the drives may use at a receiver "
                                                "(predicted at the nominal layout)")->capture_default_str();
  c->add_option("--min-amplitude", o->plan.min_amplitude, "drives turned down to this fraction of nominal at most "
                                                          "(a receiver still beyond its range sits out the group)")
      ->capture_default_str();
  c->add_option("--zone", o->plan.zone_radius, "m, receivers demodulated for each emitter")->capture_default_str();
  c->add_option("--max-duration", o->plan.max_duration, "s: the best bound within this time instead");
  c->add_option("--confidence", o->plan.confidence,
                "probability in [0.5, 1): the position target holds for ONE acquisition's RMS error with this "
                "probability, not for the bound (calibrating, the common scale of gains and moments makes one "
                "acquisition scatter); longer programs (docs/plan.md)");
  c->add_option("--waveforms", o->waveforms, "directory: each coil's drive current (A) as a .npy column, and waveforms.json");
  c->add_option("--waveform-rate", o->waveform_rate, "Hz, sample rate of the waveforms")->capture_default_str();
  return {c, [o, range] {
            check_output_file(o->output, {o->layout});
            if (!o->waveforms.empty()) check_output(o->waveforms, {o->layout, o->output}, "--waveforms");
            const Layout L = read_layout_within_limits(o->layout);
            PlanOptions p = o->plan;
            if (range->count() == 0 && !L.sensors().empty() && L.sensors().front().model.linear_range)
              p.linear_range = *L.sensors().front().model.linear_range;
            if (!(o->target_um > 0) || o->target_um > 5e4)
              throw InputError("--target-position-um: expected a positive target in um, up to 5e4 (5 cm)");
            if (!(o->target_deg > 0) || o->target_deg > 28.6)
              throw InputError("--target-axis-deg: expected a positive target in degrees, up to 28.6 (0.5 rad)");
            p.target_position = o->target_um * 1e-6;
            p.target_axis = o->target_deg * kPi / 180;
            p.settle = o->settle_ms * 1e-3;
            p.calibration = calibration_level(o->calibrate, "--calibrate");
            parse_range(o->band, "--band", &p.band_lo, &p.band_hi);
            parse_range(o->carriers, "--carriers", &p.carrier_lo, &p.carrier_hi);
            p.log = [](const std::string& line) { info("%s\n", line.c_str()); };
            p.validate();  // before the first line of the search
            info("planning %d sensors (bound of each candidate program, fastest first):\n", L.num_sensors());
            const PlanResult r = plan_drives(L, p);
            write_schedule_checked(o->output, r.schedule, L);
            if (!o->waveforms.empty()) write_waveforms(o->waveforms, r.schedule, o->waveform_rate);
            print_summary(L, r, p, o->output);
            return 0;
          }};
}

}  // namespace opmloc::cli
