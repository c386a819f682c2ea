// opmloc/io/mat_file.h — MATLAB MAT files (level 5, what FieldTrip and SPM load) through
// libmatio: a tree of values (double matrices, char rows, cell columns of strings,
// scalar structs) built in C++ and written at once.
//
//   MatValue grad = MatValue::structure({{"label", MatValue::cellstr(names)},
//                                        {"chanpos", MatValue::matrix(P)}});
//   write_mat_file("grad.mat", {{"grad", grad}});
#pragma once

#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>

namespace opmloc {

class MatValue {
 public:
  static MatValue matrix(const Eigen::MatrixXd& m);
  static MatValue text(const std::string& s);
  static MatValue cellstr(const std::vector<std::string>& v);
  static MatValue structure(std::vector<std::pair<std::string, MatValue>> fields);

  enum class Kind { kMatrix, kText, kCellstr, kStruct };
  Kind kind() const { return kind_; }
  const Eigen::MatrixXd& numbers() const { return matrix_; }
  const std::vector<std::string>& strings() const { return strings_; }
  const std::vector<std::pair<std::string, MatValue>>& fields() const { return fields_; }

 private:
  Kind kind_ = Kind::kMatrix;
  Eigen::MatrixXd matrix_;
  std::vector<std::string> strings_;
  std::vector<std::pair<std::string, MatValue>> fields_;
};

/// Writes the named top-level variables (atomically). Throws InputError naming the path.
void write_mat_file(const std::string& path, const std::vector<std::pair<std::string, MatValue>>& variables);

}  // namespace opmloc
