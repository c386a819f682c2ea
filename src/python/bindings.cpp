// opmloc._core — pybind11 bindings: thin, JSON documents in and out, samples as numpy
// arrays; the Python package (python/opmloc/__init__.py) turns them into tidy arrays.
// Bad input raises opmloc.InputError, a subclass of ValueError.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "acquisition/coupling_simulator.h"
#include "acquisition/demodulator.h"
#include "acquisition/recording_simulator.h"
#include "estimation/crb.h"
#include "network/localize.h"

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
                      const std::string& method, const std::string& reference, const std::string& calibrate) {
  const Layout L = layout_of(layout);
  const CouplingSet C = parse_couplings(parse(couplings_json, "couplings"), "couplings", L);
  LocalizeOptions o;
  o.method = method;
  o.reference = reference;
  o.calibration = calibration_level(calibrate, "calibrate");
  return poses_to_json(localize(L, C, o)).dump();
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
                    double noise_density, double sample_rate, double zone) {
  RecordingSimOptions o;
  o.protocol = protocol;
  o.ambient = ambient;
  o.duration_per_source = duration_per_source;
  o.seed = seed;
  o.noise_density = noise_density;
  o.sample_rate = sample_rate;
  o.zone_radius = zone;
  SimulatedRecording r;
  {
    py::gil_scoped_release release;
    r = simulate_recording(layout_of(layout), o);
  }
  const long C = static_cast<long>(r.info.channels.size());
  py::array_t<double> a({r.info.samples, C});
  std::copy(r.samples.begin(), r.samples.end(), a.mutable_data());
  return py::make_tuple(a, recording_to_json(r.info).dump());
}

std::string demodulate_(py::array_t<double, py::array::c_style | py::array::forcecast> samples,
                        const std::string& info_json) {
  const RecordingInfo info = recording_from_json(parse(info_json, "info"), "info");
  if (samples.ndim() != 2 || samples.shape(0) != info.samples ||
      samples.shape(1) != static_cast<long>(info.channels.size()))
    throw InputError("samples: expected shape (" + std::to_string(info.samples) + ", " +
                     std::to_string(info.channels.size()) + ")");
  std::vector<double> y(samples.data(), samples.data() + samples.size());
  return couplings_to_json(demodulate(info, y)).dump();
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
}
