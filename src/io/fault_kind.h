// opmloc/io/fault_kind.h — the kinds of hardware and data faults, one enum shared by the
// simulators' injection (acquisition/faults.h), the acquisition chain's checks, the
// diagnosis (src/diagnosis) and the repair loop (network/faults.h); the names are the
// `kind` strings of the files' `diagnostics` (INTERFACES.md), converted here only.
#pragma once

#include <string>

namespace opmloc {

enum class FaultKind {
  kSwapped,
  kCoilPolarity,
  kAxisPolarity,
  kDeadAxis,
  kDeadCoil,
  kMoved,
  kSaturated,
  kNonlinear,
  kOutlier,
  kFlatAxis,
  kClipped,
  kDuplicateMeasurements,
  kRepeatedMeasurements,
  kOther,  ///< a kind another tool wrote: kept by name (Diagnostic::other_kind)
};

/// "swapped", "coil_polarity", ... as in the files ("other" for kOther).
const char* to_string(FaultKind kind);
/// The kind of a file's name; kOther for a name this version does not know.
FaultKind fault_kind_from_string(const std::string& name);

}  // namespace opmloc
