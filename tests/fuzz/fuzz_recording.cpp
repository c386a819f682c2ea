// Recording sidecar (recording.json, opmloc.recording/1), then the checks against the
// layout that demodulate and track apply before any estimator runs.
#include "acquisition/recording_json.h"
#include "fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace opmloc;
  return fuzz::guarded([&] {
    const RecordingInfo r = recording_from_json(parse_json_text(fuzz::bytes(data, size), "fuzz.json"), "fuzz.json");
    validate_recording(r, fuzz::layout(), "fuzz.json");
    (void)simultaneous_spans(r);
  });
}
