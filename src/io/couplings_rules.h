// opmloc/io/couplings_rules.h — the acceptance rules of parse_couplings as predicates,
// shared by the JSON reader (which names the key of a failure) and the binary companion's
// reader (io/couplings_bin.h, which on any failure falls back to the JSON): one rule, one
// place, so the two readers cannot drift apart. Internal to src/io.
#pragma once

#include <string>

#include <Eigen/Core>

#include "io/couplings_io.h"

namespace opmloc::couplings_rules {

constexpr double kSymmetryTolerance = 1e-9;  // relative, of a given covariance
// A coupling is the field of a nominal drive at a magnetometer (T): far beyond 10 mT it
// is not a reading (an OPM saturates at nanotesla), and sigma likewise.
constexpr double kMaxCoupling = 1e-2;
// Below a yoctotesla a sigma is no magnetometer's either, and its information 1/sigma^2
// would overflow (a sigma of 1e-183 T squared is 0: fuzz finding).
constexpr double kMinSigma = 1e-24;

/// Resolves one measurement's ends against the layout; the reason it is invalid ("" when
/// fine), `*source_bad` telling which end the reason is about.
std::string resolve_one(Measurement* m, const Layout& layout, bool* source_bad);
/// The first entry (row-major) with |x| beyond `bound` or not a number: true and its place.
bool first_unbounded(const Eigen::MatrixXd& M, double bound, int* row, int* col);
/// A drive frequency in [0, 1e5] Hz.
inline bool frequency_ok(double f) { return f >= 0 && f <= 1e5; }
/// A sigma in [1e-24, 0.01] T.
inline bool sigma_ok(double s) { return s >= kMinSigma && s <= kMaxCoupling; }
/// Why a full covariance is refused (nullptr when accepted): not symmetric, not positive
/// definite, variances beyond (0.01 T)^2 or below (1e-24 T)^2.
const char* covariance_problem(const Eigen::MatrixXd& C);
/// The diagonal covariance of an n x m sigma (row-major order); may overflow to inf.
Eigen::MatrixXd covariance_of_sigma(const Eigen::MatrixXd& sigma);
/// The document-level values a file gives: receivers when an object, diagnostics when an
/// array (else the defaults stay).
/// The "receivers" object at c, typed (InputError naming c's path and the entry's key).
std::map<std::string, ReceiverEstimate> receivers_from_cursor(const JsonCursor& c);
void take_receivers(const JsonCursor& c, CouplingSet* set);
void take_diagnostics(const JsonCursor& c, CouplingSet* set);

}  // namespace opmloc::couplings_rules
