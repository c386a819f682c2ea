// `opmloc layout` and `opmloc couplings`: built-in helmets, perturbed and miscalibrated
// true layouts, head coils; coupling-level simulation.
#include "acquisition/coupling_simulator.h"
#include "cli/commands.h"
#include "io/file_util.h"
#include "io/couplings_check.h"
#include "io/helmet_presets.h"

namespace opmloc::cli {

Command register_layout(CLI::App& app) {
  struct Opt {
    std::string preset, output, truth, miscalibrate;
    double flex = 4.0, tilt = 8.0, head_guess_mm = 10.0;
    std::uint64_t seed = 1;
    int external = 0, head_coils = 0, cell = 0;
  };
  auto o = std::make_shared<Opt>();
  auto* c = app.add_subcommand("layout", "write a built-in helmet layout (and a perturbed 'true' one)");
  std::string names;
  for (const auto& n : helmet_preset_examples()) names += (names.empty() ? "" : ", ") + n;
  c->add_option("--preset", o->preset, "adult<N> or adult<N>_single (N = 4..256), e.g. " + names)->required();
  c->add_option("--output", o->output, "nominal layout file to write")->required();
  c->add_option("--truth", o->truth, "also write a perturbed layout: the helmet as it sits on a head");
  c->add_option("--flex-mm", o->flex, "mm, std of the sensor displacement along the normal")->capture_default_str();
  c->add_option("--tilt-deg", o->tilt, "degrees, std of the sensor tilt")->capture_default_str();
  c->add_option("--seed", o->seed, "random seed of the perturbation")->check(CLI::NonNegativeNumber)->capture_default_str();
  c->add_option("--external-sources", o->external, "add K fixed tri-axial coil sets around the head (loops of 2 cm, 20 turns, 1 mA)");
  c->add_option("--miscalibrate", o->miscalibrate,
                "draw the true sensors within tolerances, e.g. gain=0.03,moment=0.03,axis_deg=2,coil_axis_deg=2 "
                "(the tolerances are written into both layouts)");
  c->add_option("--head-coils", o->head_coils, "K head coils on the scalp (nasion, lpa, rpa, then the crown; K <= 8)");
  c->add_option("--head-guess-mm", o->head_guess_mm, "mm, error of the head-coil positions written as guesses")->capture_default_str();
  c->add_option("--cell", o->cell, "MNE OPM coil type (8001, 8002, 8101, 8201): its reference vapour cell and coil_type "
                "for every sensor (default: point cells)");
  return {c, [o, c] {
            if (o->truth.empty())  // they draw the true layout only
              for (const char* flag : {"--flex-mm", "--tilt-deg"})
                if (c->get_option(flag)->count() > 0)
                  warn("warning: %s shapes the true layout, which only --truth writes: it has no effect here\n", flag);
            if (o->external < 0 || o->external > 5) throw InputError("--external-sources: expected 0 to 5");
            if (!(o->flex >= 0) || !(o->tilt >= 0) || o->flex > 50 || o->tilt > 90)
              throw InputError("--flex-mm/--tilt-deg: expected 0..50 mm and 0..90 degrees");
            if (!(o->head_guess_mm >= 0) || o->head_guess_mm > 50) throw InputError("--head-guess-mm: expected 0 to 50");
            Layout nominal = helmet_preset(o->preset);
            if (o->cell != 0) set_reference_cell(&nominal, o->cell, "--cell");
            add_external_sources(&nominal, o->external);
            Layout truth = perturb_layout(nominal, o->flex * 1e-3, o->tilt * kPi / 180.0, o->seed);
            if (!o->miscalibrate.empty()) {
              const Tolerances t = parse_tolerances_spec(o->miscalibrate, "--miscalibrate");
              truth = miscalibrate(truth, t, o->seed);
              set_tolerances(&nominal, t);
              set_tolerances(&truth, t);
            }
            add_head_coils(&nominal, &truth, o->head_coils, o->head_guess_mm * 1e-3, o->seed);
            if (!o->truth.empty() && same_path(o->truth, o->output))
              throw InputError("--truth: the same file as --output; give each output its own name");
            write_layout_checked(o->output, nominal);
            if (!o->truth.empty()) write_layout_checked(o->truth, truth);
            info("wrote %d sensors to %s\n", nominal.num_sensors(), o->output.c_str());
            return 0;
          }};
}

Command register_couplings(CLI::App& app) {
  struct Opt {
    std::string layout, output, model = "exact";
    std::vector<std::string> faults;
    CouplingSimOptions sim;
  };
  auto o = std::make_shared<Opt>();
  auto* c = app.add_subcommand("couplings",
                               "couplings (opmloc.couplings/1) of every source->receiver pair of a layout taken as truth");
  c->add_option("--layout", o->layout, "layout file (opmloc.layout/1), poses taken as true")->required();
  c->add_option("--output", o->output, "couplings file to write, and FILE.bin beside it: its binary companion, "
                "which localize reads ~10x faster (OPMLOC_NO_COUPLINGS_BIN=1: not written)")->required();
  c->add_option("--model", o->model, "field model: exact (elliptic integrals) or dipole")->capture_default_str();
  c->add_option("--max-distance", o->sim.max_distance, "m, only pairs within this distance")->capture_default_str();
  c->add_option("--noise-density", o->sim.noise_density, "T/sqrt(Hz): add white noise sigma = RHO/sqrt(T) per entry");
  c->add_option("--window", o->sim.window, "s, acquisition window per coupling")->capture_default_str();
  c->add_option("--seed", o->sim.seed, "random seed of the noise")->check(CLI::NonNegativeNumber)->capture_default_str();
  c->add_option("--faults", o->faults, "hardware faults to inject: swap:A,B polarity:A/k dead-axis:A/k dead-coil:A/k "
                "move:A/Dmm (sources emit one after the other, a move happens half-way)");
  return {c, [o] {
            check_output(o->output, {o->layout});
            const Layout L = read_layout_within_limits(o->layout);
            o->sim.model = field_model(o->model);
            o->sim.faults = parse_faults(o->faults, L);
            const CouplingSet set = simulate_couplings(L, o->sim);
            write_couplings(o->output, set, &L);
            info("wrote %zu couplings to %s\n", set.measurements.size(), o->output.c_str());
            return 0;
          }};
}

}  // namespace opmloc::cli
