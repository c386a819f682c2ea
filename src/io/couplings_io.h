// opmloc/io/couplings_io.h — the `opmloc.couplings/1` file: measured n x m couplings of
// source -> receiver pairs, with optional per-entry sigma or full covariance (T, T^2),
// the optional quadrature component and what the demodulator learnt about each receiver.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>

#include "io/layout.h"

namespace opmloc {

struct Measurement {
  std::string source;
  std::string receiver;
  /// Resolved against a layout (parse_couplings, the simulators, a layout-aware
  /// demodulator); invalid until then. Estimators use these, not the strings.
  EmitterRef source_ref;
  SensorIndex receiver_ref;
  Eigen::MatrixXd coupling;  ///< n x m (T): rows receiver axes, columns source coils
  /// (n m) x (n m) covariance (T^2) over the row-major entries; empty when the file
  /// gave none (the estimators then use equal weights and scale by the residual).
  Eigen::MatrixXd covariance;
  bool diagonal = true;  ///< covariance is diagonal (written as sigma only; else sigma + covariance)
  Eigen::MatrixXd quadrature;  ///< n x m (T), 90 degrees behind the drive; may be empty
  std::vector<double> frequency;  ///< Hz, the drive frequency of each coil (column); may be empty
  bool resolved() const { return source_ref.index >= 0 && receiver_ref.valid(); }
};

struct CouplingSet {
  std::vector<Measurement> measurements;
  Json receivers = Json::object();  ///< per receiver id: demodulator estimates (delay_s, ...)
  /// Faults the acquisition saw (the demodulator's saturated / nonlinear channels), as
  /// the poses file's diagnostics; localize passes them on.
  Json diagnostics = Json::array();
};

/// Row-major flattening of an n x m matrix (the order of `covariance`).
Eigen::VectorXd flatten_row_major(const Eigen::MatrixXd& M);

/// Resolves every measurement's ids against the layout (throws InputError naming `what`).
void resolve(CouplingSet* set, const Layout& layout, const std::string& what);

/// Parses and validates against the layout: known ids, receiver a sensor, source !=
/// receiver, matrix shapes n x m of the models, finite values, sigma > 0, covariance
/// symmetric positive definite. Errors: InputError "file: measurements[i].key: reason".
CouplingSet parse_couplings(const Json& j, const std::string& file, const Layout& layout);
CouplingSet read_couplings(const std::string& path, const Layout& layout);

Json couplings_to_json(const CouplingSet& set);
void write_couplings(const std::string& path, const CouplingSet& set);

}  // namespace opmloc
