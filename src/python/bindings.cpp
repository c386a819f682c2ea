// opmloc._core — pybind11 bindings: thin, JSON documents in and out, samples as numpy
// arrays; the Python package (python/opmloc/__init__.py) turns them into tidy arrays.
// Bad input raises opmloc.InputError, a subclass of ValueError.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "acquisition/recording_json.h"
#include "acquisition/clean.h"
#include "io/layout_json.h"
#include "acquisition/coupling_simulator.h"
#include "acquisition/demodulator.h"
#include "acquisition/motion.h"
#include "acquisition/raw_input.h"
#include "acquisition/recording_simulator.h"
#include "acquisition/schedule.h"
#include "planning/plan.h"
#include "estimation/crb.h"
#include "io/exports.h"
#include "io/fif_reader.h"
#include "io/fil_reader.h"
#include "io/helmet_presets.h"
#include "network/localize.h"
#include "opmloc_version.h"
#include "tracking/tracker.h"

namespace py = pybind11;
using namespace opmloc;

namespace {

Json parse(const std::string& text, const std::string& what) {
  try {
    return Json::parse(text);
  } catch (const Json::parse_error& e) {
    throw InputError(what + ": not valid JSON");
  }
}
Layout layout_of(const std::string& text) { return parse_layout(parse(text, "layout"), "layout"); }
FieldModel model_of(const std::string& m) {
  if (m == "exact") return FieldModel::kExact;
  if (m == "dipole") return FieldModel::kDipole;
  throw InputError("model: expected exact or dipole, got \"" + m + "\"");
}

// A Python callable (or None) as a library progress callback: called with the GIL held
// (the work itself runs with it released). The callable outlives the call it serves.
std::function<void(double)> progress_of(const py::object& cb) {
  if (cb.is_none()) return {};
  PyObject* p = cb.ptr();
  return [p](double f) {
    py::gil_scoped_acquire gil;
    py::handle callable(p);
    callable(f);
  };
}

std::string couplings(const std::string& layout, const std::string& model, double max_distance,
                      double noise_density, double window, std::uint64_t seed) {
  CouplingSimOptions o;
  o.model = model_of(model);
  o.max_distance = max_distance;
  o.noise_density = noise_density;
  o.window = window;
  o.seed = seed;
  return couplings_to_json(simulate_couplings(layout_of(layout), o)).dump();
}

std::string localize_(const std::string& layout, const std::string& couplings_json,
                      const std::string& method, const std::string& reference, const std::string& calibrate,
                      const std::string& loss, const py::object& progress) {
  const Layout L = layout_of(layout);
  const CouplingSet C = parse_couplings(parse(couplings_json, "couplings"), "couplings", L);
  LocalizeOptions o;
  o.method = localize_method(method, "method");
  o.reference = reference;
  o.calibration = calibration_level(calibrate, "calibrate");
  o.loss = loss_from_string(loss);
  const auto f = progress_of(progress);
  if (f) o.progress = [f](const std::string&, double x) { f(x); };
  PosesFile P;
  {
    py::gil_scoped_release release;
    P = localize(L, C, o);
  }
  return poses_to_json(P).dump();
}

std::string crb_(const std::string& layout, double rho, double window, double max_distance, const std::string& calibrate) {
  const Layout L = layout_of(layout);
  CrbOptions o;
  o.noise_density = rho;
  o.window = window;
  o.max_distance = max_distance;
  o.calibration = calibration_level(calibrate, "calibrate");
  const CrbResult r = layout_crb(L, o);
  PosesFile P;
  P.frame = L.frame;
  P.method = "crb";
  P.sensors = r.sensors;
  P.head_coils = r.head_coils;
  return poses_to_json(P).dump();
}

py::tuple simulate_(const std::string& layout, const std::string& protocol,
                    const std::string& ambient, double duration_per_source, std::uint64_t seed,
                    double noise_density, double sample_rate, double zone, const std::string& motion,
                    double duration, const py::object& progress, bool allow_short_spans) {
  RecordingSimOptions o;
  o.allow_short_spans = allow_short_spans;
  o.protocol = protocol_from_string(protocol);
  o.ambient = ambient;
  o.duration_per_source = duration_per_source;
  o.seed = seed;
  o.noise_density = noise_density;
  o.sample_rate = sample_rate;
  o.zone_radius = zone;
  o.progress = progress_of(progress);
  const Layout L = layout_of(layout);
  MotionSpec m;
  if (!motion.empty()) {  // as `opmloc simulate --motion`
    m.kind = motion_kind_from_string(motion);
    m.seed = seed;
    validate_motion(m);
    o.duration = duration > 0 ? duration : 10.0;
    o.layout_at = [&L, &m](double t) { return moved_layout(L, m, t); };
    o.continuous_fixed_sources = L.num_sources() > 0 || L.num_head_coils() > 0;
  } else if (duration > 0) {
    o.duration = duration;  // as `opmloc simulate --duration`: the rotation repeated or cut
  }
  SimulatedRecording r;
  {
    py::gil_scoped_release release;
    r = simulate_recording(L, o);
  }
  const long C = static_cast<long>(r.info.channels.size());
  py::array_t<double> a({r.info.samples, C});
  std::copy(r.samples.begin(), r.samples.end(), a.mutable_data());
  return py::make_tuple(a, recording_to_json(r.info).dump());
}

// (couplings document, the demodulator's warnings).
py::tuple demodulate_(py::array_t<double, py::array::c_style | py::array::forcecast> samples,
                      const std::string& info_json, const py::object& progress, bool allow_short_spans) {
  const RecordingInfo info = recording_from_json(parse(info_json, "info"), "info");
  if (samples.ndim() != 2 || samples.shape(0) != info.samples ||
      samples.shape(1) != static_cast<long>(info.channels.size()))
    throw InputError("samples: expected shape (" + std::to_string(info.samples) + ", " +
                     std::to_string(info.channels.size()) + ")");
  std::vector<double> y(samples.data(), samples.data() + samples.size());
  DemodOptions d;
  d.progress = progress_of(progress);
  d.allow_short_spans = allow_short_spans;
  CouplingSet C;
  DemodReport rep;
  {
    py::gil_scoped_release release;
    C = demodulate(info, y, d, &rep);
  }
  return py::make_tuple(couplings_to_json(C).dump(), rep.warnings);
}

py::array_t<double> samples_array(const std::vector<double>& d, long rows, long cols) {
  py::array_t<double> a({rows, cols});
  std::copy(d.begin(), d.end(), a.mutable_data());
  return a;
}

py::tuple read_fif_(const std::string& path) {
  FifRaw r;
  {
    py::gil_scoped_release release;
    r = read_fif_raw(path);
  }
  Json meta{{"sample_rate", r.sample_rate}, {"format", r.format}, {"first_sample", r.first_sample}};
  meta["names"] = Json::array();
  for (const auto& c : r.channels) meta["names"].push_back(c.name);
  meta["skips"] = Json::array();
  for (const auto& [a, b] : r.skips) meta["skips"].push_back({a, b});
  return py::make_tuple(samples_array(r.data, r.samples, static_cast<long>(r.channels.size())), meta.dump());
}

py::tuple read_fil_(const std::string& bin) {
  const FilRaw r = read_fil_raw(bin);
  const Json meta{{"sample_rate", r.sample_rate}, {"names", r.names}, {"types", r.types}, {"status", r.status}};
  return py::make_tuple(samples_array(r.data, r.samples, static_cast<long>(r.names.size())), meta.dump());
}

// Any vendor's samples with their channel names, layout, schedule and time 0, as the
// vendor readers give them (demodulate_vendor_, clean_vendor_).
struct VendorInput {
  Layout L;
  ScheduleFile S;
  std::vector<double> y;
  VendorSamples v;
  RawInputOptions o;
  VendorInput(const py::array_t<double, py::array::c_style | py::array::forcecast>& samples,
              const std::vector<std::string>& names, double sample_rate, const std::string& layout,
              const std::string& schedule, const std::string& trigger, double t0, double line_frequency) {
    if (samples.ndim() != 2 || samples.shape(1) != static_cast<long>(names.size()))
      throw InputError("samples: expected shape (samples, " + std::to_string(names.size()) + ")");
    L = layout_of(layout);
    S = parse_schedule(parse(schedule, "schedule"), "schedule", L);
    y.assign(samples.data(), samples.data() + samples.size());
    v.names = names;
    v.sample_rate = sample_rate;
    v.line_frequency = line_frequency;
    v.samples = samples.shape(0);
    v.data = &y;
    o.trigger = trigger;
    o.t0 = t0;
  }
  VendorInput(const VendorInput&) = delete;  // v.data points into y
  VendorInput& operator=(const VendorInput&) = delete;
};

// Any vendor's samples (e.g. an mne.io.Raw's get_data().T) with their channel names.
// (couplings document, the demodulator's warnings).
py::tuple demodulate_vendor_(py::array_t<double, py::array::c_style | py::array::forcecast> samples,
                             const std::vector<std::string>& names, double sample_rate, const std::string& layout,
                             const std::string& schedule, const std::string& trigger, double t0, double line_frequency,
                             bool allow_short_spans) {
  const VendorInput in(samples, names, sample_rate, layout, schedule, trigger, t0, line_frequency);
  std::vector<double> picked;
  const RecordingInfo info = vendor_recording(in.v, in.L, in.S, in.o, "raw", "schedule", &picked);
  DemodOptions d;
  d.allow_short_spans = allow_short_spans;
  DemodReport rep;
  const CouplingSet C = demodulate(info, picked, d, &rep, &in.L);
  return py::make_tuple(couplings_to_json(C).dump(), rep.warnings);
}

// A built-in helmet (as `opmloc layout`): (nominal document, true document).
py::tuple layout_(const std::string& preset, int external_sources, int head_coils, double head_guess,
                  double flex, double tilt, std::uint64_t seed, const std::string& miscal) {
  if (external_sources < 0 || external_sources > 5) throw InputError("external_sources: expected 0 to 5");
  if (!(flex >= 0 && flex <= 0.05)) throw InputError("flex: expected 0 to 0.05 m");
  if (!(tilt >= 0 && tilt <= kPi / 2)) throw InputError("tilt: expected 0 to pi/2 rad");
  if (!(head_guess >= 0 && head_guess <= 0.05)) throw InputError("head_guess: expected 0 to 0.05 m");
  Layout nominal = helmet_preset(preset);
  add_external_sources(&nominal, external_sources);
  Layout truth = perturb_layout(nominal, flex, tilt, seed);
  if (!miscal.empty()) {
    const Tolerances t = parse_tolerances_spec(miscal, "miscalibrate");
    truth = miscalibrate(truth, t, seed);
    set_tolerances(&nominal, t);
    set_tolerances(&truth, t);
  }
  add_head_coils(&nominal, &truth, head_coils, head_guess, seed);
  return py::make_tuple(layout_to_json(nominal).dump(), layout_to_json(truth).dump());
}

// The shortest drive program meeting the targets (as `opmloc plan`); the schedule file
// written when `output` names one.
std::string plan_(const std::string& layout, double target_position, double target_axis, const std::string& calibrate,
                  double noise_density, const std::string& ambient, double band_lo, double band_hi, double max_duration,
                  const std::string& output) {
  const Layout L = layout_of(layout);
  PlanOptions o;
  o.target_position = target_position;
  o.target_axis = target_axis;
  o.calibration = calibration_level(calibrate, "calibrate");
  o.noise_density = noise_density;
  o.ambient = ambient;
  o.band_lo = band_lo;
  o.band_hi = band_hi;
  o.max_duration = max_duration;
  const PlanResult r = plan_drives(L, o);
  if (!output.empty()) write_schedule(output, r.schedule);
  return schedule_to_json(r.schedule).dump();
}

// The drive program of an acquisition (as `opmloc schedule`); waveforms written when
// `waveforms` names a directory, the schedule file when `output` names one.
std::string schedule_(const std::string& layout, const std::string& protocol, const std::string& ambient,
                      double duration_per_source, double zone, double sample_rate,
                      const std::vector<std::string>& source_order, const std::string& output,
                      const std::string& waveforms, double waveform_rate) {
  const Layout L = layout_of(layout);
  RecordingSimOptions o;
  o.protocol = protocol_from_string(protocol);
  o.ambient = ambient;
  o.duration_per_source = duration_per_source;
  o.zone_radius = zone;
  o.sample_rate = sample_rate;
  o.source_order = source_order;
  const ScheduleFile S = schedule_of(plan_acquisition(L, o));
  if (!output.empty()) write_schedule(output, S);
  if (!waveforms.empty()) write_waveforms(waveforms, S, waveform_rate);
  return schedule_to_json(S).dump();
}

// A poses document checked as `opmloc` reads one (InputError naming `name` and the key):
// what opmloc.mne reads before it touches an Info.
void check_poses_(const std::string& poses, const std::string& name) { parse_poses(parse(poses, name), name); }

// Poses to FIL/BIDS, FieldTrip or SPM files (as `opmloc export`): the paths written.
std::vector<std::string> export_(const std::string& poses, const std::string& layout, const std::string& format,
                                 const std::string& output) {
  const PosesFile P = parse_poses(parse(poses, "poses"), "poses");
  Layout L;
  if (!layout.empty()) L = layout_of(layout);
  ExportOptions eo;
  eo.format = export_format(format, "format");
  eo.output = output;
  return export_poses(P, layout.empty() ? nullptr : &L, eo).written;
}

// A TrackResult as arrays: one row per window (time), one column per sensor.
py::dict track_arrays(const Layout& L, const TrackResult& R) {
  std::vector<double> times;
  for (const auto& r : R.rows)
    if (times.empty() || r.time != times.back()) times.push_back(r.time);
  const long W = static_cast<long>(times.size()), N = L.num_sensors();
  py::array_t<double> pos({W, N, 3L}), axes({W, N, 3L, 3L}), cov({W, N, 6L, 6L}), nis({W, N});
  py::array_t<int> dof({W, N});
  std::fill_n(pos.mutable_data(), pos.size(), std::nan(""));
  std::fill_n(axes.mutable_data(), axes.size(), std::nan(""));
  std::fill_n(cov.mutable_data(), cov.size(), std::nan(""));
  std::fill_n(nis.mutable_data(), nis.size(), std::nan(""));
  std::fill_n(dof.mutable_data(), dof.size(), 0);
  std::vector<std::vector<std::string>> status(W, std::vector<std::string>(N, "missing"));
  long w = -1;
  for (size_t k = 0; k < R.rows.size(); ++k) {
    const TrackRowOut& r = R.rows[k];
    if (k == 0 || r.time != R.rows[k - 1].time) ++w;
    const long i = r.sensor.value, b = w * N + i;
    for (int a = 0; a < 3; ++a) pos.mutable_data()[b * 3 + a] = r.pose.position(a);
    for (int a = 0; a < 3; ++a)
      for (int c = 0; c < 3; ++c) axes.mutable_data()[b * 9 + a * 3 + c] = r.pose.R(c, a);  // axes[a] = column a
    for (int a = 0; a < 36; ++a) cov.mutable_data()[b * 36 + a] = r.covariance(a / 6, a % 6);
    nis.mutable_data()[b] = r.nis;
    dof.mutable_data()[b] = r.nis_dof;
    status[w][i] = to_string(r.status);
  }
  py::array_t<double> head({static_cast<long>(R.head.size()), 10L});
  for (size_t k = 0; k < R.head.size(); ++k) {  // MNE's head_pos rows (mne.chpi.read_head_pos)
    const HeadPositionRow& h = R.head[k];
    Eigen::Quaterniond q(h.device_to_head.R);
    q.normalize();
    if (q.w() < 0) q.coeffs() *= -1;
    const double v[] = {h.time, q.x(), q.y(), q.z(), h.device_to_head.t(0), h.device_to_head.t(1),
                        h.device_to_head.t(2), h.goodness, h.error, h.velocity};
    std::copy(v, v + 10, head.mutable_data() + k * 10);
  }
  std::vector<std::string> ids;
  for (const auto& e : L.sensors()) ids.push_back(e.id);
  py::dict d;
  d["time"] = py::array_t<double>(W, times.data());
  d["id"] = ids;
  d["position"] = pos;
  d["axes"] = axes;
  d["covariance"] = cov;
  d["status"] = status;
  d["nis"] = nis;
  d["nis_dof"] = dof;
  d["head_pos"] = head;
  d["mode"] = R.mode;
  d["seconds"] = R.seconds;
  d["duration"] = R.duration;
  return d;
}

// `opmloc track` on a recording directory (path) or on samples with their info.
// The tracker's options as the Python API names them (NaN q: the mode's default; both or
// neither, as on the CLI; jobs 0: OPMLOC_JOBS, else 2).
TrackerOptions tracker_options(const py::dict& o) {
  TrackerOptions t;
  t.window = o["window"].cast<double>();
  t.hop = o["hop"].cast<double>();
  t.evolution = evolution_from_string(o["evolution"].cast<std::string>(), "evolution");
  t.smooth = o["smooth"].cast<bool>();
  t.multiple_model = !o["single_model"].cast<bool>();
  t.init = track_init_from_string(o["init"].cast<std::string>(), "init");
  t.ekf.gate_probability = o["gate"].cast<double>();
  if (!(t.ekf.gate_probability > 0 && t.ekf.gate_probability <= 1)) throw InputError("gate: must be in (0, 1]");
  const double qp = o["q_position"].cast<double>(), qr = o["q_rotation"].cast<double>();
  if (!std::isnan(qp) || !std::isnan(qr)) set_process_noise(&t, qp, qr, "q_position/q_rotation");  // NaN: not given
  const int jobs = o["jobs"].cast<int>();
  if (jobs < 0 || jobs > 256) throw InputError("jobs: expected 1 to 256 threads");
  if (jobs > 0) t.demod.jobs = jobs;
  return t;
}

py::dict track_of(const Layout& L, const RecordingInfo& rec, const std::vector<double>& y, const py::dict& options,
                  const std::string& output, const std::string& head_pos, const py::object& progress) {
  validate_recording(rec, L, "recording");
  TrackerOptions t = tracker_options(options);
  t.progress = progress_of(progress);
  TrackResult R;
  {
    py::gil_scoped_release release;
    R = track_recording(L, rec, y, t);
  }
  if (!output.empty()) write_track(output, L, R);
  if (!head_pos.empty()) write_head_pos(head_pos, R.head, "head_pos");
  return track_arrays(L, R);
}

py::dict track_(const std::string& layout, const std::string& path,
                py::array_t<double, py::array::c_style | py::array::forcecast> samples, const std::string& info_json,
                const py::dict& options, const std::string& output, const std::string& head_pos,
                const py::object& progress) {
  const Layout L = layout_of(layout);
  std::vector<double> y;
  RecordingInfo rec;
  if (!path.empty()) {
    rec = read_any_recording(path, RawInputOptions{}, &y);
  } else {
    rec = recording_from_json(parse(info_json, "info"), "info");
    if (samples.ndim() != 2 || samples.shape(0) != rec.samples ||
        samples.shape(1) != static_cast<long>(rec.channels.size()))
      throw InputError("samples: expected shape (" + std::to_string(rec.samples) + ", " +
                       std::to_string(rec.channels.size()) + ")");
    y.assign(samples.data(), samples.data() + samples.size());
  }
  return track_of(L, rec, y, options, output, head_pos, progress);
}

// Any vendor's samples (an mne.io.Raw's) tracked: the layout's channels picked by name,
// the schedule placed at time 0 (trigger or t0), as `opmloc track` does with a FIF.
py::dict track_vendor_(py::array_t<double, py::array::c_style | py::array::forcecast> samples,
                       const std::vector<std::string>& names, double sample_rate, const std::string& layout,
                       const std::string& schedule, const std::string& trigger, double t0, double line_frequency,
                       const py::dict& options, const std::string& output, const std::string& head_pos,
                       const py::object& progress) {
  const VendorInput in(samples, names, sample_rate, layout, schedule, trigger, t0, line_frequency);
  std::vector<double> y;
  const RecordingInfo rec = vendor_recording(in.v, in.L, in.S, in.o, "raw", "schedule", &y);
  return track_of(in.L, rec, y, options, output, head_pos, progress);
}

// The drives out of any vendor's samples: (cleaned samples, same shape; JSON with the
// annotations, onsets in s from the first sample, and a report).
py::tuple clean_vendor_(py::array_t<double, py::array::c_style | py::array::forcecast> samples,
                        const std::vector<std::string>& names, double sample_rate, const std::string& layout,
                        const std::string& schedule, const std::string& trigger, double t0, double line_frequency) {
  const VendorInput in(samples, names, sample_rate, layout, schedule, trigger, t0, line_frequency);
  const VendorSamples& v = in.v;
  VendorClean r;
  {
    py::gil_scoped_release release;
    r = clean_vendor(v, in.L, in.S, in.o, CleanOptions{}, "raw", "schedule");
  }
  Json meta{{"annotations", Json::array()}, {"warnings", r.warnings}, {"response", r.report.response},
            {"windows", r.report.windows}, {"removed_rms", r.report.removed_rms}, {"seconds", r.report.seconds}};
  for (const auto& a : r.annotations)
    meta["annotations"].push_back(
        {{"onset", a.onset}, {"duration", a.duration}, {"description", a.description}, {"ch_names", a.channels}});
  return py::make_tuple(samples_array(r.samples, v.samples, static_cast<long>(names.size())), meta.dump());
}

}  // namespace

PYBIND11_MODULE(_core, m) {
  m.doc() = "opmloc C++ core (use the opmloc package, not this module)";
  static py::exception<InputError> input_error(m, "InputError", PyExc_ValueError);
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const InputError& e) {
      input_error(e.what());
    }
  });
  m.def("couplings", &couplings);
  m.def("localize", &localize_);
  m.def("crb", &crb_);
  m.def("simulate", &simulate_);
  m.def("demodulate", &demodulate_);
  m.def("read_fif", &read_fif_);
  m.def("read_fil", &read_fil_);
  m.def("demodulate_vendor", &demodulate_vendor_);
  m.def("layout", &layout_);
  m.def("schedule", &schedule_);
  m.def("plan", &plan_);
  m.def("export_poses", &export_);
  m.def("check_poses", &check_poses_);
  m.def("track", &track_);
  m.def("track_vendor", &track_vendor_);
  m.attr("version") = kVersion;
  m.attr("max_sample") = kMaxRecordedField;
  m.def("clean_vendor", &clean_vendor_);
}
