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
#include "io/fault_kind.h"
#include "io/layout.h"
#include "physics/se3.h"

namespace opmloc {

/// Why a sensor was (not) localized. Written as the strings of to_string().
enum class Status {
  kOk,
  kUnreachable,      ///< no measurement connects it to the gauge
  kUnderdetermined,  ///< its pose is in the null space of the information
  kSolverFailed,     ///< the solver did not reach a usable solution
  kNonFinite,        ///< the estimate or its covariance is not finite
  kImplausible,      ///< far outside the helmet (weak geometry)
  kMoved,            ///< inconsistent data: it moved during the acquisition
  kDead,             ///< no live measure axis / coil left
  kNoMeasurement,    ///< tracking: never measured
  kUncertain,        ///< tracking: standard deviation beyond the reporting limit
  kOther,            ///< read from a file with another reason (kept in status_text)
};
const char* to_string(Status s);
Status status_from_string(const std::string& s);

/// Estimated sensing properties of one sensor (--calibrate), output frame.
struct CalibrationEstimate {
  std::vector<double> gains;             ///< per measure axis
  std::vector<double> gain_std;
  std::vector<Vec3d> sensing_axes;       ///< unit, output frame
  std::vector<double> sensing_axis_std;  ///< rad (RMS of the two perpendicular components)
  std::vector<Vec3d> coil_moments;       ///< A m^2, output frame
  std::vector<double> moment_std;        ///< A m^2
  std::vector<double> coil_axis_std;     ///< rad
};

struct PoseEstimate {
  std::string id;
  Status status = Status::kOk;
  std::string status_text;    ///< for kOther: the reason as read
  Pose pose;                  ///< meaningful only when ok()
  Mat6d covariance = Mat6d::Zero();
  std::vector<std::string> channels;  ///< from the layout (may be empty)
  std::optional<CalibrationEstimate> calibration;
  bool ok() const { return status == Status::kOk; }
  std::string status_string() const { return status == Status::kOther ? status_text : to_string(status); }
};

struct HeadCoilEstimate {
  std::string id;
  Fiducial label = Fiducial::kNone;
  Status status = Status::kOk;
  Vec3d position = Vec3d::Zero();  ///< m, output frame
  Vec3d axis = Vec3d::UnitZ();     ///< unit, output frame
  Eigen::Matrix3d position_covariance = Eigen::Matrix3d::Zero();
  double moment = 0.0;             ///< A m^2 (estimated under --calibrate)
  bool ok() const { return status == Status::kOk; }
};

/// One detected fault with its evidence (test statistic against its threshold).
struct Diagnostic {
  FaultKind kind = FaultKind::kOther; ///< io/fault_kind.h: swapped, coil_polarity, ..., outlier
  std::vector<std::string> sensors;  ///< ids (a swap: the ids whose channels are exchanged)
  int coil = -1, axis = -1;          ///< where it applies
  double statistic = 0, threshold = 0;
  std::string evidence;              ///< one human-readable sentence
  bool repaired = false;
  std::string other_kind;            ///< the file's name of a kOther kind
  std::string kind_name() const { return kind == FaultKind::kOther ? other_kind : to_string(kind); }
};

struct PosesFile {
  std::string frame = "helmet";
  std::string method = "joint";
  std::vector<PoseEstimate> sensors;
  std::vector<HeadCoilEstimate> head_coils;
  std::optional<SE3> device_to_head;  ///< output frame -> Neuromag head frame
  std::vector<Diagnostic> diagnostics;
  Json summary = Json::object();
};

Json diagnostic_to_json(const Diagnostic& d);
/// Throws InputError "what: key: reason" for a malformed diagnostic.
Diagnostic diagnostic_from_json(const Json& j, const std::string& what);
Json poses_to_json(const PosesFile& p);
void write_poses(const std::string& path, const PosesFile& p);
PosesFile parse_poses(const Json& j, const std::string& file);
PosesFile read_poses(const std::string& path);

}  // namespace opmloc
