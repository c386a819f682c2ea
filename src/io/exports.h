// opmloc/io/exports.h — poses to the files of the tools researchers use (docs/exports.md
// says exactly what each consumer receives).
//  - fil:       FIL/BIDS, beside a recording or on its own: `<root>_positions.tsv`
//               (tab-separated `name Px Py Pz Ox Oy Oz`, one row per sensing axis,
//               positions in mm as the FIL recordings, SPM's spm_opm_create and MNE's
//               read_raw_fil have them, orientations the calibrated sensing axes),
//               `<root>_positions.json` (the columns and their units) and, only with
//               nasion, LPA and RPA head coils, `<root>_coordsystem.json`
//               (HeadCoilCoordinates NAS/LPA/RPA in mm, what MNE's reader requires, plus
//               the extension DeviceToHeadTransform, 4 x 4 in m). A recording's own files
//               (`_channels.tsv`, `_meg.json`, `_meg.bin`) are never rewritten; with
//               `update_channels` opmloc's columns (status of not-ok sensors,
//               pos_std_mm, ori_std_deg, gain) go into `_channels.tsv`, every other row,
//               column and cell kept (the file is created when there is none).
//  - spm:       the positions table SPM reads (spm_opm_create's S.positions), on its own
//               (a `.tsv` name).
//  - fieldtrip: a MATLAB v5 .mat file (libmatio) holding the struct `grad` (label,
//               chanpos, chanori = coilori = the calibrated sensing axes, coilpos,
//               tra = diag(gain), balance.current 'none', type 'meg', unit 'm',
//               chantype 'megmag', chanunit 'T', coordsys 'dewar' or, in the head frame,
//               'neuromag'; the extensions status, pos_std, ori_std, gain_std; with head
//               coils grad.fid) and, with nasion, LPA and RPA, `device_to_head` (4 x 4, m).
// Channel names: the layout's `channels` (the vendor's names), else "<sensor id>-X|Y|Z"
// (axes along the sensor's x, y, z; "-A<k>" otherwise). Every sensor is exported: one
// that is not "ok" keeps the pose it has (its nominal one when it has none) and is marked
// bad, never dropped silently; its pos_std / ori_std are NaN (MAT) or "n/a" (TSV): it has
// no estimate.
#pragma once

#include <string>
#include <vector>

#include "io/layout.h"
#include "io/poses_io.h"

namespace opmloc {

struct ExportChannel {
  std::string name;
  Vec3d position;   ///< m
  Vec3d direction;  ///< unit, outer frame: the calibrated sensing axis when estimated
  bool good = true;
  std::string sensor;           ///< the sensor's id
  std::string status;           ///< the sensor's status
  double position_std = 0;      ///< m (RMS over x, y, z); NaN for a sensor not ok (no estimate)
  double orientation_std = 0;   ///< rad (the sensing axis's when calibrated, else the pose's); NaN when not ok
  double gain = 1;              ///< calibrated gain (the layout's, else 1, when not estimated)
  double gain_std = 0;          ///< relative (0 when not estimated)
};

/// One entry per sensing axis of every sensor (axes and names from `layout`, or
/// tri-axial x, y, z when the sensor is not in the layout). Throws InputError "sensors[i].
/// key: reason" for a non-finite pose, a sensing axis that is not a direction or a gain
/// that is not positive and finite.
std::vector<ExportChannel> export_channels(const PosesFile& poses, const Layout* layout);

/// The formats, one writer each (export_poses dispatches through their table).
enum class ExportFormat { kFil, kFieldTrip, kSpm };
const char* to_string(ExportFormat f);
/// "fil", "fieldtrip" or "spm"; anything else an InputError "what: ...".
ExportFormat export_format(const std::string& s, const std::string& what);

struct ExportOptions {
  ExportFormat format = ExportFormat::kFil;
  std::string output;            ///< fil: <root>_positions.tsv (or <root>); spm: .tsv; fieldtrip: .mat
  bool head_frame = false;       ///< fieldtrip: positions in the Neuromag head frame (device_to_head)
  bool update_channels = false;  ///< fil: opmloc's columns into <root>_channels.tsv
  /// InputError "field: reason": an unknown format, or an option of another format.
  void validate() const;
};

struct ExportResult {
  std::vector<std::string> written;       ///< paths
  std::string kept_channels;              ///< fil: the recording's _channels.tsv left as it was
  std::vector<std::string> bad_channels;  ///< of sensors not ok (exported at the pose they have)
};

/// Writes the files (after every check passed: an error leaves every file as it was).
/// Throws InputError "key: reason" (format, output, frame) or "file: reason".
ExportResult export_poses(const PosesFile& poses, const Layout* layout, const ExportOptions& options);

}  // namespace opmloc
