#include "io/json_util.h"

#include <cstdio>

#include "io/file_util.h"

#include <cmath>
#include <fstream>
#include <sstream>

namespace opmloc {

Json read_json_file(const std::string& path) { return parse_json_text(read_file(path), path); }

Json parse_json_text(const std::string& text, const std::string& path) {
  try {
    return Json::parse(text);
  } catch (const Json::out_of_range& e) {  // e.g. a number that overflows a double
    std::string what = e.what();
    const auto pos = what.find("] ");
    if (pos != std::string::npos) what = what.substr(pos + 2);
    throw InputError(path + ": not valid JSON: " + what);
  } catch (const Json::parse_error& e) {
    std::string what = e.what();
    // nlohmann's message: "[json.exception.parse_error.101] parse error at line 1, ..."
    const auto pos = what.find("] ");
    if (pos != std::string::npos) what = what.substr(pos + 2);
    // Python's json.dump writes NaN and Infinity, which JSON does not have.
    const size_t at = e.byte > 0 ? e.byte - 1 : 0;
    const size_t from = text.find_last_of(",:[ \t\r\n", at == 0 ? 0 : at);
    const std::string token = text.substr(from == std::string::npos ? 0 : from + 1, 9);
    for (const char* bad : {"NaN", "Infinity", "-Infinity"})
      if (token.rfind(bad, 0) == 0) what += " (JSON has no NaN or Infinity: a value that is not a finite number is refused)";
    throw InputError(path + ": not valid JSON: " + what);
  }
}

namespace {
// The key path of the first non-finite number in j ("" when none): JSON has no NaN, and
// a null where a number belongs is a silently wrong output.
std::string first_non_finite(const Json& j, const std::string& at) {
  if (j.is_number_float()) return std::isfinite(j.get<double>()) ? "" : (at.empty() ? "(root)" : at);
  if (j.is_array())
    for (size_t k = 0; k < j.size(); ++k) {
      const std::string p = first_non_finite(j[k], at + "[" + std::to_string(k) + "]");
      if (!p.empty()) return p;
    }
  if (j.is_object())
    for (auto it = j.begin(); it != j.end(); ++it) {
      const std::string p = first_non_finite(it.value(), at.empty() ? it.key() : at + "." + it.key());
      if (!p.empty()) return p;
    }
  return "";
}
}  // namespace

void write_json_file(const std::string& path, const Json& j, int indent) {
  const std::string bad = first_non_finite(j, "");
  if (!bad.empty()) throw InputError(path + ": " + bad + ": the result is not finite; nothing written");
  write_text_file(path, j.dump(indent) + "\n");
}

static std::string type_name(const Json& j) {
  if (j.is_null()) return "null";
  if (j.is_boolean()) return "a boolean";
  if (j.is_number()) return "a number";
  if (j.is_string()) return "a string";
  if (j.is_array()) return "an array";
  return "an object";
}

void JsonCursor::fail(const std::string& reason) const {
  throw InputError(file_ + ": " + (path_.empty() ? std::string("(top level)") : path_) +
                   ": " + reason);
}

bool JsonCursor::has(const std::string& key) const {
  return j_->is_object() && j_->contains(key);
}

JsonCursor JsonCursor::at(const std::string& key) const {
  if (!j_->is_object()) fail("expected an object, got " + type_name(*j_));
  const std::string p = path_.empty() ? key : path_ + "." + key;
  auto it = j_->find(key);
  if (it == j_->end()) {
    JsonCursor(*j_, file_, p).fail("missing required key");
  }
  return JsonCursor(*it, file_, p);
}

JsonCursor JsonCursor::at(size_t i) const {
  if (!j_->is_array()) fail("expected an array, got " + type_name(*j_));
  if (i >= j_->size()) fail("index " + std::to_string(i) + " out of range");
  return JsonCursor((*j_)[i], file_, path_ + "[" + std::to_string(i) + "]");
}

size_t JsonCursor::array_size() const {
  if (!j_->is_array()) fail("expected an array, got " + type_name(*j_));
  return j_->size();
}

size_t JsonCursor::array_size(size_t min, size_t max) const {
  const size_t n = array_size();
  if (n < min || n > max) {
    std::ostringstream os;
    os << "expected " << (min == max ? std::to_string(min)
                                     : std::to_string(min) + " to " + std::to_string(max))
       << " elements, got " << n;
    fail(os.str());
  }
  return n;
}

double JsonCursor::number() const {
  if (!j_->is_number()) fail("expected a number, got " + type_name(*j_));
  const double v = j_->get<double>();
  if (!std::isfinite(v)) fail("not a finite number");
  return v;
}

double JsonCursor::positive_number() const {
  const double v = number();
  if (!(v > 0.0)) fail("must be positive, got " + std::to_string(v));
  return v;
}

double JsonCursor::number_in(double lo, double hi, const char* unit, bool lo_open) const {
  const double v = number();
  if ((lo_open ? !(v > lo) : !(v >= lo)) || !(v <= hi)) {
    std::string buf;
    buf = strformat("%g %s is out of range %s%g, %g] %s", v, unit, lo_open ? "(" : "[", lo, hi, unit);
    fail(buf);
  }
  return v;
}

std::string JsonCursor::string() const {
  if (!j_->is_string()) fail("expected a string, got " + type_name(*j_));
  return j_->get<std::string>();
}

Vec3d JsonCursor::vec3() const {
  array_size(3, 3);
  return Vec3d(at(0).number(), at(1).number(), at(2).number());
}

std::vector<double> JsonCursor::numbers() const {
  const size_t n = array_size();
  std::vector<double> v(n);
  for (size_t i = 0; i < n; ++i) v[i] = at(i).number();
  return v;
}

Eigen::MatrixXd JsonCursor::matrix(int rows, int cols) const {
  array_size(rows, rows);
  Eigen::MatrixXd M(rows, cols);
  for (int r = 0; r < rows; ++r) {
    const JsonCursor row = at(r);
    row.array_size(cols, cols);
    for (int c = 0; c < cols; ++c) M(r, c) = row.at(c).number();
  }
  return M;
}

Json to_json(const Vec3d& v) { return Json::array({v(0), v(1), v(2)}); }

Json to_json(const Eigen::MatrixXd& M) {
  Json rows = Json::array();
  for (int r = 0; r < M.rows(); ++r) {
    Json row = Json::array();
    for (int c = 0; c < M.cols(); ++c) row.push_back(M(r, c));
    rows.push_back(row);
  }
  return rows;
}

}  // namespace opmloc
