#include "estimation/metrics.h"

#include "physics/rotation.h"

namespace opmloc {

ShapeError shape_error(const std::vector<PoseEstimate>& est, const Layout& truth) {
  ShapeError out;
  const SE3 T = fit_to_layout(est, truth);
  double sp = 0, so = 0;
  for (const auto& e : est) {
    const auto r = truth.find(e.id);
    if (!e.ok() || !r || !r->is_sensor()) continue;
    const Pose& t = truth.sensor(r->sensor()).pose;
    const Pose a = T.apply(e.pose);
    const double ep = (a.position - t.position).norm();
    const double eo = rotation_angle(a.R, t.R);
    out.position.push_back(ep);
    out.orientation.push_back(eo);
    out.max_position = std::max(out.max_position, ep);
    sp += ep * ep;
    so += eo * eo;
    ++out.sensors;
  }
  if (out.sensors == 0) return out;
  out.rms_position = std::sqrt(sp / out.sensors);
  out.rms_orientation = std::sqrt(so / out.sensors);
  return out;
}

double mean_nees(const std::vector<PoseEstimate>& est, const Layout& truth, const Layout& frame_layout, bool fit) {
  // The truth fitted with the ok sensors only, as the estimate's gauge was.
  SE3 T;
  if (fit) {
    std::vector<Vec3d> from, to;
    for (const auto& e : est) {
      if (!e.ok()) continue;
      from.push_back(truth.sensor(truth.ref(e.id).sensor()).pose.position);
      to.push_back(frame_layout.sensor(frame_layout.ref(e.id).sensor()).pose.position);
    }
    T = fit_rigid(from, to);
  }
  double s = 0;
  int n = 0;
  for (const auto& e : est) {
    if (!e.ok()) continue;
    const Pose t = T.apply(truth.sensor(truth.ref(e.id).sensor()).pose);
    const Vec6d err = pose_minus(e.pose, t);
    s += err.dot(e.covariance.ldlt().solve(err));
    ++n;
  }
  return n ? s / n : 0.0;
}

}  // namespace opmloc
