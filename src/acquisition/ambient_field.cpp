// opmloc/acquisition/ambient_field.cpp — the ambient presets (recording_simulator.h).
#include "acquisition/ambient_field.h"

#include "io/file_util.h"

namespace opmloc {

AmbientModel ambient_preset(const std::string& name) {
  AmbientModel a;
  if (name == "unshielded") {
    a.static_offset = 0.3e-9;  // what the sensors' field nulling leaves
    a.drift = 1.5e-9;
    a.drift_gradient = 5e-9;   // T/m
    a.line = 150e-12;
    a.line_gradient = 1e-9;    // T/m
  } else if (name == "shielded") {
    a.static_offset = 0.05e-9;
    a.drift = 15e-12;
    a.drift_gradient = 50e-12;
    a.line = 1.5e-12;
    a.line_gradient = 10e-12;
  } else if (name != "none") {
    throw InputError("ambient: expected shielded, unshielded or none, got \"" + name + "\"");
  }
  return a;
}

}  // namespace opmloc
