// opmloc/io/json_util.h — reading JSON input with errors that name the file, the key
// and the reason, in one line: "layout.json: sensors[3].axes: not orthonormal (...)".
#pragma once

// The estimators, diagnosis, network and tracking are built with OPMLOC_NO_JSON: their
// model is typed (io/layout.h, io/coupling_set.h, io/poses.h); files are read in src/io.
#ifdef OPMLOC_NO_JSON
#error "JSON in a layer built without it (docs/architecture.md): use the typed model headers"
#endif

#include <stdexcept>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "io/input_error.h"
#include "physics/scalar.h"

namespace opmloc {

using Json = nlohmann::json;

/// Reads and parses a JSON file; throws InputError if it is missing or not JSON.
Json read_json_file(const std::string& path);
/// Parses JSON text; InputError "path: not valid JSON: ..." (also for numbers that overflow).
Json parse_json_text(const std::string& text, const std::string& path);

/// Writes JSON with full double precision; throws InputError if the file can't be
/// written.
void write_json_file(const std::string& path, const Json& j, int indent = 1);

/// A cursor over a JSON value that knows its file and key path, for error messages.
class JsonCursor {
 public:
  JsonCursor(const Json& j, std::string file, std::string path = "")
      : j_(&j), file_(std::move(file)), path_(std::move(path)) {}

  const Json& json() const { return *j_; }
  const std::string& path() const { return path_; }
  const std::string& file() const { return file_; }
  bool has(const std::string& key) const;
  JsonCursor at(const std::string& key) const;  ///< required key of an object
  JsonCursor at(size_t i) const;                ///< element of an array
  size_t array_size() const;                    ///< requires an array
  size_t array_size(size_t min, size_t max) const;

  [[noreturn]] void fail(const std::string& reason) const;

  double number() const;           ///< finite number
  double positive_number() const;  ///< finite, > 0
  /// finite, in [lo, hi] (`lo_open`: > lo); `unit` names the unit in the error: what a
  /// physical quantity may be, so that 1e308 is an input error, not a NaN downstream.
  double number_in(double lo, double hi, const char* unit, bool lo_open = false) const;
  std::string string() const;
  Vec3d vec3() const;
  std::vector<double> numbers() const;
  Eigen::MatrixXd matrix(int rows, int cols) const;  ///< array of `rows` arrays of `cols`

 private:
  const Json* j_;
  std::string file_;
  std::string path_;
};

/// Vec3 as a JSON array.
Json to_json(const Vec3d& v);
/// Matrix as an array of rows.
Json to_json(const Eigen::MatrixXd& M);

}  // namespace opmloc
