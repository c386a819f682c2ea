// opmloc/acquisition/coupling_simulator.h — couplings of every ordered source->receiver
// pair of a layout taken as truth, optionally with white Gaussian noise: the
// coupling-level simulator that the tests and `opmloc couplings` use.
#pragma once

#include <cstdint>

#include "acquisition/faults.h"
#include "io/couplings_io.h"
#include "io/layout.h"
#include "physics/closed_loop.h"
#include "physics/coupling.h"

#include <memory>

namespace opmloc {

struct CouplingSimOptions {
  FieldModel model = FieldModel::kExact;
  double max_distance = 0.20;  ///< m, between cell centres (source and receiver)
  double noise_density = 0.0;  ///< T/sqrt(Hz); 0 = noise-free, no sigma written
  double window = 1.0;         ///< s; per-entry sigma = noise_density / sqrt(window)
  std::uint64_t seed = 1;
  /// Hardware faults (acquisition/faults.h): sources emit one after the other, `window`
  /// each, so a move (half-way by default) splits a sensor's emission from part of its
  /// receptions.
  FaultSpec faults;
  /// InputError "field: reason" for a value out of its range.
  void validate() const;
};

/// Sources: every sensor with coils and every fixed source; receivers: every sensor
/// with measuring axes, other than the source, within max_distance. Order: sources in
/// layout order (sensors, then fixed sources, then head coils), receivers in layout order.
CouplingSet simulate_couplings(const Layout& truth, const CouplingSimOptions& options);

/// The closed-loop network of a layout's sensors as described (null when no sensor runs
/// in closed loop).
std::unique_ptr<ClosedLoopNetwork> closed_loop_network(const Layout& layout, FieldModel model);

/// Exact (noise-free) coupling of one pair of elements of a layout, poses as given; a
/// receiver with a vapour cell averages over all its declared points (no far rule).
CouplingMatrix<double> element_coupling(const Element& src, const Element& rcv,
                                        FieldModel model);

}  // namespace opmloc
