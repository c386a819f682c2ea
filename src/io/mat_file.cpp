#include "io/mat_file.h"

#include <matio.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>

#include "io/file_util.h"
#include "io/json_util.h"

namespace opmloc {

MatValue MatValue::matrix(const Eigen::MatrixXd& m) {
  MatValue v;
  v.kind_ = Kind::kMatrix;
  v.matrix_ = m;
  return v;
}

MatValue MatValue::text(const std::string& s) {
  MatValue v;
  v.kind_ = Kind::kText;
  v.strings_ = {s};
  return v;
}

MatValue MatValue::cellstr(const std::vector<std::string>& s) {
  MatValue v;
  v.kind_ = Kind::kCellstr;
  v.strings_ = s;
  return v;
}

MatValue MatValue::structure(std::vector<std::pair<std::string, MatValue>> fields) {
  MatValue v;
  v.kind_ = Kind::kStruct;
  v.fields_ = std::move(fields);
  return v;
}

namespace {

matvar_t* make_text(const char* name, const std::string& s) {
  size_t dims[2] = {1, s.size()};
  return Mat_VarCreate(name, MAT_C_CHAR, MAT_T_UTF8, 2, dims, const_cast<char*>(s.data()), 0);
}

// A new matio variable (owned by the caller, or by the struct / cell it is put in).
matvar_t* make_var(const char* name, const MatValue& v) {
  switch (v.kind()) {
    case MatValue::Kind::kMatrix: {
      size_t dims[2] = {static_cast<size_t>(v.numbers().rows()), static_cast<size_t>(v.numbers().cols())};
      // Eigen and MATLAB are both column-major; matio copies the data.
      return Mat_VarCreate(name, MAT_C_DOUBLE, MAT_T_DOUBLE, 2, dims, const_cast<double*>(v.numbers().data()), 0);
    }
    case MatValue::Kind::kText:
      return make_text(name, v.strings().front());
    case MatValue::Kind::kCellstr: {
      size_t dims[2] = {v.strings().size(), 1};
      matvar_t* c = Mat_VarCreate(name, MAT_C_CELL, MAT_T_CELL, 2, dims, nullptr, 0);
      for (size_t k = 0; c && k < v.strings().size(); ++k) Mat_VarSetCell(c, static_cast<int>(k), make_text(nullptr, v.strings()[k]));
      return c;
    }
    case MatValue::Kind::kStruct: {
      std::vector<const char*> names;
      for (const auto& f : v.fields()) names.push_back(f.first.c_str());
      size_t dims[2] = {1, 1};
      names.push_back(nullptr);  // the field list ends with a null
      matvar_t* s = Mat_VarCreateStruct2(name, 2, dims, names.data());
      for (const auto& f : v.fields())
        if (s) Mat_VarSetStructFieldByName(s, f.first.c_str(), 0, make_var(f.first.c_str(), f.second));
      return s;
    }
  }
  return nullptr;
}

}  // namespace

void write_mat_file(const std::string& path, const std::vector<std::pair<std::string, MatValue>>& variables) {
  // libmatio writes to a file name of its own: a private temporary file, whose bytes then
  // go through write_binary_file (atomic for a regular file, checked in place for a
  // device such as /dev/full, which a rename would replace).
  std::string tmp = (std::filesystem::temp_directory_path() / "opmloc-mat-XXXXXX").string();
  const int fd = ::mkstemp(tmp.data());
  if (fd < 0) throw InputError(path + ": cannot create a temporary file");
  ::close(fd);
  mat_t* mat = Mat_CreateVer(tmp.c_str(), "MATLAB 5.0 MAT-file, written by opmloc", MAT_FT_MAT5);
  if (!mat) {
    std::remove(tmp.c_str());
    throw InputError(path + ": cannot write the MAT file");
  }
  bool ok = true;
  for (const auto& [name, value] : variables) {
    matvar_t* var = make_var(name.c_str(), value);
    ok = ok && var && Mat_VarWrite(mat, var, MAT_COMPRESSION_NONE) == 0;
    Mat_VarFree(var);
  }
  Mat_Close(mat);
  std::string bytes;
  try {
    bytes = read_file(tmp);
  } catch (const InputError&) {
    ok = false;
  }
  std::remove(tmp.c_str());
  if (!ok) throw InputError(path + ": write failed (the MAT writer failed; no space in " +
                            std::filesystem::temp_directory_path().string() + "?)");
  write_binary_file(path, bytes);
}

}  // namespace opmloc
