// `opmloc simulate`, `opmloc demodulate` and `opmloc schedule`: recordings in, couplings out.
#include <optional>
#include <set>
#include <sstream>

#include "acquisition/demodulator.h"
#include "acquisition/motion.h"
#include "acquisition/raw_input.h"
#include "acquisition/recording_simulator.h"
#include "acquisition/schedule.h"
#include "cli/commands.h"
#include "io/couplings_check.h"
#include "io/file_util.h"
#include "math/stage_timer.h"

namespace opmloc::cli {

namespace {

void add_protocol_options(CLI::App* c, RecordingSimOptions* s, std::string* protocol, std::string* ambient,
                          std::string* band, const char* ambient_help) {
  c->add_option("--band", *band, "LO,HI Hz: keep every carrier outside this band (the brain band stays free of drives, "
                "e.g. for continuous head tracking during a recording)");
  c->add_option("--protocol", *protocol, "tdm (one coil per slot + off slot), fdm (carriers), cdm (amplitude codes)")->capture_default_str();
  c->add_option("--ambient", *ambient, ambient_help)->capture_default_str();
  c->add_option("--duration-per-source", s->duration_per_source, "s of emission per source")->capture_default_str();
  c->add_option("--zone", s->zone_radius, "m, emission zone: receivers demodulated for each source")->capture_default_str();
  c->add_option("--sample-rate", s->sample_rate, "Hz")->capture_default_str();
  c->add_option("--carrier", s->carrier, "Hz, one carrier for every tdm slot / cdm source (default: the spread plan, see docs/acquisition.md)");
  c->add_option("--fdm-frequencies", s->fdm_frequencies, "Hz, one carrier per coil for every source (default: two spread sets, alternating)")->delimiter(',');
}

std::vector<std::string> split_commas(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  for (std::string id; std::getline(ss, id, ',');) out.push_back(id);
  return out;
}


/// The protocol flags shared by `simulate` and `schedule`, folded into the options.
RecordingSimOptions protocol_of(RecordingSimOptions s, const std::string& protocol, const std::string& ambient,
                                const std::string& order, const std::string& band) {
  s.protocol = protocol_from_string(protocol, "--protocol");
  s.ambient = ambient;
  if (!order.empty()) s.source_order = split_commas(order);
  parse_range(band, "--band", &s.band_lo, &s.band_hi);
  return s;
}

// A drive program to play, its carriers checked against the sample rate before anything
// is rendered or written.
ScheduleFile read_program(const std::string& path, const Layout& L, double sample_rate) {
  ScheduleFile program = read_schedule(path, L);
  check_carriers(program, sample_rate, path);
  return program;
}

// The recording directory of a simulation (and the motion's truth), and its summary line.
void write_simulation(const std::string& out, const Layout& L, const SimulatedRecording& R, const MotionSpec* motion) {
  write_recording(out, R.info, R.samples);
  write_schedule_checked(out + "/schedule.json", schedule_of(R.info), L);
  if (motion) {
    FaultSpec moves;  // a sensor moved by --faults move: moves in the truth too
    moves.moves = R.moves;
    write_truth_track(
        out + "/truth_track.tsv",
        [&](double t) { return moves.empty() ? moved_layout(L, *motion, t) : apply_faults(moved_layout(L, *motion, t), moves, t, R.move_seed); },
        R.acquisition_time, 0.01);
    const auto head = truth_head_positions(L, *motion, R.acquisition_time, 0.01);
    if (!head.empty()) write_head_pos(out + "/truth_head.pos", head);
  }
  std::set<std::string> sources;
  for (const Span& sp : R.info.schedule) sources.insert(sp.source);
  info("%s: %zu spans of %zu sources, %zu channels, %ld samples at %.0f Hz; total acquisition time %.2f s -> %s\n",
       R.info.protocol.c_str(), R.info.schedule.size(), sources.size(), R.info.channels.size(), R.info.samples,
       R.info.sample_rate, R.acquisition_time, out.c_str());
}

}  // namespace

// What a program or continuous emission fixes itself: refused beside them rather than
// silently ignored.
constexpr const char* kProtocolFlags[] = {"--band", "--protocol", "--duration-per-source", "--zone", "--carrier",
                                          "--fdm-frequencies", "--source-order"};

Command register_simulate(CLI::App& app) {
  struct Opt {
    std::string layout, output, protocol = "fdm", ambient = "unshielded", order, motion, bandwidth, band, schedule;
    double delay_ms = 0;
    bool without_drives = false;
    std::vector<std::string> faults;
    RecordingSimOptions sim;
  };
  auto o = std::make_shared<Opt>();
  auto* c = app.add_subcommand("simulate", "simulate a recording (time series) of the emission protocol on a layout taken as truth");
  c->add_option("--layout", o->layout, "true layout (opmloc.layout/1)")->required();
  c->add_option("--output", o->output, "recording directory to write (samples.npy, recording.json, schedule.json)")->required();
  add_protocol_options(c, &o->sim, &o->protocol, &o->ambient, &o->band,
                       "unshielded, shielded or none: the ambient field rendered (drift, gradients, line and "
                       "harmonics), the same for every protocol");
  auto* schedule = c->add_option("--schedule", o->schedule,
                                 "play this drive program (opmloc.schedule/1, e.g. from `opmloc plan`: sources may emit "
                                 "at once) instead of the protocol; time 0 is the first sample");
  c->add_option("--seed", o->sim.seed, "random seed")->check(CLI::NonNegativeNumber)->capture_default_str();
  c->add_option("--source-order", o->order, "comma-separated source ids (default: layout order)");
  for (const char* name : kProtocolFlags) c->get_option(name)->excludes(schedule);
  c->add_option("--noise-density", o->sim.noise_density, "T/sqrt(Hz), white noise per axis")->capture_default_str();
  c->add_option("--corner-frequency", o->sim.corner_frequency, "Hz, 1/f noise corner (0: none)")->capture_default_str();
  c->add_option("--linear-range", o->sim.linear_range, "T, linear response range")->capture_default_str();
  c->add_option("--saturation", o->sim.saturation, "T, saturation")->capture_default_str();
  c->add_option("--bandwidth-hz", o->bandwidth, "LO,HI: a first-order low-pass per sensor, cut-off drawn in [LO, HI] Hz (default: flat)");
  c->add_option("--delay-ms", o->delay_ms, "ms, delay of the acquisition chain (default 0)");
  c->add_option("--faults", o->faults, "hardware faults to inject: swap:A,B polarity:A/k dead-axis:A/k dead-coil:A/k move:A/Dmm[@T|@emitted] flat-axis:A/k clip:A/k/LnT");
  c->add_option("--motion", o->motion, "move the sensors: nod, shake or drift (rigid head motion + small flex), or slip (the head "
                "inside a still helmet); writes DIR/truth_track.tsv (and DIR/truth_head.pos with nasion, lpa and rpa "
                "head coils). With fixed sources or head coils in the layout, they emit continuously");
  CLI::Option* duration = c->add_option("--duration", o->sim.duration, "s, total duration (default with --motion: 10)");
  c->add_option("--brain-field", o->sim.brain_field, "T: add a brain-like source (a dipole inside the helmet at 6 and "
                "11 Hz) of this field amplitude at 7 cm (default 0: none)");
  c->add_flag("--without-drives", o->without_drives, "render the same recording (same seed: noise, ambient, brain) "
              "without any drive: the reference to measure `opmloc clean` against");
  c->add_flag("--allow-short-spans", o->sim.allow_short_spans, "record spans too short for their carriers (refused "
              "by default; `demodulate` refuses them), as a recording made by another tool may hold them");
  return {c, [o, duration, c] {
            check_output(o->output, {o->layout, o->schedule});
            if (!o->motion.empty() && duration->count() > 0 && !(o->sim.duration > 0))
              throw InputError("--duration: with --motion, expected a positive duration in s, got " +
                               format_number(o->sim.duration, "%g"));
            const Layout L = read_layout_within_limits(o->layout);
            RecordingSimOptions s = protocol_of(o->sim, o->protocol, o->ambient, o->order, o->band);
            if (!o->schedule.empty()) {
              if (!o->motion.empty()) throw InputError("--schedule: not with --motion (a program is played once)");
              s.program = read_program(o->schedule, L, s.sample_rate);
            }
            if (!(o->delay_ms >= 0 && o->delay_ms <= 1000))
              throw InputError("--delay-ms: expected a delay in [0, 1000] ms, got " + format_number(o->delay_ms, "%g"));
            s.delay = o->delay_ms * 1e-3;
            s.render_drives = !o->without_drives;
            parse_range(o->bandwidth, "--bandwidth-hz", &s.bandwidth_lo, &s.bandwidth_hi, true);
            s.faults = parse_faults(o->faults, L);
            s.progress = [](double f) { progress("simulate", f); };
            MotionSpec motion;
            if (!o->motion.empty()) {
              motion.kind = motion_kind_from_string(o->motion);
              motion.seed = s.seed;
              validate_motion(motion);
              if (duration->count() == 0) s.duration = 10.0;
              s.layout_at = [&](double t) { return moved_layout(L, motion, t); };
              s.continuous_fixed_sources = L.num_sources() > 0 || L.num_head_coils() > 0;
              if (s.continuous_fixed_sources)  // they emit continuously, each on its own carriers
                for (const char* name : kProtocolFlags)
                  if (std::string(name) != "--band" && c->get_option(name)->count() > 0)  // the band is kept clear
                    throw InputError(std::string(name) + ": with --motion, the layout's fixed sources and head coils "
                                     "emit continuously on their own carriers (docs/tracking.md), so there is no "
                                     "protocol to set; it applies to a network of sensors emitting in turn");
            }
            write_simulation(o->output, L, simulate_recording(L, s), o->motion.empty() ? nullptr : &motion);
            return 0;
          }};
}

Command register_demodulate(CLI::App& app) {
  struct Opt {
    std::string input, output, layout, schedule;
    RawInputOptions ri;
    DemodOptions demod;
  };
  auto o = std::make_shared<Opt>();
  auto* c = app.add_subcommand("demodulate",
      "recording -> couplings (opmloc.couplings/1): phase and quadrature of every drive, the receivers' response "
      "(bandwidth, delay) estimated and corrected, sigma from the residuals");
  c->add_option("recording", o->input, "recording directory, a .fif raw file, or a FIL/BIDS _meg.bin")->required();
  c->add_option("--output", o->output, "couplings file to write, and FILE.bin beside it: its binary companion, "
                "which localize reads ~10x faster (OPMLOC_NO_COUPLINGS_BIN=1: not written)")->required();
  c->add_option("--layout", o->layout, "layout with each sensor's channel names (needed for .fif and .bin)");
  c->add_option("--schedule", o->schedule, "drive program (opmloc.schedule/1; needed for .fif and .bin)");
  add_vendor_input_options(c, &o->ri, "T: samples at or beyond it are left out (default: the layout's, else 4e-9)");
  c->add_option("--poly-degree", o->demod.poly_degree, "drift polynomial degree per span")->capture_default_str();
  c->add_option("--harmonics", o->demod.harmonics, "line-frequency harmonics rejected")->capture_default_str();
  c->add_option("--line-frequency", o->demod.line_frequency, "Hz (default: from the recording, else 50)");
  c->add_option("--settle-ms", o->demod.settle_ms, "ms left out after every switch of the drives (default: from the estimated response)");
  c->add_flag("--no-response", o->demod.no_response, "do not estimate or correct the receivers' response (in-phase only)");
  c->add_flag("--allow-short-spans", o->demod.allow_short_spans,
              "demodulate drives holding less than one carrier cycle once settled (refused by default: their couplings "
              "carry mm errors their sigmas do not show), with a warning");
  c->add_option("--jobs", o->demod.jobs, "threads over spans and pairs (default: OPMLOC_JOBS, else 2)")->check(CLI::Range(1, 256));
  return {c, [o] {
            check_output_file(o->output, {o->input, o->layout, o->schedule});
            RawInputOptions ri = o->ri;
            ri.layout = o->layout;
            ri.schedule = o->schedule;
            std::vector<std::string> input_warnings;
            ri.warnings = &input_warnings;
            std::vector<double> samples;
            const RecordingInfo rec = [&] {
              StageTimer t("demodulate: read input");
              return read_any_recording(o->input, ri, &samples);
            }();
            for (const auto& w : input_warnings) warn("warning: %s\n", w.c_str());
            DemodReport rep;
            DemodOptions d = o->demod;
            d.progress = [](double f) { progress("demodulate", f); };
            std::optional<Layout> L;
            if (!o->layout.empty()) L = read_layout_within_limits(o->layout);
            CouplingSet set = [&] {
              StageTimer t("demodulate: demodulate()");
              return demodulate(rec, samples, d, &rep, L ? &*L : nullptr);
            }();
            const int left_out = conform_couplings(&set, rec, L ? &*L : nullptr, &rep.warnings);
            if (set.measurements.empty())
              throw InputError(o->input + ": no pair could be demodulated (" + std::to_string(rep.pairs_dropped + left_out) +
                               " dropped: too few valid samples or values no magnetometer's; check the line frequency, "
                               "the sample rate, time 0 and the samples)");
            rep.pairs = static_cast<int>(set.measurements.size());
            {
              StageTimer t("demodulate: write couplings");
              write_couplings(o->output, set, L ? &*L : nullptr);
            }
            info("demodulated %d pairs (%d dropped: too few valid samples), %ld samples excluded; response: %s; "
                 "carrier variance inflation %.2f; %.3f s -> %s\n", rep.pairs, rep.pairs_dropped, rep.samples_excluded,
                 rep.response.c_str(), rep.carrier_inflation, rep.seconds, o->output.c_str());
            for (const auto& w : rep.warnings) warn("warning: %s\n", w.c_str());
            return 0;
          }};
}

Command register_schedule(CLI::App& app) {
  struct Opt {
    std::string layout, output, waveforms, protocol = "fdm", ambient = "none", order, band;
    double waveform_rate = 10000;
    RecordingSimOptions sim;
  };
  auto o = std::make_shared<Opt>();
  auto* c = app.add_subcommand("schedule", "write the drive program of an acquisition (opmloc.schedule/1) and, "
                                           "optionally, every coil's drive as samples for a DAQ");
  c->add_option("--layout", o->layout, "layout (opmloc.layout/1)")->required();
  c->add_option("--output", o->output, "schedule file to write")->required();
  add_protocol_options(c, &o->sim, &o->protocol, &o->ambient, &o->band,
                       "unshielded, shielded or none: checked, and the same drive program for every value and "
                       "protocol (the demodulator fits each span's line harmonics and drift, tdm keeps its off slot; "
                       "`plan --ambient` keeps a guard at the line harmonics)");
  c->add_option("--source-order", o->order, "comma-separated source ids (default: layout order)");
  c->add_option("--waveforms", o->waveforms, "directory: each coil's drive current (A) as a .npy column, and waveforms.json");
  c->add_option("--waveform-rate", o->waveform_rate, "Hz, sample rate of the waveforms")->capture_default_str();
  return {c, [o] {
            check_output(o->output, {o->layout});
            const Layout L = read_layout_within_limits(o->layout);
            const RecordingSimOptions s = protocol_of(o->sim, o->protocol, o->ambient, o->order, o->band);
            const ScheduleFile sch = schedule_of(plan_acquisition(L, s));
            write_schedule_checked(o->output, sch, L);
            if (!o->waveforms.empty()) write_waveforms(o->waveforms, sch, o->waveform_rate);
            info("wrote %zu spans (%.2f s) to %s\n", sch.timed.size(), sch.timed.empty() ? 0.0 : sch.timed.back().t_stop,
                 o->output.c_str());
            return 0;
          }};
}

void add_vendor_input_options(CLI::App* c, RawInputOptions* ri, const std::string& linear_range_help) {
  auto* trigger = c->add_option("--trigger", ri->trigger, "channel whose first rising edge is time 0 of the schedule");
  c->add_option("--t0", ri->t0, "s from the file's first sample to time 0 of the schedule (instead of --trigger)")
      ->excludes(trigger);
  c->add_option("--linear-range", ri->linear_range, linear_range_help);
}

void parse_range(const std::string& text, const char* flag, double* lo, double* hi, bool equal_ok) {
  if (text.empty()) return;
  const size_t comma = text.find(',');
  try {
    if (comma == std::string::npos) throw std::invalid_argument(text);
    size_t used = 0;
    *lo = std::stod(text.substr(0, comma), &used);
    if (used != comma) throw std::invalid_argument(text);
    const std::string rest = text.substr(comma + 1);
    *hi = std::stod(rest, &used);
    if (used != rest.size()) throw std::invalid_argument(text);
  } catch (const std::exception&) {
    throw InputError(std::string(flag) + ": expected LO,HI in Hz, got \"" + text + "\"");
  }
  if (!(*lo >= 0) || !(equal_ok ? *hi >= *lo : *hi > *lo))
    throw InputError(std::string(flag) + (equal_ok ? ": expected 0 <= LO <= HI" : ": expected 0 <= LO < HI"));
}

}  // namespace opmloc::cli
