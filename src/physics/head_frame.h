// opmloc/physics/head_frame.h — the Neuromag head frame that MNE, FieldTrip and SPM use:
// x from LPA toward RPA, origin on the LPA–RPA line at the foot of the perpendicular
// from the nasion, y toward the nasion, z = x cross y (up).
#pragma once

#include <optional>

#include "physics/se3.h"

namespace opmloc {

/// The transform taking points of the frame the fiducials are given in into the head
/// frame, or nullopt when they are degenerate (LPA and RPA closer than 1 mm, or the
/// nasion within 1 mm of their line).
inline std::optional<SE3> head_frame(const Vec3d& nasion, const Vec3d& lpa, const Vec3d& rpa) {
  const Vec3d lr = rpa - lpa;
  if (lr.norm() < 1e-3) return std::nullopt;
  const Vec3d ex = lr.normalized();
  const Vec3d origin = lpa + (nasion - lpa).dot(ex) * ex;
  const Vec3d to_nas = nasion - origin;
  if (to_nas.norm() < 1e-3) return std::nullopt;
  const Vec3d ey = to_nas.normalized();
  SE3 T;
  T.R.row(0) = ex.transpose();
  T.R.row(1) = ey.transpose();
  T.R.row(2) = ex.cross(ey).transpose();
  T.t = -T.R * origin;
  return T;
}

}  // namespace opmloc
