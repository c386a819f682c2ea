#include "acquisition/span_check.h"

#include <algorithm>
#include <cmath>

#include <Eigen/Dense>

#include "io/file_util.h"
#include "math/statistics.h"
#include "physics/scalar.h"

namespace opmloc {

double drive_inflation(const Span& s, const Drive& d, double fs, double line, const SpanCheck& c) {
  if (!(d.frequency > 0) || !(fs > 0) || !(d.amplitude != 0) || !(d.nominal_current > 0)) return 1.0;
  const long skip = std::lround(std::min(c.inflation_settle * fs, 0.25 * static_cast<double>(d.stop - d.start)));
  const long a = d.start + skip, b = d.stop;
  std::vector<const Drive*> others;
  for (const Drive& o : s.drives)
    if (&o != &d && o.frequency > 0 && o.nominal_current > 0 && o.start < b && o.stop > a) others.push_back(&o);
  std::vector<double> lines;
  for (int h = 1; h <= c.harmonics && line > 0; ++h)
    if (h * line < fs / 2) lines.push_back(h * line);
  const int q = 2 + 2 * static_cast<int>(others.size() + lines.size()), p = q + c.poly_degree + 1;
  if (b - a <= p) return HUGE_VAL;
  Eigen::MatrixXd X(b - a, p);
  const double span = static_cast<double>(std::max<long>(1, s.stop - s.start - 1));
  for (long n = a; n < b; ++n) {
    auto row = X.row(n - a);
    const double m = static_cast<double>(n), t = m / fs;
    row(0) = drive_value(d, m, fs);
    row(1) = drive_quadrature(d, m, fs);
    for (size_t k = 0; k < others.size(); ++k) {
      row(2 + 2 * k) = drive_value(*others[k], m, fs);
      row(3 + 2 * k) = drive_quadrature(*others[k], m, fs);
    }
    for (size_t k = 0; k < lines.size(); ++k) {
      row(2 + 2 * (others.size() + k)) = std::cos(2 * kPi * lines[k] * t);
      row(3 + 2 * (others.size() + k)) = std::sin(2 * kPi * lines[k] * t);
    }
    const double x = 2.0 * static_cast<double>(n - s.start) / span - 1.0;
    for (int k = 0; k <= c.poly_degree; ++k) row(q + k) = legendre(k, x);
  }
  const Eigen::MatrixXd XtX = X.transpose() * X;
  const Eigen::MatrixXd inv = XtX.ldlt().solve(Eigen::MatrixXd::Identity(p, p));
  if (!inv.allFinite()) return HUGE_VAL;
  return std::max(inv(0, 0) * XtX(0, 0), inv(1, 1) * XtX(1, 1));
}

std::string short_drive(const RecordingInfo& info, const SpanCheck& c) {
  const double fs = info.sample_rate;
  const double line = info.line_frequency > 0 ? info.line_frequency : 50.0;
  for (const Span& s : info.schedule)
    for (const Drive& d : s.drives) {
      if (!(d.frequency > 0) || !(fs > 0)) continue;
      const double held = ((d.stop - d.start) / fs - c.settle) * d.frequency;
      if (held < c.min_cycles)
        return strformat("source %s, coil %d: a drive of %.3g s at %.4g Hz holds %.2f carrier cycles after %.0f ms of "
                         "settling (at least %.1f needed to demodulate it); lengthen the spans "
                         "(duration_per_source) or raise the carriers",
                         s.source.c_str(), d.coil, (d.stop - d.start) / fs, d.frequency, held, c.settle * 1e3,
                         c.min_cycles);
      const double inflation = drive_inflation(s, d, fs, line, c);
      if (inflation > c.max_inflation)
        return strformat("source %s, coil %d: a drive of %.3g s at %.4g Hz holds too few carrier cycles once settled "
                         "to tell its amplitude from the drift polynomial and line terms (variance inflated %.3g-fold, "
                         "at most %.3g); lengthen the spans (duration_per_source) or raise the carriers",
                         s.source.c_str(), d.coil, (d.stop - d.start) / fs, d.frequency, inflation, c.max_inflation);
    }
  return "";
}

}  // namespace opmloc
