// opmloc/io/couplings_io.h — the `opmloc.couplings/1` file: measured n x m couplings of
// source -> receiver pairs, with optional per-entry sigma or full covariance (T, T^2),
// the optional quadrature component and what the demodulator learnt about each receiver.
#pragma once

#include <string>
#include <vector>

#include "io/coupling_set.h"
#include "io/json_util.h"

namespace opmloc {

/// The couplings file's "receivers" object and back; unknown keys of an entry are kept
/// (ReceiverEstimate::extra). Throws InputError "what.<id>.key: reason".
std::map<std::string, ReceiverEstimate> receivers_from_json(const Json& j, const std::string& what);
Json receivers_to_json(const std::map<std::string, ReceiverEstimate>& receivers);
/// The diagnostics as the couplings and poses files hold them (diagnostic_to_json each).
Json diagnostics_to_json(const std::vector<Diagnostic>& diagnostics);

/// Parses and validates against the layout: known ids, receiver a sensor, source !=
/// receiver, matrix shapes n x m of the models, finite values, sigma > 0, covariance
/// symmetric positive definite. Errors: InputError "file: measurements[i].key: reason".
CouplingSet parse_couplings(const Json& j, const std::string& file, const Layout& layout);
CouplingSet read_couplings(const std::string& path, const Layout& layout);

Json couplings_to_json(const CouplingSet& set);
void write_couplings(const std::string& path, const CouplingSet& set);

}  // namespace opmloc
