// opmloc/acquisition/emission_plan.h — the emission plan of a simulated acquisition:
// which source emits when, on which carriers and codes (the protocols of
// recording_simulator.h), or a given program (--schedule).
// Internal to the recording simulator (recording_simulator.cpp); not a public API.
#pragma once

#include <vector>

#include "acquisition/recording_simulator.h"

namespace opmloc {

struct SchedulePlan {
  std::vector<Span> spans;
  long samples = 0;  ///< the recording's length
};

/// The spans of `o` on `layout`: a given program, continuous fixed sources, or one span of
/// duration_per_source per source in source order, repeated to fill `duration`. Throws
/// InputError for what cannot be played (an unknown source, too short spans, ...).
SchedulePlan build_schedule(const Layout& layout, const RecordingSimOptions& o);

}  // namespace opmloc
