// `opmloc report` and `opmloc export`.
#include <algorithm>

#include "cli/commands.h"
#include "io/exports.h"
#include "report/report.h"

namespace opmloc::cli {

Command register_report(CLI::App& app) {
  struct Opt {
    std::string layout, poses, truth, output;
  };
  auto o = std::make_shared<Opt>();
  auto* c = app.add_subcommand("report", "self-contained HTML report: diagnostics, 3D view, error histograms, per-sensor table");
  c->add_option("--layout", o->layout, "nominal layout")->required();
  c->add_option("--poses", o->poses, "poses file (opmloc.poses/1)")->required();
  c->add_option("--truth", o->truth, "true layout, to show errors");
  c->add_option("--output", o->output, "HTML file to write")->required();
  return {c, [o] {
            check_output(o->output, {o->layout, o->poses, o->truth});
            const Layout L = read_layout_within_limits(o->layout);
            const PosesFile P = read_poses(o->poses);
            Layout T;
            if (!o->truth.empty()) T = read_layout_within_limits(o->truth);
            ReportInput in;
            in.nominal = &L;
            in.poses = &P;
            in.truth = o->truth.empty() ? nullptr : &T;
            write_report(o->output, in);
            info("wrote %s\n", o->output.c_str());
            return 0;
          }};
}

Command register_export(CLI::App& app) {
  struct Opt {
    std::string poses, output, layout, frame = "device", format;
    ExportOptions ex;
  };
  auto o = std::make_shared<Opt>();
  auto* c = app.add_subcommand("export", "poses to FIL/BIDS (_positions.tsv beside the recording), FieldTrip (grad .mat) or SPM (positions .tsv)");
  c->add_option("--poses", o->poses, "poses file (opmloc.poses/1)")->required();
  c->add_option("--format", o->format, "fil, fieldtrip or spm (fil and spm tables in mm, as FIL's convention "
                                          "is; fieldtrip in m and T)")->required();
  c->add_option("--output", o->output, "file to write (fil: ROOT_positions.tsv, fieldtrip: NAME.mat, spm: NAME.tsv)")->required();
  c->add_option("--layout", o->layout, "layout giving each sensor's measuring axes and channel names (default: tri-axial x, y, z)");
  c->add_option("--frame", o->frame, "fieldtrip: device (coordsys 'dewar', default) or head (the Neuromag head frame, 'neuromag'; needs device_to_head)");
  c->add_flag("--update-channels", o->ex.update_channels,
              "fil: write opmloc's columns (status of sensors not ok, pos_std_mm, ori_std_deg, gain) into ROOT_channels.tsv, "
              "keeping every row and column it has (created when there is none)");
  return {c, [o] {
            check_output(o->output, {o->poses, o->layout});
            if (o->frame != "device" && o->frame != "head")
              throw InputError("--frame: expected device or head, got \"" + o->frame + "\"");
            o->ex.format = export_format(o->format, "--format");
            o->ex.output = o->output;
            o->ex.head_frame = o->frame == "head";
            const PosesFile P = read_poses(o->poses);
            Layout L;
            if (!o->layout.empty()) L = read_layout_within_limits(o->layout);
            const ExportResult r = [&] {
              try {
                return export_poses(P, o->layout.empty() ? nullptr : &L, o->ex);
              } catch (const InputError& e) {  // a value of the poses file: name it
                if (std::string(e.what()).rfind("sensors[", 0) == 0) throw InputError(o->poses + ": " + e.what());
                throw;
              }
            }();
            const bool gains = std::any_of(P.sensors.begin(), P.sensors.end(),
                                           [](const PoseEstimate& e) { return e.ok() && e.calibration; });
            if (gains && (o->ex.format == ExportFormat::kSpm || (o->ex.format == ExportFormat::kFil && !o->ex.update_channels)))
              info("note: the estimated gains are not in these files (the positions table has no column for them): "
                   "--update-channels (fil) writes them into _channels.tsv, the fieldtrip format into grad.tra\n");
            for (const auto& f : r.written) info("wrote %s\n", f.c_str());
            if (!r.kept_channels.empty())
              info("left %s as it was (the recording's; --update-channels writes opmloc's columns into it)\n",
                   r.kept_channels.c_str());
            if (!r.bad_channels.empty())
              info("%zu channel(s) of sensors not ok (first %s) exported at the pose they have and marked bad%s\n",
                   r.bad_channels.size(), r.bad_channels.front().c_str(),
                   o->ex.format == ExportFormat::kFil && !o->ex.update_channels ? " only with --update-channels" : "");
            return 0;
          }};
}

}  // namespace opmloc::cli
