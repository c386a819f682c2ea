#include "acquisition/motion.h"

#include <cmath>
#include <fstream>
#include <random>
#include <sstream>

#include "io/file_util.h"
#include "physics/head_frame.h"
#include "physics/rotation.h"

namespace opmloc {

namespace {
constexpr MotionKind kMotionKinds[] = {MotionKind::kNod, MotionKind::kShake, MotionKind::kDrift, MotionKind::kSlip};
}

const char* to_string(MotionKind k) {
  switch (k) {
    case MotionKind::kNod: return "nod";
    case MotionKind::kShake: return "shake";
    case MotionKind::kDrift: return "drift";
    case MotionKind::kSlip: return "slip";
  }
  return "nod";
}

MotionKind motion_kind_from_string(const std::string& name) {
  for (MotionKind k : kMotionKinds)
    if (name == to_string(k)) return k;
  throw InputError("motion: expected nod, shake, drift or slip, got \"" + name + "\"");
}

void validate_motion(const MotionSpec& m) {
  for (const double v : {m.amplitude, m.frequency, m.flex})
    if (!(v >= 0) || !std::isfinite(v)) throw InputError("motion: amplitude, frequency and flex must be non-negative");
}

Layout moved_layout(const Layout& start, const MotionSpec& m, double t) {
  const double ramp = 1.0 - std::exp(-std::pow(t / 0.5, 2));
  Mat3d R = Mat3d::Identity();
  Vec3d shift = Vec3d::Zero();
  const bool nod = m.kind == MotionKind::kNod;
  if (nod || m.kind == MotionKind::kShake) {
    const double A = m.amplitude > 0 ? m.amplitude : (nod ? 10.0 : 15.0) * kPi / 180;
    const double f = m.frequency > 0 ? m.frequency : (nod ? 0.25 : 0.3);
    const Vec3d axis = nod ? Vec3d::UnitX() : Vec3d::UnitZ();
    R = exp_so3(Vec3d(axis * (ramp * A * std::sin(2 * kPi * f * t))));
  } else if (m.kind == MotionKind::kSlip) {
    const double A = m.amplitude > 0 ? m.amplitude : 2.0 * kPi / 180;
    const double f = m.frequency > 0 ? m.frequency : 0.2;
    R = exp_so3(Vec3d(Vec3d(1.0, 0.0, 0.3).normalized() * (ramp * A * std::sin(2 * kPi * f * t))));
    shift = ramp * std::sin(2 * kPi * f * t + 1.0) * Vec3d(0.5e-3, 2e-3, 1e-3);
  } else {
    const double rate = m.amplitude > 0 ? m.amplitude : 0.3 * kPi / 180;  // rad/s
    R = exp_so3(Vec3d(Vec3d(0.3, 0.2, 1.0).normalized() * (ramp * rate * t)));
    shift = ramp * t * Vec3d(0, 1e-3, 0.5e-3);
  }
  Layout L = start;
  std::mt19937_64 rng(m.seed);
  std::uniform_real_distribution<double> ph(0, 2 * kPi), fr(0.1, 0.35);
  const bool helmet_moves = m.kind != MotionKind::kSlip;
  for (int i = 0; i < L.num_sensors(); ++i) {
    Pose p = L.sensors()[i].pose;
    const double phase = ph(rng), freq = fr(rng);
    const Vec3d flexed = p.position + p.R.col(2) * (ramp * m.flex * std::sin(2 * kPi * freq * t + phase));
    p.position = helmet_moves ? Vec3d(m.pivot + R * (flexed - m.pivot) + shift) : p.position;
    if (helmet_moves) p.R = R * p.R;
    L.set_pose(EmitterRef::of(SensorIndex(i)), p);
  }
  // Head coils move with the head (rigidly, without the helmet's flex).
  for (int h = 0; h < L.num_head_coils(); ++h) {
    const Element& e = L.head_coils()[h];
    L.set_pose(EmitterRef::of(HeadCoilIndex(h)), Pose{m.pivot + R * (e.pose.position - m.pivot) + shift, Mat3d::Identity()});
    L.model_mut(EmitterRef::of(HeadCoilIndex(h))).coils[0].axis = R * e.model.coils[0].axis;
  }
  return L;
}

void write_truth_track(const std::string& path, const Layout& start, const MotionSpec& m,
                       double duration, double step) {
  write_truth_track(path, [&](double t) { return moved_layout(start, m, t); }, duration, step);
}

void write_truth_track(const std::string& path, const std::function<Layout(double)>& layout_at, double duration,
                       double step) {
  std::ostringstream out;
  out << "time\tid\tpx\tpy\tpz\texx\texy\texz\teyx\teyy\teyz\tezx\tezy\tezz\n";
  std::string buf;
  const long n = std::lround(duration / step);
  for (long k = 0; k <= n; ++k) {
    const double t = k * step;
    const Layout L = layout_at(t);
    for (const auto& e : L.sensors()) {
      const Mat3d& R = e.pose.R;
      buf = strformat("\t%.9f\t%.9f\t%.9f\t%.9f\t%.9f\t%.9f\t%.9f\t%.9f\t%.9f\t%.9f\t%.9f\t%.9f\n",
                    e.pose.position(0), e.pose.position(1), e.pose.position(2), R(0, 0), R(1, 0), R(2, 0),
                    R(0, 1), R(1, 1), R(2, 1), R(0, 2), R(1, 2), R(2, 2));
      out << format_number(t, "%.4f") << '\t' << e.id << buf;
    }
  }
  write_text_file(path, out.str());
}

std::vector<HeadPositionRow> truth_head_positions(const Layout& start, const MotionSpec& m, double duration,
                                                  double step) {
  int idx[3] = {-1, -1, -1};
  for (int h = 0; h < start.num_head_coils(); ++h) {
    const Fiducial f = start.head_coils()[h].label;
    if (f == Fiducial::kNasion) idx[0] = h;
    if (f == Fiducial::kLpa) idx[1] = h;
    if (f == Fiducial::kRpa) idx[2] = h;
  }
  std::vector<HeadPositionRow> rows;
  if (idx[0] < 0 || idx[1] < 0 || idx[2] < 0) return rows;
  const long n = std::lround(duration / step);
  for (long k = 0; k <= n; ++k) {
    const Layout L = moved_layout(start, m, k * step);
    const auto& c = L.head_coils();
    const auto D = head_frame(c[idx[0]].pose.position, c[idx[1]].pose.position, c[idx[2]].pose.position);
    if (!D) return {};
    HeadPositionRow r;
    r.time = k * step;
    r.device_to_head = *D;
    r.goodness = 1.0;
    rows.push_back(r);
  }
  fill_velocities(&rows);
  return rows;
}

std::vector<TrackRow> read_track(const std::string& path) {
  std::istringstream in(read_file(path));
  std::string line;
  std::getline(in, line);
  std::vector<std::string> head;
  {
    std::stringstream ss(line);
    for (std::string c; std::getline(ss, c, '\t');) head.push_back(c);
  }
  if (head.size() < 14 || head[0] != "time" || head[1] != "id")
    throw InputError(path + ": header: expected time id px py pz exx ... ezz");
  int status_col = -1;
  for (size_t k = 0; k < head.size(); ++k)
    if (head[k] == "status") status_col = static_cast<int>(k);
  std::vector<TrackRow> rows;
  long lineno = 1;
  while (std::getline(in, line)) {
    ++lineno;
    if (line.empty()) continue;
    std::vector<std::string> f;
    std::stringstream ss(line);
    for (std::string c; std::getline(ss, c, '\t');) f.push_back(c);
    if (f.size() < 14) throw InputError(path + ": line " + std::to_string(lineno) + ": expected at least 14 columns");
    TrackRow r;
    r.id = f[1];
    if (status_col >= 0 && status_col < static_cast<int>(f.size())) r.status = f[status_col];
    try {
      r.time = std::stod(f[0]);
      if (r.status == "ok") {
        for (int k = 0; k < 3; ++k) r.pose.position(k) = std::stod(f[2 + k]);
        for (int c = 0; c < 3; ++c)
          for (int k = 0; k < 3; ++k) r.pose.R(k, c) = std::stod(f[5 + 3 * c + k]);
      }
    } catch (const std::exception&) {
      throw InputError(path + ": line " + std::to_string(lineno) + ": not a number");
    }
    rows.push_back(r);
  }
  return rows;
}

}  // namespace opmloc
