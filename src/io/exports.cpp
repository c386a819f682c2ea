#include "io/exports.h"

#include "io/file_guard.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>
#include <map>
#include <set>
#include <sstream>

#include "io/file_guard.h"
#include "io/file_util.h"
#include "io/json_util.h"
#include "io/mat_file.h"
#include "io/tsv_table.h"

namespace opmloc {

namespace {

namespace fs = std::filesystem;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
// sqrt(trace / 3), NaN kept (a covariance that is not finite says so), round-off below 0 as 0.
double rms_std(double trace) { return std::isnan(trace) ? kNaN : std::sqrt(std::max(0.0, trace / 3)); }

bool is_special_file(const std::string& path) {
  std::error_code ec;
  const auto st = fs::status(path, ec);
  return !ec && fs::exists(st) && !fs::is_regular_file(st) && !fs::is_directory(st);
}

std::string file_name(const std::string& path) { return fs::path(path).filename().string(); }

// --- channels ---------------------------------------------------------------------------

Vec3d checked_direction(const Vec3d& v, const std::string& key) {
  const double n = v.norm();
  if (!v.allFinite() || !(n > 0.5 && n < 2)) throw InputError(key + ": not a unit vector");
  return v / n;
}

double checked_gain(double g, const std::string& key) {
  if (!std::isfinite(g) || !(g > 0)) throw InputError(key + ": expected a positive finite gain, got " + format_number(g, "%g"));
  return g;
}

// The sensing axes and gains one sensor exports: the calibration's when estimated (an
// ok sensor only: its numbers belong to that pose), else the layout's model and gains.
void fill_sensing(ExportChannel* c, const PoseEstimate& e, const Pose& p, const Vec3d& nominal_axis, double layout_gain,
                  size_t k, const std::string& key) {
  const CalibrationEstimate* cal = e.ok() && e.calibration ? &*e.calibration : nullptr;
  const std::string ck = key + ".calibration.";
  if (cal && k < cal->sensing_axes.size())
    c->direction = checked_direction(cal->sensing_axes[k], ck + "sensing_axes[" + std::to_string(k) + "]");
  else
    c->direction = checked_direction(p.R * nominal_axis, key + ".axes");
  c->gain = cal && k < cal->gains.size() ? checked_gain(cal->gains[k], ck + "gains[" + std::to_string(k) + "]")
                                         : checked_gain(layout_gain, key + " (the layout's gains)");
  if (cal && k < cal->gain_std.size() && std::isfinite(cal->gain_std[k])) c->gain_std = cal->gain_std[k];
  if (cal && k < cal->sensing_axis_std.size() && std::isfinite(cal->sensing_axis_std[k]))
    c->orientation_std = cal->sensing_axis_std[k];
}

}  // namespace

std::vector<ExportChannel> export_channels(const PosesFile& poses, const Layout* layout) {
  std::vector<ExportChannel> out;
  for (size_t i = 0; i < poses.sensors.size(); ++i) {
    const PoseEstimate& e = poses.sensors[i];
    const std::string key = "sensors[" + std::to_string(i) + "]";
    const bool known = layout && layout->contains(e.id) && layout->ref(e.id).is_sensor();
    const SensorIndex si = known ? layout->ref(e.id).sensor() : SensorIndex(0);
    std::vector<Vec3d> axes = {Vec3d::UnitX(), Vec3d::UnitY(), Vec3d::UnitZ()};
    if (known) axes = layout->sensor(si).model.measure_axes;
    // A sensor without an estimate keeps its nominal pose, marked bad.
    const bool has_pose = e.ok() || (e.pose.position.allFinite() && e.pose.position.norm() > 0);
    if (!has_pose && !known)
      throw InputError(key + " (" + e.id + "): " + e.status_string() + ", without a pose; " +
                       (layout ? std::string("the layout given has no such sensor to take its nominal pose from")
                               : std::string("give the nominal layout to export its nominal pose (marked bad)")));
    const Pose p = has_pose ? e.pose : layout->sensor(si).pose;
    if (!Vec3d(p.position * 1e3).allFinite()) throw InputError(key + ".position: not finite (in mm)");
    if (!p.R.allFinite()) throw InputError(key + ".axes: not finite");
    for (size_t k = 0; k < axes.size(); ++k) {
      ExportChannel c;
      const int a = static_cast<int>(k);
      c.name = k < e.channels.size() ? e.channels[k]
               : known                ? layout->channel_name(si, a)
                                      : e.id + "-" + axis_label(axes[k], a);
      c.position = p.position;
      c.good = e.ok();
      c.sensor = e.id;
      c.status = e.status_string();
      // A sensor that is not ok has no estimate, so no std (NaN; "n/a" in the tables).
      c.position_std = e.ok() ? rms_std(e.covariance.block<3, 3>(0, 0).trace()) : kNaN;
      c.orientation_std = e.ok() ? rms_std(e.covariance.block<3, 3>(3, 3).trace()) : kNaN;
      const std::vector<double>& lg = known ? layout->sensor(si).gains : std::vector<double>{};
      fill_sensing(&c, e, p, axes[k], k < lg.size() ? lg[k] : 1.0, k, key);
      out.push_back(c);
    }
  }
  return out;
}

namespace {

// --- FIL / BIDS ---------------------------------------------------------------------------

std::string positions_table(const std::vector<ExportChannel>& ch) {
  std::ostringstream out;
  out << "name\tPx\tPy\tPz\tOx\tOy\tOz\n";
  for (const auto& c : ch) {
    out << c.name;
    for (int k = 0; k < 3; ++k) out << '\t' << format_number(c.position(k) * 1e3, "%.6f");
    for (int k = 0; k < 3; ++k) out << '\t' << format_number(c.direction(k), "%.9f");
    out << '\n';
  }
  return out.str();
}

// The BIDS data dictionary of the positions table: what each column is, in which unit.
Json positions_sidecar(const PosesFile& poses) {
  const std::string frame = " (layout frame '" + poses.frame + "', the MEG device frame)";
  Json j{{"name", {{"Description", "channel name, as in the recording's _channels.tsv"}}}};
  for (const std::string a : {"x", "y", "z"}) {
    j["P" + a] = {{"Description", a + " of the vapour-cell centre" + frame}, {"Units", "mm"}};
    j["O" + a] = {{"Description", a + " of the unit sensing axis (calibrated when estimated)" + frame}, {"Units", "n/a"}};
  }
  return j;
}

// The head coils' export names: NAS, LPA, RPA for the labelled ones, coil<k> (k from 1,
// in layout order) for the others, as MNE-BIDS writes HeadCoilCoordinates.
std::vector<std::pair<std::string, Vec3d>> named_head_coils(const PosesFile& poses) {
  std::vector<std::pair<std::string, Vec3d>> out;
  int k = 0;
  for (const auto& h : poses.head_coils) {
    ++k;
    if (!h.ok()) continue;
    const std::string name = h.label == Fiducial::kNasion ? "NAS"
                             : h.label == Fiducial::kLpa  ? "LPA"
                             : h.label == Fiducial::kRpa  ? "RPA"
                                                          : "coil" + std::to_string(k);
    out.emplace_back(name, h.position);
  }
  return out;
}

Json fil_coordsystem(const PosesFile& poses) {
  const std::string frame = "opmloc " + poses.method + " estimate in the layout frame '" + poses.frame + "'";
  Json cs{{"MEGCoordinateSystem", "Other"},
          {"MEGCoordinateUnits", "mm"},
          {"MEGCoordinateSystemDescription", frame + "; positions of the vapour-cell centres, orientations the sensing axes"}};
  Json fid = Json::object();
  for (const auto& [name, p] : named_head_coils(poses))
    if (name == "NAS" || name == "LPA" || name == "RPA") fid[name] = Json{p(0) * 1e3, p(1) * 1e3, p(2) * 1e3};
  if (fid.size() != 3) return cs;
  cs["HeadCoilCoordinates"] = fid;
  cs["HeadCoilCoordinateSystem"] = "Other";
  cs["HeadCoilCoordinateUnits"] = "mm";
  cs["HeadCoilCoordinateSystemDescription"] = frame + " (the MEG frame); head coils localized by the sensors";
  cs["AnatomicalLandmarkCoordinates"] = fid;
  cs["AnatomicalLandmarkCoordinateSystem"] = "Other";
  cs["AnatomicalLandmarkCoordinateUnits"] = "mm";
  cs["AnatomicalLandmarkCoordinateSystemDescription"] = frame + " (the MEG frame); the nasion, LPA and RPA head coils";
  if (poses.device_to_head) {
    Json T = Json::array();
    const SE3& D = *poses.device_to_head;
    for (int r = 0; r < 4; ++r)
      T.push_back(r < 3 ? Json{D.R(r, 0), D.R(r, 1), D.R(r, 2), D.t(r)} : Json{0.0, 0.0, 0.0, 1.0});
    cs["DeviceToHeadTransform"] = T;  // extension: the Neuromag head frame, m
  }
  return cs;
}

struct FilPaths {
  std::string positions, sidecar, channels, coordsystem;
};

// A recording's own BIDS files (an export never writes them): refused as an output name.
void refuse_recording_file(const std::string& output, const char* hint) {
  const std::string name = file_name(output);
  for (const char* own : {"_channels.tsv", "_meg.json", "_meg.bin", "_events.tsv", "_scans.tsv"})
    if (ends_with(name, own))
      throw InputError("output: \"" + output + "\" is the recording's own " + own + ", which an export never writes; " +
                       hint);
}

// <root>_positions.tsv, or a bare BIDS root (no extension): the files beside each other.
FilPaths fil_paths(const std::string& output) {
  const std::string name = file_name(output);
  std::string root;
  if (ends_with(name, "_positions.tsv")) {
    root = output.substr(0, output.size() - std::string("_positions.tsv").size());
  } else {
    refuse_recording_file(output, "name the export <root>_positions.tsv");
    if (name.empty() || fs::path(name).has_extension())
      throw InputError("output: expected a name ending in _positions.tsv (the FIL/BIDS positions table, or a BIDS root "
                       "without extension), got \"" + output + "\"");
    if (ends_with(name, "_meg"))
      throw InputError("output: \"" + output + "\" ends in _meg; the recording's root is \"" +
                       output.substr(0, output.size() - 4) + "\": name the export " +
                       file_name(output.substr(0, output.size() - 4)) + "_positions.tsv");
    root = output;
  }
  return {root + "_positions.tsv", root + "_positions.json", root + "_channels.tsv", root + "_coordsystem.json"};
}

bool is_file(const std::string& path) {
  std::error_code ec;
  return fs::exists(path, ec) && !ec;
}

// The channels opmloc's rows name must be the recording's (MNE's read_raw_fil stops on a
// position row whose channel its _channels.tsv does not list; a row added to the
// recording's table would shift every sample of its _meg.bin).
void check_names_in(const TsvTable& t, const std::vector<ExportChannel>& ch, const std::string& path) {
  const int name = t.column("name");
  if (name < 0) throw InputError(path + ": no \"name\" column");
  std::set<std::string> have;
  for (const auto& r : t.rows) have.insert(r[name]);
  for (const auto& c : ch)
    if (!have.count(c.name))
      throw InputError(path + ": has no channel \"" + c.name + "\" (the export's channel names must be the recording's: " +
                       "give the layout with the recording's channel names)");
}

// opmloc's columns in a channels table: pos_std_mm, ori_std_deg, gain (added when
// missing, "n/a" in the rows of other channels) and the status of not-ok sensors (bad,
// status_description "opmloc: sensor <status>"; a status opmloc did not set is never
// turned good). Every other cell as it was.
void update_channels_table(TsvTable* t, const std::vector<ExportChannel>& ch) {
  const int name = t->column("name");
  const bool had_status = t->column("status") >= 0;
  const int st = t->add_column("status", "n/a"), sd = t->add_column("status_description", "n/a");
  const int ps = t->add_column("pos_std_mm", "n/a"), os = t->add_column("ori_std_deg", "n/a");
  const int g = t->add_column("gain", "n/a");
  std::map<std::string, size_t> row_of;
  for (size_t r = 0; r < t->rows.size(); ++r) row_of.emplace(t->rows[r][name], r);
  for (const auto& c : ch) {
    std::vector<std::string>& row = t->rows[row_of.at(c.name)];
    row[ps] = std::isfinite(c.position_std) ? format_number(c.position_std * 1e3, "%.6f") : "n/a";
    row[os] = std::isfinite(c.orientation_std) ? format_number(c.orientation_std * 180 / kPi, "%.6f") : "n/a";
    row[g] = format_number(c.gain, "%.8f");
    if (!c.good) {
      row[st] = "bad";
      row[sd] = "opmloc: sensor " + c.status;
    } else if (!had_status || row[sd].rfind("opmloc: ", 0) == 0) {
      row[st] = "good";
      row[sd] = "n/a";
    }
  }
}

TsvTable new_channels_table(const std::vector<ExportChannel>& ch) {
  TsvTable t;
  t.header = {"name", "type", "units", "status", "status_description"};
  for (const auto& c : ch) t.rows.push_back({c.name, "MEGMAG", "fT", "good", "n/a"});
  return t;
}

// An existing _coordsystem.json is opmloc's own only when opmloc wrote it.
bool written_by_opmloc(const std::string& path) {
  try {
    const Json j = Json::parse(read_file(path));
    return j.is_object() && j.contains("MEGCoordinateSystemDescription") &&
           j["MEGCoordinateSystemDescription"].is_string() &&
           j["MEGCoordinateSystemDescription"].get<std::string>().rfind("opmloc ", 0) == 0;
  } catch (const std::exception&) {
    return false;
  }
}

ExportResult export_fil(const PosesFile& poses, const std::vector<ExportChannel>& ch, const ExportOptions& o) {
  const FilPaths f = fil_paths(o.output);
  ExportResult res;
  // Every check before the first write: an error leaves every file as it was.
  // An input the command was given (a --layout or --poses that is one of these files) stays
  // one; a file this function reads only to check it is released below to be replaced.
  const bool channels_given = is_noted_input(f.channels), coordsystem_given = is_noted_input(f.coordsystem);
  const bool beside = is_file(f.channels);
  TsvTable table = beside ? parse_tsv(read_file(f.channels), f.channels) : new_channels_table(ch);
  check_names_in(table, ch, f.channels);
  const Json sys = fil_coordsystem(poses);
  const bool own_cs = is_file(f.coordsystem) && written_by_opmloc(f.coordsystem);
  if (is_file(f.coordsystem) && !own_cs)
    throw InputError(f.coordsystem + ": exists and opmloc did not write it (the recording's own); an export never "
                     "rewrites it: move it or export elsewhere");
  if (own_cs && !coordsystem_given) release_input(f.coordsystem);  // an earlier export's, replaced
  if (o.update_channels && !channels_given) release_input(f.channels);  // replaced at the user's request
  // Every target checked before the first write; beside a positions table going to a
  // device, the other files must be regular (a FIFO or a full device would fail midway).
  refuse_unwritable(f.positions);
  for (const std::string* out : {&f.sidecar, &f.coordsystem}) refuse_unwritable(*out, true);
  if (o.update_channels) refuse_unwritable(f.channels, true);
  write_text_file(f.positions, positions_table(ch));
  write_json_file(f.sidecar, positions_sidecar(poses));
  res.written = {f.positions, f.sidecar};
  if (o.update_channels) {
    update_channels_table(&table, ch);  // every row and column kept
    write_text_file(f.channels, table.str());
    res.written.push_back(f.channels);
  } else if (beside) {
    res.kept_channels = f.channels;
  }
  // MNE's read_raw_fil reads HeadCoilCoordinates from any coordsystem.json it finds:
  // without the three fiducials no file (and none left from an earlier export).
  if (sys.contains("HeadCoilCoordinates")) {
    write_json_file(f.coordsystem, sys);
    res.written.push_back(f.coordsystem);
  } else if (own_cs) {
    std::error_code ec;
    if (!fs::remove(f.coordsystem, ec) || ec)
      throw InputError(f.coordsystem + ": an earlier export's head frame, which these poses do not have, cannot be removed");
  }
  return res;
}

// --- FieldTrip ------------------------------------------------------------------------------

Eigen::MatrixXd rows_of(const std::vector<Vec3d>& v) {
  Eigen::MatrixXd m(v.size(), 3);
  for (size_t i = 0; i < v.size(); ++i) m.row(i) = v[i].transpose();
  return m;
}

MatValue fieldtrip_fid(const PosesFile& poses, const SE3& T, const std::string& coordsys) {
  std::vector<Vec3d> pos;
  std::vector<std::string> label;
  for (const auto& [name, p] : named_head_coils(poses)) {
    pos.push_back(T.R * p + T.t);
    label.push_back(name);
  }
  // Fiducials as FieldTrip's headshape keeps them: fid.pos (K x 3), fid.label (K x 1).
  return MatValue::structure({{"pos", MatValue::matrix(rows_of(pos))},
                              {"label", MatValue::cellstr(label)},
                              {"unit", MatValue::text("m")},
                              {"coordsys", MatValue::text(coordsys)}});
}

void write_fieldtrip_mat(const std::string& path, const std::vector<ExportChannel>& ch, const PosesFile& poses,
                         bool head_frame) {
  const int n = static_cast<int>(ch.size());
  const SE3 T = head_frame ? *poses.device_to_head : SE3{};
  const std::string coordsys = head_frame ? "neuromag" : "dewar";
  std::vector<Vec3d> pos, ori;
  Eigen::MatrixXd pstd(n, 1), ostd(n, 1), gstd(n, 1), tra = Eigen::MatrixXd::Zero(n, n);
  std::vector<std::string> label, type(n, "megmag"), unit(n, "T"), status;
  for (int i = 0; i < n; ++i) {
    pos.push_back(T.R * ch[i].position + T.t);
    ori.push_back(T.R * ch[i].direction);
    label.push_back(ch[i].name);
    status.push_back(ch[i].good ? "good" : "bad: " + ch[i].status);
    pstd(i) = ch[i].position_std;
    ostd(i) = ch[i].orientation_std;
    gstd(i) = ch[i].gain_std;
    tra(i, i) = ch[i].gain;  // a channel reads gain x the field along its sensing axis
  }
  std::vector<std::pair<std::string, MatValue>> grad = {
      {"label", MatValue::cellstr(label)},      {"chanpos", MatValue::matrix(rows_of(pos))},
      {"chanori", MatValue::matrix(rows_of(ori))}, {"coilpos", MatValue::matrix(rows_of(pos))},
      {"coilori", MatValue::matrix(rows_of(ori))}, {"tra", MatValue::matrix(tra)},
      {"balance", MatValue::structure({{"current", MatValue::text("none")}})},
      {"type", MatValue::text("meg")},          {"unit", MatValue::text("m")},
      {"chantype", MatValue::cellstr(type)},    {"chanunit", MatValue::cellstr(unit)},
      {"coordsys", MatValue::text(coordsys)},   {"status", MatValue::cellstr(status)},
      {"pos_std", MatValue::matrix(pstd)},      {"ori_std", MatValue::matrix(ostd)},
      {"gain_std", MatValue::matrix(gstd)}};
  if (!named_head_coils(poses).empty()) grad.push_back({"fid", fieldtrip_fid(poses, T, coordsys)});
  std::vector<std::pair<std::string, MatValue>> vars = {{"grad", MatValue::structure(grad)}};
  if (poses.device_to_head) {
    Eigen::Matrix4d D = Eigen::Matrix4d::Identity();
    D.topLeftCorner<3, 3>() = poses.device_to_head->R;
    D.topRightCorner<3, 1>() = poses.device_to_head->t;
    vars.push_back({"device_to_head", MatValue::matrix(D)});  // Neuromag head frame, m
  }
  write_mat_file(path, vars);
}

void check_extension(const std::string& output, const std::string& ext, const std::string& what) {
  if (!is_special_file(output) && !ends_with(output, ext))
    throw InputError("output: " + what + "; name it *" + ext + ", got \"" + output + "\"");
}

}  // namespace

namespace {

ExportResult write_fil(const PosesFile& poses, const std::vector<ExportChannel>& ch, const ExportOptions& o) {
  if (is_special_file(o.output)) {  // /dev/stdout, a FIFO, /dev/full: the table alone
    write_text_file(o.output, positions_table(ch));
    return ExportResult{{o.output}, "", {}};
  }
  return export_fil(poses, ch, o);
}

ExportResult write_spm(const PosesFile&, const std::vector<ExportChannel>& ch, const ExportOptions& o) {
  check_extension(o.output, ".tsv", "the spm format is the positions table (tab-separated text, spm_opm_create's S.positions)");
  refuse_recording_file(o.output, "name the positions table another way (e.g. <root>_positions.tsv)");
  write_text_file(o.output, positions_table(ch));
  return ExportResult{{o.output}, "", {}};
}

ExportResult write_fieldtrip(const PosesFile& poses, const std::vector<ExportChannel>& ch, const ExportOptions& o) {
  check_extension(o.output, ".mat", "the fieldtrip format is a MATLAB file holding grad");
  write_fieldtrip_mat(o.output, ch, poses, o.head_frame);
  return ExportResult{{o.output}, "", {}};
}

// One entry per format: a new format is one row (and its enum value).
struct FormatEntry {
  ExportFormat format;
  const char* name;
  ExportResult (*write)(const PosesFile&, const std::vector<ExportChannel>&, const ExportOptions&);
};
constexpr FormatEntry kFormats[] = {
    {ExportFormat::kFil, "fil", write_fil},
    {ExportFormat::kFieldTrip, "fieldtrip", write_fieldtrip},
    {ExportFormat::kSpm, "spm", write_spm},
};

const FormatEntry& entry_of(ExportFormat f) {
  for (const FormatEntry& e : kFormats)
    if (e.format == f) return e;
  throw InputError("format: unknown export format");
}

}  // namespace

const char* to_string(ExportFormat f) { return entry_of(f).name; }

ExportFormat export_format(const std::string& s, const std::string& what) {
  for (const FormatEntry& e : kFormats)
    if (s == e.name) return e.format;
  throw InputError(what + ": expected fil, fieldtrip or spm, got \"" + s + "\"");
}

void ExportOptions::validate() const {
  entry_of(format);
  if (head_frame && format != ExportFormat::kFieldTrip)
    throw InputError("frame: head coordinates are for fieldtrip only (FIL and SPM readers compute the head frame "
                     "from the _coordsystem.json head coils; their tables stay in the device frame)");
  if (update_channels && format != ExportFormat::kFil) throw InputError("update_channels: only with the fil format");
}

ExportResult export_poses(const PosesFile& poses, const Layout* layout, const ExportOptions& o) {
  o.validate();
  if (o.head_frame && !poses.device_to_head)
    throw InputError("frame: the poses file has no device_to_head (it needs nasion, LPA and RPA head coils)");
  const std::vector<ExportChannel> ch = export_channels(poses, layout);
  ExportResult res = entry_of(o.format).write(poses, ch, o);
  res.bad_channels.clear();
  for (const auto& c : ch)
    if (!c.good) res.bad_channels.push_back(c.name);
  return res;
}

}  // namespace opmloc
