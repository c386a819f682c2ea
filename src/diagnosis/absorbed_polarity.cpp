#include "diagnosis/absorbed_polarity.h"
#include "physics/scalar.h"

#include <cmath>

#include "io/file_util.h"

namespace opmloc {

namespace {


// How far (in prior stds) a channel's effective direction s Exp(E t) a0 lies from the
// nominal a0 and from the reversed -a0: the angle over the tilt prior and the scale's
// magnitude error over the scale prior, combined as a root sum of squares.
struct Deviation {
  double nominal = 0, reversed = 0;
};

Deviation deviation(const Vec3d& a0, double scale, const double* tilt, double scale_sigma, double tilt_sigma) {
  const Vec3d a = tilt ? direction_exp(a0, Eigen::Vector2d(tilt[0], tilt[1])) : a0;
  const Vec3d d = scale < 0 ? Vec3d(-a) : a;
  const double angle = std::acos(std::clamp(d.dot(a0), -1.0, 1.0));
  auto z = [](double x, double s) { return s > 0 ? x / s : (std::abs(x) > 1e-9 ? HUGE_VAL : 0.0); };
  const double zs = z(std::abs(scale) - 1.0, scale_sigma);
  // Without a tilt prior the direction cannot move: only the scale's sign turns it.
  const double za = z(angle, tilt_sigma), zr = z(kPi - angle, tilt_sigma);
  return {std::hypot(za, zs), std::hypot(zr, zs)};
}

Diagnostic reversal(const Element& e, bool coil, int k, const Deviation& dv, double threshold) {
  Diagnostic d;
  d.kind = coil ? FaultKind::kCoilPolarity : FaultKind::kAxisPolarity;
  d.sensors = {e.id};
  (coil ? d.coil : d.axis) = k;
  d.statistic = dv.nominal;
  d.threshold = threshold;
  d.evidence = strformat("the calibrated solve turned %s %d %.0f prior std away from its model (threshold %.0f), "
                         "%.1f from the reversed wiring: reversed, not calibration",
                         coil ? "coil" : "axis", k, dv.nominal, threshold, dv.reversed);
  return d;
}

}  // namespace

std::vector<Diagnostic> absorbed_reversals(const Layout& L, const NetworkState& x, CalibrationLevel level,
                                           const DiagnosisOptions& o) {
  std::vector<Diagnostic> out;
  if (level == CalibrationLevel::kNone) return out;
  const bool full = level == CalibrationLevel::kFull;
  for (int s = 0; s < L.num_sensors() && s < static_cast<int>(x.calib.size()); ++s) {
    const Element& e = L.sensors()[s];
    const Eigen::VectorXd& c = x.calib[s];
    const CalibrationLayout cl(e.model.n(), e.model.m());
    if (c.size() != cl.size()) continue;
    const Tolerances& t = e.model.tolerances;
    auto judge = [&](bool coil, int k, const Vec3d& a0, double scale, int tilt_at, double ss, double ts) {
      const Deviation dv = deviation(a0, scale, full ? &c(tilt_at) : nullptr, ss, full ? ts : 0.0);
      if (dv.nominal > o.absorbed_sigmas && dv.reversed < o.absorbed_sigmas) out.push_back(reversal(e, coil, k, dv, o.absorbed_sigmas));
    };
    for (int j = 0; j < cl.m; ++j)
      judge(true, j, e.model.coils[j].axis, 1.0 + c(cl.moment(j)), cl.coil_tilt(j), t.moment, t.coil_axis);
    for (int i = 0; i < cl.n; ++i)
      judge(false, i, e.model.measure_axes[i], 1.0 + c(cl.gain(i)), cl.axis_tilt(i), t.gain, t.axis);
  }
  return out;
}

}  // namespace opmloc
