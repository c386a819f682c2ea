// opmloc/diagnosis/absorbed_polarity.h — reversals that a calibrated solve absorbed.
//
// With `--calibrate gains|full`, a coil (measure axis) wired reversed can be explained as
// calibration: its moment (gain) scaled by about -1, or its direction turned by about
// 180 degrees. Either lies tens of prior standard deviations (the layout's tolerances)
// from the model, while the reversed wiring lies within them: the two are discrete
// hypotheses, and a turn beyond `absorbed_sigmas` of the prior is never accepted as
// calibration. Each channel whose estimated effective direction (scale sign included)
// is more than `absorbed_sigmas` from nominal and within it of the reversed direction
// is named (coil_polarity / axis_polarity); network/faults.h undoes it and solves again.
#pragma once

#include <vector>

#include "diagnosis/options.h"
#include "estimation/network_state.h"
#include "io/layout.h"
#include "io/poses.h"

namespace opmloc {

/// The reversals absorbed in the calibration of `x` (solved at `level` on `layout`).
std::vector<Diagnostic> absorbed_reversals(const Layout& layout, const NetworkState& x, CalibrationLevel level,
                                           const DiagnosisOptions& options);

}  // namespace opmloc
