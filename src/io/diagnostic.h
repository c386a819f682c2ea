// opmloc/io/diagnostic.h — one detected fault (a swapped pair, a reversed coil, a dead
// axis, a moved sensor, an outlier, what the acquisition saw), typed: the diagnosis, the
// fault loop and the demodulator fill it; io/poses_io.h writes it (the poses file's
// "diagnostics", INTERFACES.md).
#pragma once

#include <string>
#include <vector>

#include "io/fault_kind.h"

namespace opmloc {

/// One detected fault with its evidence (test statistic against its threshold).
struct Diagnostic {
  FaultKind kind = FaultKind::kOther; ///< io/fault_kind.h: swapped, coil_polarity, ..., outlier
  std::vector<std::string> sensors;  ///< ids (a swap: the ids whose channels are exchanged)
  int coil = -1, axis = -1;          ///< where it applies
  double statistic = 0, threshold = 0;
  std::string evidence;              ///< one human-readable sentence
  bool repaired = false;
  std::string other_kind;            ///< the file's name of a kOther kind
  std::string kind_name() const { return kind == FaultKind::kOther ? other_kind : to_string(kind); }
};

}  // namespace opmloc
