// opmloc/io/couplings_check.h — the "next stage accepts it" rule for couplings files:
// what `localize`'s reader (parse_couplings) would refuse, checked before writing.
#pragma once

#include <string>

#include "io/couplings_io.h"

namespace opmloc {

/// Why the reader would refuse this measurement's values ("" when it accepts them): a
/// coupling or quadrature beyond 0.01 T or not finite, a sigma outside [1e-24, 0.01] T,
/// a full covariance not symmetric positive definite.
std::string value_problem(const Measurement& m);
/// Throws InputError "what: ..." unless the reader of `localize` accepts the serialized
/// set (parse_couplings against `layout`; without a layout, the value bounds of every
/// measurement).
void check_readable(const CouplingSet& set, const Layout* layout, const std::string& what);
/// The checks of parse_couplings on a set in memory: ids against the layout, shapes,
/// value bounds, symmetric positive definite covariances. InputError "what:
/// measurements[i].key: reason".
void check_against_layout(const CouplingSet& set, const Layout& layout, const std::string& what);
/// write_couplings after check_readable (the file is not touched when it fails).
void write_couplings(const std::string& path, const CouplingSet& set, const Layout* layout);

}  // namespace opmloc
