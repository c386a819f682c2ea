// opmloc/acquisition/motion.h — head motion for the simulator: a rigid motion of the
// whole helmet (the sensors; fixed sources stay put) about a pivot at the neck, plus a
// small independent flex of every sensor, and the truth track file.
//
//   nod:   rotation about the left-right (x) axis, amplitude 10 deg, 0.25 Hz
//   shake: rotation about the vertical (z) axis, amplitude 15 deg, 0.3 Hz
//   drift: slow translation (1 mm/s along y, 0.5 mm/s along z) and rotation (0.3 deg/s)
//   slip:  the head moves inside a still helmet (only the head coils move): rotation of
//          amplitude 2 deg and translation of (0.5, 2, 1) mm, 0.2 Hz; no flex
// Every kind starts at rest at t = 0 (the layout as given) and ramps in over 0.5 s.
// Flex: each sensor moves along its normal by 0.2 mm * sin(2 pi f_i t + phi_i).
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "io/head_pos_io.h"
#include "io/layout.h"

namespace opmloc {

enum class MotionKind { kNod, kShake, kDrift, kSlip };
/// "nod", "shake", "drift", "slip".
const char* to_string(MotionKind kind);
/// The kind of a name; throws InputError "motion: expected nod, shake, drift or slip".
MotionKind motion_kind_from_string(const std::string& name);

struct MotionSpec {
  MotionKind kind = MotionKind::kNod;
  double amplitude = 0;                ///< rad (0: the kind's default)
  double frequency = 0;                ///< Hz (0: the kind's default)
  Vec3d pivot = Vec3d(0, -0.01, -0.08);  ///< m, in the layout frame (neck)
  double flex = 0.2e-3;                ///< m, amplitude of the per-sensor flex
  std::uint64_t seed = 1;
};

/// Throws InputError "motion: ..." for a negative or non-finite amplitude, frequency or
/// flex (the CLI names the flag).
void validate_motion(const MotionSpec& m);

/// The layout at time t (s): sensors moved, fixed sources untouched.
Layout moved_layout(const Layout& start, const MotionSpec& m, double t);

/// Writes `time id px py pz exx exy exz eyx eyy eyz ezx ezy ezz` rows (tab-separated, one
/// header line) every `step` seconds from 0 to duration for every sensor.
void write_truth_track(const std::string& path, const Layout& start, const MotionSpec& m,
                       double duration, double step);
/// The same of any layout in time (e.g. the motion with the sensors' own moves, faults.h).
void write_truth_track(const std::string& path, const std::function<Layout(double)>& layout_at, double duration,
                       double step);

/// The true head position (device -> head, from the moved nasion, LPA and RPA head
/// coils) every `step` seconds; empty without those three coils.
std::vector<HeadPositionRow> truth_head_positions(const Layout& start, const MotionSpec& m, double duration,
                                                  double step);

/// One row of a track file.
struct TrackRow {
  double time = 0;
  std::string id;
  Pose pose;
  std::string status = "ok";
};
/// Reads the common columns of a truth or estimated track (extra columns ignored).
std::vector<TrackRow> read_track(const std::string& path);

}  // namespace opmloc
