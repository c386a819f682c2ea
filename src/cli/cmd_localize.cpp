// `opmloc localize` and `opmloc crb`.
#include <cmath>

#include "cli/commands.h"
#include "io/file_util.h"
#include "math/stage_timer.h"
#include "estimation/crb.h"
#include "network/localize.h"

namespace opmloc::cli {

namespace {

// What the user reads after a localization: one line of figures, one per fault, and the
// consistency verdict with what to do about it.
void print_summary(const std::string& method, const PosesFile& P, const std::string& output) {
  const RunSummary& S = P.summary;
  info("%s: %d/%d sensors ok, %.3f s -> %s\n", method.c_str(), S.sensors_ok.value_or(0), S.sensors_total.value_or(0),
       S.time_s.value_or(0.0), output.c_str());
  for (const auto& w : S.warnings) warn("warning: %s\n", w.c_str());
  for (const auto& d : P.diagnostics) {
    // The poses file has every id; the terminal line names a few of a long list.
    constexpr size_t kNamed = 6;
    std::string who;
    for (size_t k = 0; k < d.sensors.size() && k < kNamed; ++k) who += (k ? "," : "") + d.sensors[k];
    if (d.sensors.size() > kNamed) who += ",... (" + std::to_string(d.sensors.size()) + " sensors)";
    // Repeats (a program that returns to a source) are combined as they should be: a note.
    const char* label = d.kind == FaultKind::kRepeatedMeasurements ? "note" : "fault";
    (d.kind == FaultKind::kRepeatedMeasurements ? info : warn)(
        "%s: %s %s%s%s%s: %s\n", label, d.kind_name().c_str(), who.c_str(),
         d.coil >= 0 ? (" coil " + std::to_string(d.coil)).c_str() : "", d.axis >= 0 ? (" axis " + std::to_string(d.axis)).c_str() : "",
         d.repaired ? " (repaired)" : "", d.evidence.c_str());
  }
  if (S.model_mismatch()) {
    std::string worst;
    if (S.joint)
      for (const auto& w : S.joint->worst) worst += (worst.empty() ? "" : ", ") + w.first;
    const double per_dof = S.joint ? S.joint->chi2_per_dof : S.patent_fit->chi2_per_dof;
    const double inflation = S.joint ? S.joint->inflation : S.patent_fit->covariance_inflation;
    const std::string model_error = S.joint && !S.joint->model_error.empty() ? S.joint->model_error : "chi2";
    warn("model mismatch: chi2/dof %.3g is beyond its 99.9 %% quantile; the reported uncertainties are inflated "
         "(x%.3g, %s). Worst sensors: %s.%s\n",
         per_dof, std::sqrt(inflation), model_error.c_str(), worst.empty() ? "-" : worst.c_str(),
         S.calibration.empty() || S.calibration == "none"
             ? " The sensors may not match their model: try --calibrate gains or --calibrate full."
             : "");
  }
  if (S.bound_rms_position)
    info("bound: %.3g um rms position with this calibration; %.3g um if the calibration were known\n",
         *S.bound_rms_position * 1e6, S.bound_rms_position_known_calibration.value_or(0.0) * 1e6);
}

}  // namespace

Command register_localize(CLI::App& app) {
  struct Opt {
    std::string layout, couplings, output, model = "exact", calibrate = "none", write_layout, loss = "none",
        method = "joint";
    bool no_repair = false;
    LocalizeOptions lo;
  };
  auto o = std::make_shared<Opt>();
  auto* c = app.add_subcommand("localize", "estimate every sensor pose (and, with --calibrate, its calibration) from measured couplings");
  c->add_option("--layout", o->layout, "nominal layout (opmloc.layout/1): models, tolerances and prior")->required();
  c->add_option("--couplings", o->couplings, "measured couplings (opmloc.couplings/1); its binary companion "
                "FILE.bin is read instead of parsing the JSON when it was written for exactly this file's bytes "
                "(OPMLOC_NO_COUPLINGS_BIN=1: never)")->required();
  c->add_option("--output", o->output, "poses file to write (opmloc.poses/1)")->required();
  c->add_option("--method", o->method, "joint (one ML estimate of all poses) or patent (pairwise, averaged, chained)")->capture_default_str();
  c->add_option("--reference", o->lo.reference, "sensor id whose layout pose anchors the frame (default: rigid fit to the nominal layout, or the fixed sources)");
  c->add_option("--model", o->model, "field model of the estimator: exact or dipole")->capture_default_str();
  c->add_option("--calibrate", o->calibrate, "none, gains (each axis gain and coil moment) or full (also every axis tilt), "
                "with the layout's tolerances as priors (joint method)")->capture_default_str();
  c->add_option("--scale-reference", o->lo.scale_references, "anchor the global scale of a calibration: ID (a sensor whose model is exact) "
                "or ID1,ID2=DIST (a known distance in m)");
  c->add_option("--write-layout", o->write_layout, "with --calibrate: write the calibrated layout (estimated models and gains, tolerances shrunk to the posterior std)");
  c->add_flag("--no-repair", o->no_repair, "report faults (diagnostics) without repairing swaps and polarities");
  c->add_option("--zone-radius", o->lo.patent.zone_radius, "m, patent emission zone: receivers within this nominal distance")->capture_default_str();
  c->add_option("--zone-hops", o->lo.patent.zone_hops, "patent emission zone as k hops of the nearest-neighbour graph (overrides --zone-radius)");
  c->add_option("--loss", o->loss, "robust loss on each coupling's whitened residual norm: none (least squares), huber:K, "
                "student:NU (multivariate Student-t, e.g. student:4) or cauchy:C; K and C in sigma units")->capture_default_str();
  c->add_option("--max-iterations", o->lo.max_iterations, "Levenberg-Marquardt iterations")->capture_default_str();
  return {c, [o] {
            check_output_file(o->output, {o->layout, o->couplings});
            if (!o->write_layout.empty() && same_path(o->write_layout, o->output))
              throw InputError("--write-layout: " + o->write_layout + " is also the --output file; name another file");
            if (!o->write_layout.empty())
              check_output_file(o->write_layout, {o->layout, o->couplings}, "--write-layout");
            const Layout L = read_layout_within_limits(o->layout);
            const CouplingSet C = [&] { StageTimer t("cli: read couplings"); return read_couplings(o->couplings, L); }();
            LocalizeOptions lo = o->lo;
            lo.model = field_model(o->model);
            lo.loss = parse_loss(o->loss);
            lo.calibration = calibration_level(o->calibrate, "--calibrate");
            lo.method = localize_method(o->method, "--method");
            lo.repair = !o->no_repair;
            if (!o->write_layout.empty() && lo.calibration == CalibrationLevel::kNone)
              throw InputError("--write-layout: needs --calibrate gains or full");
            lo.progress = progress;
            Layout calibrated;
            const PosesFile P = [&] { StageTimer t("cli: localize"); return localize(L, C, lo, o->write_layout.empty() ? nullptr : &calibrated); }();
            { StageTimer t("cli: write poses"); write_poses(o->output, P); }
            if (!o->write_layout.empty()) write_layout_checked(o->write_layout, calibrated);
            int ok = 0;
            for (const auto& e : P.sensors) ok += e.ok();
            if (ok == 0) throw InputError(o->couplings + ": no sensor could be localized (see the statuses in " + o->output + ")");
            print_summary(to_string(lo.method), P, o->output);
            return 0;
          }};
}

Command register_crb(CLI::App& app) {
  struct Opt {
    std::string layout, output, reference, calibrate = "none";
    std::vector<std::string> scale;
    CrbOptions crb;
  };
  auto o = std::make_shared<Opt>();
  auto* c = app.add_subcommand("crb", "Cramér-Rao bound of every sensor pose (Bayesian with --calibrate) for a layout taken as truth");
  c->add_option("--layout", o->layout, "layout (poses taken as true; tolerances are the priors of --calibrate)")->required();
  c->add_option("--noise-density", o->crb.noise_density, "T/sqrt(Hz)")->capture_default_str();
  c->add_option("--window", o->crb.window, "s per coupling")->capture_default_str();
  c->add_option("--max-distance", o->crb.max_distance, "m")->capture_default_str();
  c->add_option("--reference", o->reference, "sensor id anchoring the frame (default: rigid fit, or the fixed sources)");
  c->add_option("--calibrate", o->calibrate, "none, gains or full: the bound of the calibrated problem")->capture_default_str();
  c->add_option("--scale-reference", o->scale, "ID (a sensor whose model is exact) or ID1,ID2=DIST (m)");
  c->add_option("--output", o->output, "also write the bound as an opmloc.poses/1 file");
  return {c, [o] {
            if (!o->output.empty()) check_output_file(o->output, {o->layout});
            const Layout L = read_layout_within_limits(o->layout);
            CrbOptions co = o->crb;
            co.calibration = calibration_level(o->calibrate, "--calibrate");
            if (!o->reference.empty()) co.reference = L.sensor_index(o->reference, "--reference");
            apply_scale_references(L, o->scale, &co.trusted, &co.distances);
            const CrbResult r = layout_crb(L, co);
            if (r.measurements == 0)
              throw InputError("--max-distance: no pair of the layout is within " + format_number(co.max_distance, "%g") +
                               " m: there is no coupling to bound anything with");
            std::printf("# Cramer-Rao bound: %d couplings, noise %.3g T/sqrt(Hz), window %.3g s, calibration %s, gauge %s\n",
                        r.measurements, co.noise_density, co.window, o->calibrate.c_str(), r.gauge.c_str());
            std::printf("id\tstatus\tpos_std_m\tori_std_rad%s\n", co.calibration != CalibrationLevel::kNone ? "\tgain_std\taxis_std_rad" : "");
            for (const auto& e : r.sensors) {
              std::printf("%s\t%s\t%.4g\t%.4g", e.id.c_str(), e.status_string().c_str(),
                          std::sqrt(e.covariance.block<3, 3>(0, 0).trace()), std::sqrt(e.covariance.block<3, 3>(3, 3).trace()));
              if (e.calibration) {
                double g = 0, a = 0;
                for (size_t k = 0; k < e.calibration->gains.size(); ++k) {
                  g += std::pow(e.calibration->gain_std[k] / e.calibration->gains[k], 2);
                  a += std::pow(e.calibration->sensing_axis_std[k], 2);
                }
                const double n = std::max<size_t>(1, e.calibration->gains.size());
                std::printf("\t%.4g\t%.4g", std::sqrt(g / n), std::sqrt(a / n));
              }
              std::printf("\n");
            }
            std::printf("# rms position %.4g m, rms orientation %.4g rad (%.4g deg)\n", r.rms_position, r.rms_orientation,
                        r.rms_orientation * 180.0 / kPi);
            if (co.calibration != CalibrationLevel::kNone)
              std::printf("# rms sensing axis %.4g rad, rms relative gain %.4g\n", r.rms_sensing_axis, r.rms_gain);
            if (L.num_head_coils() > 0) std::printf("# rms head coil position %.4g m\n", r.rms_head_coil);
            if (!o->output.empty()) {
              PosesFile P;
              P.frame = L.frame;
              P.method = "crb";
              P.sensors = r.sensors;
              P.head_coils = r.head_coils;
              P.summary.bound = BoundSummary{co.noise_density, co.window, co.max_distance, o->calibrate, r.gauge,
                                             r.rms_position, r.rms_orientation, r.rms_sensing_axis, r.rms_gain};
              write_poses(o->output, P);
            }
            return 0;
          }};
}

}  // namespace opmloc::cli
