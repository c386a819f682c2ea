// opmloc/io/head_pos_io.h — MNE's head position file (.pos), what cHPI users read as the
// head's position: one row per time,
//   Time q1 q2 q3 q4 q5 q6 g-value error velocity
// q1..q3 the vector part of the unit quaternion of the device -> head rotation (scalar
// part q0 = sqrt(1 - |q|^2) >= 0), q4..q6 its translation (m), g-value the goodness of
// fit in [0, 1], error (m) and velocity (m/s). `mne.chpi.read_head_pos` reads it, and
// `mne.preprocessing.maxwell_filter(head_pos=...)` takes the array.
#pragma once

#include <string>
#include <vector>

#include "physics/se3.h"

namespace opmloc {

struct HeadPositionRow {
  double time = 0;      ///< s
  SE3 device_to_head;   ///< device (output frame) -> Neuromag head frame
  double goodness = 0;  ///< in [0, 1]: 1 - residual energy / signal energy of the coils' couplings
  double error = 0;     ///< m, RMS position std of the head coils
  double velocity = 0;  ///< m/s, rate of change of the translation
};

/// Throws InputError when `rows` is empty (`what` names the option).
void write_head_pos(const std::string& path, const std::vector<HeadPositionRow>& rows,
                    const std::string& what = "head_pos");
/// Throws InputError naming the file and line for a malformed row.
std::vector<HeadPositionRow> read_head_pos(const std::string& path);

/// Fills each row's velocity from the previous row's translation.
void fill_velocities(std::vector<HeadPositionRow>* rows);

}  // namespace opmloc
