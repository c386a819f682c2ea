#include "io/fault_kind.h"

#include <utility>

namespace opmloc {

namespace {

constexpr std::pair<FaultKind, const char*> kNames[] = {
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

const char* to_string(FaultKind kind) {
  for (const auto& [k, name] : kNames)
    if (k == kind) return name;
  return "other";
}

FaultKind fault_kind_from_string(const std::string& name) {
  for (const auto& [k, n] : kNames)
    if (name == n) return k;
  return FaultKind::kOther;
}

}  // namespace opmloc
