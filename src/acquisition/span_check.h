// opmloc/acquisition/span_check.h — spans long enough for their carriers (issue 21).
//
// A drive demodulates only over whole carrier cycles after the chain settles: with fewer
// than `min_cycles` cycles of its carrier left once `settle` seconds after its start are
// left out, its in-phase and quadrature amplitudes are no longer separable from the
// drift polynomial and the line terms, and the couplings come out with mm errors and
// sigmas that do not say so. Defaults: 1 cycle after 8 ms (a 1.2 ms chain delay plus 6
// time constants of a 150 Hz low-pass): fdm at 0.05 s per source (0.76 cycles of 18 Hz)
// is refused, 0.1 s (1.7) accepted; the default plans hold 2.1 (tdm, 0.5 s per source:
// 125 ms slots at 18 Hz) and 8.6 (fdm). (Three cycles would refuse the default tdm.)
#pragma once

#include <string>

#include "acquisition/recording.h"

namespace opmloc {

struct SpanCheck {
  double settle = 8e-3;    ///< s left out after every drive's start
  double min_cycles = 1.0; ///< of the drive's carrier in what remains
};

/// The first drive of `info`'s schedule holding too few carrier cycles, as a sentence
/// naming the span, the carrier and what it holds; empty when every drive is long enough.
std::string short_drive(const RecordingInfo& info, const SpanCheck& check = {});

}  // namespace opmloc
