// opmloc/io/poses_io.h — the `opmloc.poses/1` output: estimated pose, status and 6x6
// covariance (px, py, pz, rx, ry, rz; rotations small, about the outer frame's axes),
// and the second-release additions: channel names, calibration, head coils, the device
// to head transform and the diagnostics list (INTERFACES.md, "Additions").
#pragma once

#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "io/json_util.h"
#include "io/poses.h"
#include "physics/se3.h"

namespace opmloc {

Json diagnostic_to_json(const Diagnostic& d);
/// Throws InputError "what: key: reason" for a malformed diagnostic.
Diagnostic diagnostic_from_json(const Json& j, const std::string& what);
/// The summary object (io/run_summary.h) without "opmloc_version" (poses_to_json adds it).
Json run_summary_to_json(const RunSummary& s);
/// Never fails: keys it cannot read are kept in RunSummary::other. A summary opmloc wrote
/// reads back to the same document.
RunSummary run_summary_from_json(const Json& j);
Json poses_to_json(const PosesFile& p);
void write_poses(const std::string& path, const PosesFile& p);
PosesFile parse_poses(const Json& j, const std::string& file);
PosesFile read_poses(const std::string& path);

}  // namespace opmloc
