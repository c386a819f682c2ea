// opmloc/io/couplings_fast.h — the couplings file at the speed of the disk (issue 25).
//
// couplings_text: the opmloc.couplings/1 document written directly (shortest round-trip
// numbers by std::to_chars, the keys in the order nlohmann's objects keep), which parses
// to exactly what couplings_to_json(set).dump() parses to, ~30x faster and one line per
// measurement.
//
// The binary companion (docs/formats.md): beside C.json, C.npz (an uncompressed NumPy
// archive, `numpy.load("C.npz")`): the arrays of the couplings plus a `header` holding
// the JSON's size and content hash. Readers use it only when both match the JSON file
// beside it (a companion left over from an earlier run, or a JSON edited by hand, is
// ignored); the JSON stays the contract's form and what every other reader reads.
#pragma once

#include <optional>
#include <string>

#include "io/couplings_io.h"

namespace opmloc {

/// The document as text (what write_couplings writes). Throws InputError "what:
/// measurements[i].key: not finite" for a non-finite number (JSON has no NaN).
std::string couplings_text(const CouplingSet& set, const std::string& what);

/// The companion's path: C.json -> C.npz (any other name: name + ".npz").
std::string companion_path(const std::string& json_path);

}  // namespace opmloc
