// opmloc/io/poses.h — what an estimate says of each sensor and head coil: status, pose
// and 6x6 covariance (px, py, pz, rx, ry, rz; rotations small, about the outer frame's
// axes), the calibration under --calibrate, and the whole file's content (PosesFile).
// No JSON: the file (`opmloc.poses/1`) is io/poses_io.h.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "io/diagnostic.h"
#include "io/layout.h"
#include "io/run_summary.h"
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

/// One estimate of the array: what a poses file (`opmloc.poses/1`) holds.
struct PosesFile {
  std::string frame = "helmet";
  std::string method = "joint";
  std::vector<PoseEstimate> sensors;
  std::vector<HeadCoilEstimate> head_coils;
  std::optional<SE3> device_to_head;  ///< output frame -> Neuromag head frame
  std::vector<Diagnostic> diagnostics;
  RunSummary summary;
};

}  // namespace opmloc
