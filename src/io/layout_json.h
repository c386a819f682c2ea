// opmloc/io/layout_json.h — the layout file (opmloc.layout/1, docs/INTERFACES.md) read
// into and written from the domain model of io/layout.h. The model itself knows no JSON.
#pragma once

#include <string>
#include <vector>

#include "io/json_util.h"
#include "io/layout.h"

namespace opmloc {

/// Parses and validates; every violation throws InputError "file: key: reason".
/// Rules: format "opmloc.layout/1"; vectors of 3 finite numbers; measure axes and coil
/// axes unit within 1e-6; `axes` orthonormal and right-handed within 1e-6; radius,
/// turns, current (> 0 magnitude), moment positive; coil type dipole|loop|helmholtz;
/// gains one positive number per measure axis; ids unique, non-empty, printable, without
/// tab or newline; tolerances non-negative; feedback open_loop|closed_loop (closed loop
/// needs finite coils on every axis); channels one unique name per measure axis; head
/// coils one coil each, label nasion|lpa|rpa.
/// `cell` (optional): points within 1 cm, one finite non-negative weight per point, sum
/// > 0 (normalized), or {"mne_coil_type": 8001|8002|8101|8201}. A `coil_type` alone keeps
/// a point cell. Keys opmloc does not know are a warning on stderr each ("warning: file:
/// key.path: unknown key, ignored"; the first 10, then a count), never an error.
Layout parse_layout(const Json& j, const std::string& file);
/// The key paths of `j` that the layout format does not know (e.g. "sensors[3].colour").
std::vector<std::string> unknown_layout_keys(const Json& j);
/// Prints unknown_layout_keys to stderr, naming the file.
void warn_unknown_layout_keys(const Json& j, const std::string& file);
Layout read_layout(const std::string& path);

Json layout_to_json(const Layout& layout);
void write_layout(const std::string& path, const Layout& layout);

}  // namespace opmloc
