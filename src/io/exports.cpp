#include "io/exports.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <sstream>

#include "io/file_util.h"
#include "io/json_util.h"
#include "io/mat_file.h"

namespace opmloc {

namespace {

bool is_special_file(const std::string& path) {
  std::error_code ec;
  const auto st = std::filesystem::status(path, ec);
  return !ec && std::filesystem::exists(st) && !std::filesystem::is_regular_file(st) &&
         !std::filesystem::is_directory(st);
}

std::string with_suffix(const std::string& out, const std::string& from, const std::string& to) {
  if (out.size() >= from.size() && out.compare(out.size() - from.size(), from.size(), from) == 0)
    return out.substr(0, out.size() - from.size()) + to;
  return out + to;
}

void write_positions_tsv(const std::string& path, const std::vector<ExportChannel>& ch) {
  std::ostringstream out;
  out << "name\tPx\tPy\tPz\tOx\tOy\tOz\n";
  for (const auto& c : ch) {
    out << c.name;
    for (int k = 0; k < 3; ++k) out << '\t' << format_number(c.position(k) * 1e3, "%.6f");
    for (int k = 0; k < 3; ++k) out << '\t' << format_number(c.direction(k), "%.9f");
    out << '\n';
  }
  write_text_file(path, out.str());
}

void write_channels_tsv(const std::string& path, const std::vector<ExportChannel>& ch) {
  std::ostringstream out;
  out << "name\ttype\tunits\tstatus\tstatus_description\tpos_std_mm\tori_std_deg\tgain\n";
  for (const auto& c : ch)
    out << c.name << "\tMEGMAG\tfT\t" << (c.good ? "good" : "bad") << '\t'
        << (c.good ? "n/a" : "opmloc: sensor " + c.status) << '\t' << format_number(c.position_std * 1e3, "%.6f") << '\t'
        << format_number(c.orientation_std * 180 / kPi, "%.6f") << '\t' << format_number(c.gain, "%.8f") << '\n';
  write_text_file(path, out.str());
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

void write_fieldtrip_mat(const std::string& path, const std::vector<ExportChannel>& ch, const PosesFile& poses) {
  const int n = static_cast<int>(ch.size());
  Eigen::MatrixXd pos(n, 3), ori(n, 3);
  Eigen::MatrixXd pstd(n, 1), ostd(n, 1);
  std::vector<std::string> label, type, unit, status;
  for (int i = 0; i < n; ++i) {
    pos.row(i) = ch[i].position.transpose();
    ori.row(i) = ch[i].direction.transpose();
    label.push_back(ch[i].name);
    type.push_back("megmag");
    unit.push_back("T");
    status.push_back(ch[i].good ? "good" : "bad: " + ch[i].status);
    pstd(i) = ch[i].position_std;
    ostd(i) = ch[i].orientation_std;
  }
  std::vector<std::pair<std::string, MatValue>> grad = {
      {"label", MatValue::cellstr(label)},        {"chanpos", MatValue::matrix(pos)},
      {"chanori", MatValue::matrix(ori)},         {"coilpos", MatValue::matrix(pos)},
      {"coilori", MatValue::matrix(ori)},         {"tra", MatValue::matrix(Eigen::MatrixXd::Identity(n, n))},
      {"unit", MatValue::text("m")},              {"chantype", MatValue::cellstr(type)},
      {"chanunit", MatValue::cellstr(unit)},      {"coordsys", MatValue::text(poses.frame)},
      {"status", MatValue::cellstr(status)},      {"pos_std", MatValue::matrix(pstd)},
      {"ori_std", MatValue::matrix(ostd)}};
  const auto coils = named_head_coils(poses);
  if (!coils.empty()) {
    // Fiducials as FieldTrip's headshape keeps them: fid.pos (K x 3), fid.label (K x 1).
    Eigen::MatrixXd fp(coils.size(), 3);
    std::vector<std::string> fl;
    for (size_t k = 0; k < coils.size(); ++k) {
      fp.row(k) = coils[k].second.transpose();
      fl.push_back(coils[k].first);
    }
    grad.push_back({"fid", MatValue::structure({{"pos", MatValue::matrix(fp)},
                                                {"label", MatValue::cellstr(fl)},
                                                {"unit", MatValue::text("m")},
                                                {"coordsys", MatValue::text(poses.frame)}})});
  }
  std::vector<std::pair<std::string, MatValue>> vars = {{"grad", MatValue::structure(grad)}};
  if (poses.device_to_head) {
    Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
    T.topLeftCorner<3, 3>() = poses.device_to_head->R;
    T.topRightCorner<3, 1>() = poses.device_to_head->t;
    vars.push_back({"device_to_head", MatValue::matrix(T)});  // Neuromag head frame, m
  }
  write_mat_file(path, vars);
}

}  // namespace

std::vector<ExportChannel> export_channels(const PosesFile& poses, const Layout* layout) {
  std::vector<ExportChannel> out;
  for (const auto& e : poses.sensors) {
    const bool known = layout && layout->contains(e.id) && layout->ref(e.id).is_sensor();
    const SensorIndex si = known ? layout->ref(e.id).sensor() : SensorIndex(0);
    std::vector<Vec3d> axes = {Vec3d::UnitX(), Vec3d::UnitY(), Vec3d::UnitZ()};
    if (known) axes = layout->sensor(si).model.measure_axes;
    // A sensor without an estimate keeps its nominal pose, marked bad.
    const bool has_pose = e.ok() || (e.pose.position.allFinite() && e.pose.position.norm() > 0);
    const Pose p = has_pose ? e.pose : known ? layout->sensor(si).pose : e.pose;
    for (size_t k = 0; k < axes.size(); ++k) {
      ExportChannel c;
      const int a = static_cast<int>(k);
      c.name = k < e.channels.size() ? e.channels[k]
               : known                ? layout->channel_name(si, a)
                                      : e.id + "-" + axis_label(axes[k], a);
      c.position = p.position;
      c.direction = (p.R * axes[k]).normalized();
      c.good = e.ok();
      c.status = e.status_string();
      c.position_std = std::sqrt(std::max(0.0, e.covariance.block<3, 3>(0, 0).trace() / 3));
      c.orientation_std = std::sqrt(std::max(0.0, e.covariance.block<3, 3>(3, 3).trace() / 3));
      if (e.calibration && k < e.calibration->gains.size()) c.gain = e.calibration->gains[k];
      out.push_back(c);
    }
  }
  return out;
}

std::vector<std::string> export_poses(const PosesFile& poses, const Layout* layout,
                                      const std::string& format, const std::string& output) {
  const std::vector<ExportChannel> ch = export_channels(poses, layout);
  if (format == "fil" && is_special_file(output)) {  // /dev/stdout, a FIFO, /dev/full: the table alone
    write_positions_tsv(output, ch);
    return {output};
  }
  if (format == "fil") {
    const std::string tsv = with_suffix(output, "_positions.tsv", "_positions.tsv");
    const std::string channels = with_suffix(tsv, "_positions.tsv", "_channels.tsv");
    const std::string cs = with_suffix(tsv, "_positions.tsv", "_coordsystem.json");
    write_positions_tsv(tsv, ch);
    write_channels_tsv(channels, ch);
    std::vector<std::string> written = {tsv, channels};
    // MNE's read_raw_fil reads HeadCoilCoordinates from any coordsystem.json it finds:
    // without the three fiducials, no file rather than one it stops on.
    const Json sys = fil_coordsystem(poses);
    if (sys.contains("HeadCoilCoordinates")) {
      write_json_file(cs, sys);
      written.push_back(cs);
    }
    return written;
  }
  if (format == "spm") {
    write_positions_tsv(output, ch);
    return {output};
  }
  if (format == "fieldtrip") {
    write_fieldtrip_mat(output, ch, poses);
    return {output};
  }
  throw InputError("--format: expected fil, fieldtrip or spm, got \"" + format + "\"");
}

}  // namespace opmloc
