#include "io/fault_kind.h"

#include <utility>

#include "io/name_table.h"

namespace opmloc {

namespace {

constexpr NameEntry<FaultKind> kNames[] = {
    {FaultKind::kSwapped, "swapped"},
    {FaultKind::kCoilPolarity, "coil_polarity"},
    {FaultKind::kAxisPolarity, "axis_polarity"},
    {FaultKind::kDeadAxis, "dead_axis"},
    {FaultKind::kDeadCoil, "dead_coil"},
    {FaultKind::kMoved, "moved"},
    {FaultKind::kSaturated, "saturated"},
    {FaultKind::kNonlinear, "nonlinear"},
    {FaultKind::kOutlier, "outlier"},
    {FaultKind::kFlatAxis, "flat_axis"},
    {FaultKind::kClipped, "clipped"},
    {FaultKind::kDuplicateMeasurements, "duplicate_measurements"},
    {FaultKind::kRepeatedMeasurements, "repeated_measurements"},
};

}  // namespace

const char* to_string(FaultKind kind) { return name_in(kNames, kind, "other"); }

FaultKind fault_kind_from_string(const std::string& name) { return value_in(kNames, name, FaultKind::kOther); }

}  // namespace opmloc
