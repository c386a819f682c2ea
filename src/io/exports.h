// opmloc/io/exports.h — poses to the files of the tools researchers use.
//  - fil:       FIL/BIDS `*_positions.tsv` (tab-separated `name Px Py Pz Ox Oy Oz`, one row
//               per sensing axis, positions in mm as the FIL readers (SPM's
//               spm_opm_create, MNE's read_raw_fil) expect, orientations unit vectors),
//               `*_channels.tsv` (name, type MEGMAG, units fT, status good/bad, status
//               description, and the extra columns pos_std_mm, ori_std_deg, gain) and,
//               only with nasion, LPA and RPA head coils, `*_coordsystem.json`
//               (HeadCoilCoordinates NAS/LPA/RPA in mm, what MNE's reader requires, plus
//               the extension DeviceToHeadTransform, 4 x 4 in m).
//  - spm:       the positions table SPM reads (spm_opm_create's S.positions): the same
//               table, written on its own.
//  - fieldtrip: a MATLAB v5 .mat file (libmatio) holding the struct `grad` (label,
//               chanpos, chanori, coilpos, coilori, tra, unit "m", chantype, chanunit,
//               coordsys; the extensions status, pos_std and ori_std per channel; with head
//               coils grad.fid.pos / .label / .unit / .coordsys, FieldTrip's fiducial
//               layout) and, with nasion, LPA and RPA, `device_to_head` (4 x 4, m).
// Channel names: the layout's `channels` (the vendor's names), else "<sensor id>-X|Y|Z"
// (axes along the sensor's x, y, z; "-A<k>" otherwise). Every sensor is exported: one
// that is not "ok" keeps the pose it has (its nominal one when it has none) and is marked
// bad, never dropped silently.
#pragma once

#include <string>
#include <vector>

#include "io/layout.h"
#include "io/poses_io.h"

namespace opmloc {

struct ExportChannel {
  std::string name;
  Vec3d position;   ///< m
  Vec3d direction;  ///< unit, outer frame (the sensing axis)
  bool good = true;
  std::string status;           ///< the sensor's status
  double position_std = 0;      ///< m (RMS over x, y, z)
  double orientation_std = 0;   ///< rad (RMS over the three rotation components)
  double gain = 1;              ///< calibrated gain (1 when not estimated)
};

/// One entry per sensing axis of every sensor (axes and names from `layout`, or
/// tri-axial x, y, z when the sensor is not in the layout).
std::vector<ExportChannel> export_channels(const PosesFile& poses, const Layout* layout);

/// Writes the files; returns the paths written. Throws InputError for an unknown format.
std::vector<std::string> export_poses(const PosesFile& poses, const Layout* layout,
                                      const std::string& format, const std::string& output);

}  // namespace opmloc
