// opmloc/io/exports.h — poses to the files of the tools researchers use.
//  - fil:       FIL/BIDS `*_positions.tsv` (tab-separated `name Px Py Pz Ox Oy Oz`, one row
//               per sensing axis, positions in mm as the FIL readers (SPM's
//               spm_opm_create) expect, orientations unit vectors) and the matching
//               `*_coordsystem.json` (MEGCoordinateUnits "mm"; with head coils also
//               HeadCoilCoordinates NAS/LPA/RPA/coil<k>, AnatomicalLandmarkCoordinates
//               and the extension DeviceToHeadTransform, 4 x 4 in m).
//  - spm:       the positions table SPM reads (spm_opm_create's S.positions): the same
//               table, written on its own.
//  - fieldtrip: a MATLAB v5 .mat file holding the struct `grad` (label, chanpos, chanori,
//               coilpos, coilori, tra, unit "m", chantype, chanunit, coordsys; with head
//               coils grad.fid.pos / .label / .unit / .coordsys, FieldTrip's fiducial
//               layout) and, with nasion, LPA and RPA, `device_to_head` (4 x 4, m).
// Channel names: "<sensor id>-X|Y|Z" for axes along the sensor's x, y, z, else "-A<k>".
// Only "ok" sensors are exported; the axes come from the layout's models (n per sensor).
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
};

/// One entry per sensing axis of every ok sensor (axes from `layout`, or tri-axial
/// x, y, z when the sensor is not in the layout).
std::vector<ExportChannel> export_channels(const PosesFile& poses, const Layout* layout);

/// Writes the files; returns the paths written. Throws InputError for an unknown format.
std::vector<std::string> export_poses(const PosesFile& poses, const Layout* layout,
                                      const std::string& format, const std::string& output);

}  // namespace opmloc
