#include "io/exports.h"

#include <cstdint>
#include <cstring>
#include <fstream>

namespace opmloc {

namespace {

std::string with_suffix(const std::string& out, const std::string& from, const std::string& to) {
  if (out.size() >= from.size() && out.compare(out.size() - from.size(), from.size(), from) == 0)
    return out.substr(0, out.size() - from.size()) + to;
  return out + to;
}

void write_positions_tsv(const std::string& path, const std::vector<ExportChannel>& ch) {
  std::ofstream out(path);
  if (!out) throw InputError(path + ": cannot open file for writing");
  out << "name\tPx\tPy\tPz\tOx\tOy\tOz\n";
  char buf[512];
  for (const auto& c : ch) {
    std::snprintf(buf, sizeof buf, "%s\t%.6f\t%.6f\t%.6f\t%.9f\t%.9f\t%.9f\n", c.name.c_str(),
                  c.position(0) * 1e3, c.position(1) * 1e3, c.position(2) * 1e3, c.direction(0),
                  c.direction(1), c.direction(2));
    out << buf;
  }
  if (!out) throw InputError(path + ": write failed");
}

// --- MATLAB level-5 MAT-file writer (just what a struct of doubles, chars and cells needs).
enum : uint32_t { miINT8 = 1, miUINT16 = 4, miINT32 = 5, miUINT32 = 6, miDOUBLE = 9, miMATRIX = 14 };
enum : uint32_t { mxCELL = 1, mxSTRUCT = 2, mxCHAR = 4, mxDOUBLE = 6 };

struct Buf {
  std::string b;
  void u32(uint32_t v) { b.append(reinterpret_cast<const char*>(&v), 4); }
  void i32(int32_t v) { b.append(reinterpret_cast<const char*>(&v), 4); }
  void pad() { b.append((8 - b.size() % 8) % 8, '\0'); }
  void element(uint32_t type, const void* data, size_t bytes) {
    u32(type);
    u32(static_cast<uint32_t>(bytes));
    b.append(static_cast<const char*>(data), bytes);
    pad();
  }
};

std::string matrix_header(uint32_t cls, int rows, int cols, const std::string& name) {
  Buf h;
  const uint32_t flags[2] = {cls, 0};
  h.element(miUINT32, flags, 8);
  const int32_t dims[2] = {rows, cols};
  h.element(miINT32, dims, 8);
  h.element(miINT8, name.data(), name.size());
  return h.b;
}

std::string wrap_matrix(const std::string& body) {
  Buf m;
  m.u32(miMATRIX);
  m.u32(static_cast<uint32_t>(body.size()));
  m.b += body;
  return m.b;
}

std::string mat_double(const Eigen::MatrixXd& M, const std::string& name = "") {
  Buf body;
  body.b = matrix_header(mxDOUBLE, static_cast<int>(M.rows()), static_cast<int>(M.cols()), name);
  body.element(miDOUBLE, M.data(), sizeof(double) * M.size());  // Eigen is column-major too
  return wrap_matrix(body.b);
}

std::string mat_char(const std::string& s, const std::string& name = "") {
  Buf body;
  body.b = matrix_header(mxCHAR, 1, static_cast<int>(s.size()), name);
  std::vector<uint16_t> u(s.begin(), s.end());
  body.element(miUINT16, u.data(), 2 * u.size());
  return wrap_matrix(body.b);
}

std::string mat_cellstr(const std::vector<std::string>& v, const std::string& name = "") {
  Buf body;
  body.b = matrix_header(mxCELL, static_cast<int>(v.size()), 1, name);
  for (const auto& s : v) body.b += mat_char(s);
  return wrap_matrix(body.b);
}

std::string mat_struct(const std::vector<std::pair<std::string, std::string>>& fields,
                       const std::string& name) {
  Buf body;
  body.b = matrix_header(mxSTRUCT, 1, 1, name);
  const int32_t len = 32;
  body.element(miINT32, &len, 4);
  std::string names;
  for (const auto& [f, _] : fields) {
    std::string n = f.substr(0, 31);
    n.resize(32, '\0');
    names += n;
  }
  body.element(miINT8, names.data(), names.size());
  for (const auto& [_, v] : fields) body.b += v;
  return wrap_matrix(body.b);
}

void write_fieldtrip_mat(const std::string& path, const std::vector<ExportChannel>& ch,
                         const std::string& frame) {
  const int n = static_cast<int>(ch.size());
  Eigen::MatrixXd pos(n, 3), ori(n, 3);
  std::vector<std::string> label, type, unit;
  for (int i = 0; i < n; ++i) {
    pos.row(i) = ch[i].position.transpose();
    ori.row(i) = ch[i].direction.transpose();
    label.push_back(ch[i].name);
    type.push_back("megmag");
    unit.push_back("T");
  }
  const std::string grad = mat_struct({{"label", mat_cellstr(label)},
                                       {"chanpos", mat_double(pos)},
                                       {"chanori", mat_double(ori)},
                                       {"coilpos", mat_double(pos)},
                                       {"coilori", mat_double(ori)},
                                       {"tra", mat_double(Eigen::MatrixXd::Identity(n, n))},
                                       {"unit", mat_char("m")},
                                       {"chantype", mat_cellstr(type)},
                                       {"chanunit", mat_cellstr(unit)},
                                       {"coordsys", mat_char(frame)}},
                                      "grad");
  std::string header = "MATLAB 5.0 MAT-file, written by opmloc (FieldTrip grad structure)";
  header.resize(116, ' ');
  header.append(8, '\0');  // subsystem data offset
  const uint16_t version = 0x0100;
  header.append(reinterpret_cast<const char*>(&version), 2);
  header += "IM";
  std::ofstream out(path, std::ios::binary);
  if (!out) throw InputError(path + ": cannot open file for writing");
  out << header << grad;
  if (!out) throw InputError(path + ": write failed");
}

}  // namespace

std::vector<ExportChannel> export_channels(const PosesFile& poses, const Layout* layout) {
  std::vector<ExportChannel> out;
  for (const auto& e : poses.sensors) {
    if (!e.ok()) continue;
    std::vector<Vec3d> axes = {Vec3d::UnitX(), Vec3d::UnitY(), Vec3d::UnitZ()};
    if (layout && layout->contains(e.id)) axes = layout->element(layout->ref(e.id)).model.measure_axes;
    for (size_t k = 0; k < axes.size(); ++k)
      out.push_back({e.id + "-" + axis_label(axes[k], static_cast<int>(k)), e.pose.position,
                     (e.pose.R * axes[k]).normalized()});
  }
  return out;
}

std::vector<std::string> export_poses(const PosesFile& poses, const Layout* layout,
                                      const std::string& format, const std::string& output) {
  const std::vector<ExportChannel> ch = export_channels(poses, layout);
  if (format == "fil") {
    const std::string tsv = with_suffix(output, "_positions.tsv", "_positions.tsv");
    const std::string cs = with_suffix(tsv, "_positions.tsv", "_coordsystem.json");
    write_positions_tsv(tsv, ch);
    write_json_file(cs, Json{{"MEGCoordinateSystem", "Other"},
                             {"MEGCoordinateUnits", "mm"},
                             {"MEGCoordinateSystemDescription",
                              "opmloc " + poses.method + " estimate in the layout frame '" + poses.frame +
                                  "'; positions of the vapour-cell centres, orientations the sensing axes"}});
    return {tsv, cs};
  }
  if (format == "spm") {
    write_positions_tsv(output, ch);
    return {output};
  }
  if (format == "fieldtrip") {
    write_fieldtrip_mat(output, ch, poses.frame);
    return {output};
  }
  throw InputError("--format: expected fil, fieldtrip or spm, got \"" + format + "\"");
}

}  // namespace opmloc
