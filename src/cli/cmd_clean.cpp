// `opmloc clean`: the localization drives out of the MEG data (acquisition/clean.h).
#include <limits>

#include "acquisition/clean.h"
#include "cli/commands.h"
#include "io/file_util.h"

namespace opmloc::cli {

Command register_clean(CLI::App& app) {
  struct Opt {
    std::string input, output, layout, schedule;
    RawInputOptions ri;
    CleanOptions clean;
  };
  auto o = std::make_shared<Opt>();
  auto* c = app.add_subcommand("clean",
      "remove every drive of the schedule (sensors' coils, head coils, external coils) from every channel, through "
      "each receiver's estimated response; the emitters' own channels marked BAD_ as MNE annotations (docs/clean.md)");
  c->add_option("recording", o->input, "FIF raw file (.fif) or FIL/BIDS recording (<root>_meg.bin beside its _channels.tsv and "
                "_meg.json), as recorded while the schedule played")->required();
  c->add_option("--output", o->output, "cleaned FIF file to write (a FIF input: its copy with the cleaned samples and "
                "the annotations; a FIL input: a new FIF, float32, loc from the layout)")->required();
  c->add_option("--layout", o->layout, "layout with each sensor's channel names")->required();
  c->add_option("--schedule", o->schedule, "drive program (opmloc.schedule/1)")->required();
  add_vendor_input_options(c, &o->ri, "T: samples at or beyond it are left out of the fits and marked (default: the "
                           "layout's, else 4e-9)");
  c->add_option("--line-frequency", o->clean.line_frequency, "Hz, for the nuisance model (default 50)");
  c->add_option("--slice", o->clean.slice, "s: longer emissions (continuous head tracking) are fitted in slices "
                "at least this long, each drive's amplitude a polynomial over the slice")->capture_default_str();
  c->add_option("--jobs", o->clean.demod.jobs, "threads over windows and sensors (default: OPMLOC_JOBS, else 2)")
      ->check(CLI::Range(1, 256));
  return {c, [o] {
            std::vector<std::string> inputs{o->input, o->layout, o->schedule};
            if (o->input.size() > 8 && ends_with(o->input, "_meg.bin")) {
              const std::string root = o->input.substr(0, o->input.size() - 8);
              inputs.insert(inputs.end(), {root + "_channels.tsv", root + "_meg.json"});
            }
            if (!ends_with(o->output, ".fif"))
              throw InputError("--output: the cleaned recording is a FIF file: expected a name ending in .fif (e.g. "
                               "sub-01_clean_raw.fif), got \"" + o->output + "\"");
            check_output(o->output, inputs);
            const auto ends = [&](const char* s) { return ends_with(o->input, s); };
            const bool fil = ends("_meg.bin");
            if (!ends(".fif") && !fil)
              throw InputError(o->input + ": expected a .fif raw file or a FIL/BIDS recording's _meg.bin");
            const RawInputOptions ri = o->ri;
            CleanOptions opt = o->clean;
            opt.progress = [](double f) { progress("clean", f); };
            std::vector<std::string> warnings;
            const CleanReport r = (fil ? clean_fil_file : clean_fif_file)(o->input, o->layout, o->schedule, ri, opt,
                                                                          o->output, &warnings);
            for (const auto& w : warnings) warn("warning: %s\n", w.c_str());
            info("cleaned %ld channel fits in %d windows (%ld skipped), %.3g T rms removed, %ld of %ld drive "
                 "amplitudes above 5 sigma; %zu annotations; response: %s; %.2f s -> %s\n",
                 r.channel_fits, r.windows, r.channel_fits_skipped, r.removed_rms, r.significant_fits, r.drive_fits,
                 r.annotations.size(), r.response.c_str(), r.seconds, o->output.c_str());
            for (const auto& w : r.warnings) warn("warning: %s\n", w.c_str());
            return 0;
          }};
}

}  // namespace opmloc::cli
