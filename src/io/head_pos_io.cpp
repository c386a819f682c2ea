#include "io/head_pos_io.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <sstream>

#include "io/file_util.h"
#include "io/json_util.h"

namespace opmloc {

void write_head_pos(const std::string& path, const std::vector<HeadPositionRow>& rows, const std::string& what) {
  if (rows.empty())
    throw InputError(what + ": no head position was tracked (the layout needs head coils labelled nasion, lpa and rpa)");
  std::ostringstream out;
  out << " Time       q1       q2       q3       q4       q5       q6       g-value  error    velocity\n";
  for (const auto& h : rows) {
    Eigen::Quaterniond q(h.device_to_head.R);
    q.normalize();
    if (q.w() < 0) q.coeffs() *= -1;
    const double v[] = {h.time, q.x(), q.y(), q.z(), h.device_to_head.t(0), h.device_to_head.t(1),
                        h.device_to_head.t(2), h.goodness, h.error, h.velocity};
    for (int k = 0; k < 10; ++k) out << (k ? " " : "") << format_number(v[k], k == 0 ? "%.3f" : "%.8f");
    out << '\n';
  }
  write_text_file(path, out.str());
}

std::vector<HeadPositionRow> read_head_pos(const std::string& path) {
  std::istringstream in(read_file(path));
  std::vector<HeadPositionRow> rows;
  std::string line;
  for (int ln = 1; std::getline(in, line); ++ln) {
    if (line.find_first_not_of(" \t\r") == std::string::npos || line.find("Time") != std::string::npos ||
        line[line.find_first_not_of(" \t")] == '#')
      continue;
    std::istringstream ls(line);
    double v[10];
    for (double& x : v)
      if (!(ls >> x) || !std::isfinite(x)) throw InputError(path + ": line " + std::to_string(ln) + ": expected 10 numbers");
    const double s2 = 1.0 - (v[1] * v[1] + v[2] * v[2] + v[3] * v[3]);
    if (s2 < -1e-6) throw InputError(path + ": line " + std::to_string(ln) + ": q1..q3 is not a unit quaternion's vector part");
    HeadPositionRow r;
    r.time = v[0];
    r.device_to_head.R = Eigen::Quaterniond(std::sqrt(std::max(0.0, s2)), v[1], v[2], v[3]).normalized().toRotationMatrix();
    r.device_to_head.t = Vec3d(v[4], v[5], v[6]);
    r.goodness = v[7];
    r.error = v[8];
    r.velocity = v[9];
    rows.push_back(r);
  }
  return rows;
}

void fill_velocities(std::vector<HeadPositionRow>* rows) {
  for (size_t k = 1; k < rows->size(); ++k) {
    const double dt = (*rows)[k].time - (*rows)[k - 1].time;
    (*rows)[k].velocity = dt > 0 ? ((*rows)[k].device_to_head.t - (*rows)[k - 1].device_to_head.t).norm() / dt : 0.0;
  }
}

}  // namespace opmloc
