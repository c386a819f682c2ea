// opmloc/acquisition/faults.h — ordinary hardware faults, for the simulators (the
// `simulate --faults` and `couplings --faults` syntax):
//   swap:A,B      the two sensors' cables exchanged: A's channels and drives are B's
//                 sensor's (label A reads and emits from B's place, and vice versa)
//   polarity:A/k  coil k of A wired reversed
//   dead-axis:A/k axis k of A reads noise only
//   dead-coil:A/k coil k of A never driven
//   move:A/Dmm    A slips by D mm along a random tangent of the scalp, half-way through
//                 the acquisition (move:A/Dmm@T: at T s; move:A/Dmm@emitted: right after
//                 A's own emission ends)
// and faults of the recorder, in the samples only (no flag says so, as in a vendor file):
//   flat-axis:A/k axis k of A reads exactly 0 (a dead channel, an unplugged cable)
//   clip:A/k/LnT  axis k of A clipped at +-L nT (a rail below or at the linear range)
#pragma once

#include <algorithm>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "io/fault_kind.h"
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
    double time = -1;     ///< s (kHalfWay, kAfterEmission: resolved by the simulator)
    static constexpr double kHalfWay = -1, kAfterEmission = -2;
  };
  std::vector<Move> moves;
  std::vector<std::pair<std::string, int>> flat_axis;  ///< reads exactly 0
  struct Clip {
    std::string id;
    int axis = 0;
    double level = 0;  ///< T
  };
  std::vector<Clip> clips;
  bool empty() const {
    return swaps.empty() && polarity.empty() && dead_axis.empty() && dead_coil.empty() && moves.empty() &&
           flat_axis.empty() && clips.empty();
  }
};

/// What the recorder does to one channel's samples (flat-axis, clip).
struct ChannelFault {
  bool flat = false;
  double clip = 0;  ///< T (0: none)
  double apply(double x) const { return flat ? 0.0 : clip > 0 ? std::clamp(x, -clip, clip) : x; }
};
/// Per channel of (sensor id, axis) `channels`, the recorder faults of `faults`.
std::vector<ChannelFault> channel_faults(const FaultSpec& faults,
                                         const std::vector<std::pair<std::string, int>>& channels);

/// Parses "swap:S003,S017 polarity:S008/1 dead-axis:S012/2 dead-coil:S021/1 move:S030/2mm"
/// (space- or semicolon-separated items); validates ids, coils and axes against the layout.
FaultSpec parse_faults(const std::vector<std::string>& items, const Layout& layout);
/// The faults as JSON (the recording's simulation.faults).
Json faults_to_json(const FaultSpec& f);

/// The physical array at time t (s): the truth with the faults applied (the move's
/// direction drawn from `seed`).
Layout apply_faults(Layout truth, const FaultSpec& faults, double t, std::uint64_t seed);

}  // namespace opmloc
