// opmloc/acquisition/span_check.h — spans long enough for their carriers (issue 21).
//
// A drive demodulates only over whole carrier cycles after the chain settles. Two
// checks: (1) with fewer than `min_cycles` cycles of its carrier left once `settle`
// seconds after its start are left out, it is refused outright; (2) its in-phase and
// quadrature amplitudes must stay separable from what the demodulator fits with them in
// the span (the drift polynomial, the line harmonics, the span's other carriers): the
// variance inflation of each, (X^T X)^-1_jj (X^T X)_jj over the rows left once
// min(inflation_settle, a quarter of the drive) is left out (the demodulator settles for
// 6 time constants of the slowest low-pass plus the delay, at most a quarter of the
// shortest span), at most `max_inflation`. Measured on 64 sensors behind 100-200 Hz
// low-passes and a 1.2 ms delay (fdm, carriers from 18 Hz): 0.05 s per source holds
// 0.76 cycles; 0.07-0.075 s hold 1.1-1.2 cycles but inflate by 2e3-7e4 and localize with
// errors beyond 3 x their std while every sensor is ok; 0.078-0.1 s inflate by 6-270
// and stay within 2.4 x; the default protocols and plans by at most 2. (Three cycles
// would refuse the default tdm: 125 ms slots at 18 Hz.) The demodulator applies the same
// inflation bound to its own design (DemodOptions::max_carrier_inflation).
#pragma once

#include <string>

#include "acquisition/recording.h"

namespace opmloc {

struct SpanCheck {
  double settle = 8e-3;    ///< s left out after every drive's start
  double min_cycles = 1.0; ///< of the drive's carrier in what remains
  double inflation_settle = 20e-3;  ///< s, at most a quarter of the drive, for the inflation
  double max_inflation = 1000;      ///< of a carrier amplitude's variance
  int poly_degree = 3;              ///< the demodulator's drift polynomial (DemodOptions)
  int harmonics = 5;                ///< line harmonics fitted with it
};

/// The variance inflation of drive `d`'s in-phase and quadrature amplitudes (the larger)
/// by the other columns of its span `s` (module comment); 1: orthogonal.
double drive_inflation(const Span& s, const Drive& d, double sample_rate, double line_frequency,
                       const SpanCheck& check = {});

/// The first drive of `info`'s schedule holding too few carrier cycles, or whose
/// amplitudes the drift and line terms absorb, as a sentence naming the span, the carrier
/// and what it holds; empty when every drive is long enough.
std::string short_drive(const RecordingInfo& info, const SpanCheck& check = {});

}  // namespace opmloc
