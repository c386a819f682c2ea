// opmloc/io/couplings_fast.h — the couplings file at the speed of the disk (issue 25).
//
// couplings_text: the opmloc.couplings/1 document written directly (shortest round-trip
// numbers by std::to_chars, the keys in the order nlohmann's objects keep), which parses
// to exactly what couplings_to_json(set).dump() parses to, ~30x faster and one line per
// measurement.

#pragma once

#include <string>

#include "io/couplings_io.h"

namespace opmloc {

/// The document as text (what write_couplings writes). Throws InputError "what:
/// measurements[i].key: not finite" for a non-finite number (JSON has no NaN).
std::string couplings_text(const CouplingSet& set, const std::string& what);

/// The n x m sigma a measurement's file entry gives: the square roots of its
/// covariance's diagonal (row-major order). Requires a covariance.
Eigen::MatrixXd sigma_of(const Measurement& m);

}  // namespace opmloc
