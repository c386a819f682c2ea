// `opmloc track`.
#include <numeric>

#include "acquisition/raw_input.h"
#include "cli/commands.h"
#include "io/file_util.h"
#include "math/stage_timer.h"
#include "tracking/tracker.h"

namespace opmloc::cli {

namespace {

// What a track file cannot say by itself: no sensor measured at all (only head coils
// emitted: the sensors stay at the layout's poses, and a head position is relative to
// them), or a sensor whose every update the gate rejected (its pose is the prior's).
void warn_unmeasured(const Layout& L, const TrackResult& R, bool head_pos) {
  if (R.updates.empty()) {
    warn("warning: no sensor was measured in any window (no fixed source, and no sensor emitted): every sensor "
         "stays at the layout's pose%s; tracking the sensors needs fixed sources (docs/tracking.md)\n",
         head_pos ? ", and the head positions are relative to those poses, not to where the sensors are" : "");
    return;
  }
  std::vector<int> seen(L.num_sensors(), 0), kept(L.num_sensors(), 0);
  for (const auto& u : R.updates) {
    ++seen[u.receiver.value];
    kept[u.receiver.value] += u.accepted;
  }
  const long rejected = static_cast<long>(R.updates.size()) - std::accumulate(kept.begin(), kept.end(), 0L);
  // The gate rejects ~1e-4 of a recording that matches its description (0.01-0.05 % on
  // nods, drifts and slips of 32 and 128 sensors).
  if (10 * rejected > static_cast<long>(R.updates.size()))
    warn("warning: %ld of %zu updates were rejected by the gate: the recording does not seem to match the layout "
         "and its schedule (sample rate, time 0, channel names, the sources' carriers?); those poses are the "
         "prior's\n",
         rejected, R.updates.size());
  for (int s = 0; s < L.num_sensors(); ++s)
    if (seen[s] > 0 && kept[s] == 0)
      warn("warning: %s: all %d of its updates were rejected by the gate (a dead, reversed or clipped axis?): its "
           "poses are the prior's; localize the acquisition to diagnose it\n",
           L.sensors()[s].id.c_str(), seen[s]);
}

}  // namespace

namespace {

struct TrackCli {
  std::string layout, recording, output, head_pos, schedule, evolution = "auto", init = "auto";
  RawInputOptions ri;
  double gate = 0.9999, qp = -1, qr = -1;
  bool q_given = false;  // --q-position or --q-rotation on the command line
  TrackerOptions t;
};

// The tracker's options from the flags, checked before anything is read.
TrackerOptions tracker_options(const TrackCli& o) {
  TrackerOptions t = o.t;
  t.evolution = evolution_from_string(o.evolution, "--evolution");
  t.init = track_init_from_string(o.init, "--init");
  // Given, whatever the value: one alone (the other's -1 default) or a negative one is refused.
  if (o.q_given) set_process_noise(&t, o.qp, o.qr, "--q-position/--q-rotation");
  if (!(o.gate > 0 && o.gate <= 1)) throw InputError("--gate: must be in (0, 1]");
  t.ekf.gate_probability = o.gate;
  if (t.hop > t.window)
    warn("warning: --hop %g s is longer than --window %g s: %.0f %% of the samples are never used\n", t.hop, t.window,
         100.0 * (1.0 - t.window / t.hop));
  t.progress = [](double f) { progress("track", f); };
  return t;
}

RecordingInfo read_track_input(const TrackCli& o, std::vector<double>* samples) {
  RawInputOptions ri = o.ri;
  ri.layout = o.layout;
  ri.schedule = o.schedule;
  std::vector<std::string> input_warnings;
  ri.warnings = &input_warnings;
  StageTimer timer("track: read recording");
  const RecordingInfo rec = read_any_recording(o.recording, ri, samples);
  for (const auto& w : input_warnings) warn("warning: %s\n", w.c_str());
  return rec;
}

}  // namespace

Command register_track(CLI::App& app) {
  auto o = std::make_shared<TrackCli>();
  auto* c = app.add_subcommand("track", "track moving sensors (and the head, with head coils) through a recording (extended Kalman filter)");
  c->add_option("--layout", o->layout, "layout (nominal poses: the prior; fixed sources anchor the frame)")->required();
  c->add_option("--recording", o->recording, "recording directory, a .fif raw file, or a FIL/BIDS _meg.bin (give the "
                "layout's channel names, --schedule and --trigger or --t0 with a vendor file)")->required();
  c->add_option("--schedule", o->schedule, "drive program (opmloc.schedule/1) of a .fif or .bin recording: the coils "
                "that emitted, on which carriers, when");
  add_vendor_input_options(c, &o->ri, "T: samples at or beyond it are left out (default: the layout's, else 4e-9)");
  c->add_option("--output", o->output, "track file to write (TSV)")->required();
  c->add_option("--head-pos", o->head_pos, "with head coils: the head's motion in MNE's .pos format, in the frame of the "
                "sensor poses of the track (the layout's: the fixed sources' when external coils emit; docs/head_coils.md)");
  c->add_option("--window", o->t.window, "s, sliding demodulation window")->capture_default_str();
  c->add_option("--hop", o->t.hop, "s between windows")->capture_default_str();
  c->add_option("--evolution", o->evolution, "cv (constant velocity), identity (the patent's random walk) or auto "
                "(cv with fixed sources, identity for a self-localizing network)")->capture_default_str();
  c->add_option("--gate", o->gate, "chi-square gate probability of the innovation (1: no gate)")->capture_default_str();
  c->add_option("--init", o->init, "nominal, batch (joint solve of the first window) or auto")->capture_default_str();
  c->add_flag("--smooth", o->t.smooth, "Rauch-Tung-Striebel smoother (offline)");
  c->add_flag("--single-model", [o](std::int64_t) { o->t.multiple_model = false; },
              "follow each sensor with the moving model alone (default with fixed sources: a moving, a steady and a still model, mixed)");
  auto* qp = c->add_option("--q-position", o->qp, "process noise of position: m^2/s^3 (cv) or m^2/s (identity); "
                           "with --q-rotation (both or neither)");
  c->add_option("--jobs", o->t.demod.jobs, "threads over windows and sensor filters (default: OPMLOC_JOBS, else 2)")
      ->check(CLI::Range(1, 256));
  auto* qr = c->add_option("--q-rotation", o->qr, "process noise of rotation: rad^2/s^3 (cv) or rad^2/s (identity); "
                           "with --q-position");
  return {c, [o, qp, qr] {
            check_output_file(o->output, {o->layout, o->recording, o->schedule});
            if (!o->head_pos.empty() && same_path(o->head_pos, o->output))
              throw InputError("--head-pos: the same file as --output; give each output its own name");
            if (!o->head_pos.empty())
              check_output_file(o->head_pos, {o->layout, o->recording, o->schedule}, "--head-pos");
            o->q_given = qp->count() > 0 || qr->count() > 0;
            const TrackerOptions t = tracker_options(*o);
            const Layout L = read_layout_within_limits(o->layout);
            std::vector<double> samples;
            const RecordingInfo rec = read_track_input(*o, &samples);
            const TrackResult R = track_recording(L, rec, samples, t);
            {
              StageTimer timer("track: write");
              write_track(o->output, L, R);
            }
            if (!o->head_pos.empty()) write_head_pos(o->head_pos, R.head);
            int rejected = 0;
            for (const auto& u : R.updates) rejected += !u.accepted;
            info("tracked %d sensors (%s filters) over %d windows, %zu updates (%d rejected by the gate), "
                 "%.2f s (demodulation %.2f s) for %.1f s of recording (%.0fx real time) -> %s\n",
                 L.num_sensors(), R.mode.c_str(), R.windows, R.updates.size(), rejected, R.seconds, R.demod_seconds,
                 R.duration, R.duration / std::max(R.seconds, 1e-9), o->output.c_str());
            warn_unmeasured(L, R, !o->head_pos.empty());
            return 0;
          }};
}

}  // namespace opmloc::cli
