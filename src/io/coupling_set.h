// opmloc/io/coupling_set.h — measured couplings as the estimators see them: n x m
// couplings of source -> receiver pairs with their covariance (T, T^2), the optional
// quadrature and drive frequencies, what the demodulator estimated of each receiver's
// response, and the faults the acquisition saw. No JSON: the file form
// (`opmloc.couplings/1`) is io/couplings_io.h.
#pragma once

#include <map>
#include <set>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "io/diagnostic.h"
#include "io/layout.h"

namespace opmloc {

/// One receiver's response, as the demodulator estimated it (the couplings file's
/// "receivers.<id>", docs/INTERFACES.md; SI: s, Hz, Hz^-2).
struct ReceiverEstimate {
  double delay = 0, delay_std = 0;          ///< s: chain delay plus the receiver's own
  double common_delay = 0;                  ///< s: the part common to every receiver
  double bandwidth = 0, bandwidth_std = 0;  ///< Hz, the low-pass cut-off (0: none detected)
  /// Hz: no low-pass detected, yet none with a higher cut-off excluded (0: not given).
  double bandwidth_bound = 0;
  /// Hz^-2: std of the gain's curvature, already in the couplings' variances.
  double gain_curvature_std = 0;
  /// Hz^-2: prior std of the curvature of an undetected low-pass (not in the variances).
  double gain_curvature_bound = 0;
  double phase_chi2 = 0;
  int frequencies = 0;                      ///< distinct drive frequencies seen
  bool fits = true;                         ///< phases consistent with the response model
  std::string identified = "none";          ///< "bandwidth+delay", "delay (one frequency)", "none"
  /// Keys opmloc does not know, as the file gave them (a JSON object's text; "" none):
  /// written back unchanged, never read by the estimators.
  std::string extra;
  /// Known keys a file's entry did not give (its fields keep their defaults): not written
  /// back, so that a default is never passed on as an estimate. Empty from the demodulator.
  std::set<std::string> absent;
};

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
  /// Per receiver id: what the demodulator estimated of its response.
  std::map<std::string, ReceiverEstimate> receivers;
  /// Faults the acquisition saw (the demodulator's saturated / nonlinear channels);
  /// localize passes them on into the poses file.
  std::vector<Diagnostic> diagnostics;
};

/// Row-major flattening of an n x m matrix (the order of `covariance`).
Eigen::VectorXd flatten_row_major(const Eigen::MatrixXd& M);

/// Resolves every measurement's ids against the layout (throws InputError naming `what`).
void resolve(CouplingSet* set, const Layout& layout, const std::string& what);

}  // namespace opmloc
