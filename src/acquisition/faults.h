// opmloc/acquisition/faults.h — ordinary hardware faults, for the simulators (the
// `simulate --faults` and `couplings --faults` syntax):
//   swap:A,B      the two sensors' cables exchanged: A's channels and drives are B's
//                 sensor's (label A reads and emits from B's place, and vice versa)
//   polarity:A/k  coil k of A wired reversed
//   dead-axis:A/k axis k of A reads noise only
//   dead-coil:A/k coil k of A never driven
//   move:A/Dmm    A slips by D mm along a random tangent of the scalp, half-way through
//                 the acquisition
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "io/json_util.h"
#include "io/layout.h"

namespace opmloc {

/// Hardware faults to inject (see the header comment).
struct FaultSpec {
  std::vector<std::pair<std::string, std::string>> swaps;
  std::vector<std::pair<std::string, int>> polarity, dead_axis, dead_coil;
  struct Move {
    std::string id;
    double distance = 0;  ///< m
    double time = -1;     ///< s (negative: half-way)
  };
  std::vector<Move> moves;
  bool empty() const {
    return swaps.empty() && polarity.empty() && dead_axis.empty() && dead_coil.empty() && moves.empty();
  }
};

/// Parses "swap:S003,S017 polarity:S008/1 dead-axis:S012/2 dead-coil:S021/1 move:S030/2mm"
/// (space- or semicolon-separated items); validates ids, coils and axes against the layout.
FaultSpec parse_faults(const std::vector<std::string>& items, const Layout& layout);
/// The faults as JSON (the recording's simulation.faults).
Json faults_to_json(const FaultSpec& f);

/// The physical array at time t (s): the truth with the faults applied (the move's
/// direction drawn from `seed`).
Layout apply_faults(Layout truth, const FaultSpec& faults, double t, std::uint64_t seed);

}  // namespace opmloc
