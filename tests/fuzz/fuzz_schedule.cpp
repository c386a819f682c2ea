// Schedule parser (opmloc.schedule/1) against the mini8 layout, then its conversion to
// sample indices as demodulate does for a vendor file (1 kHz, 10 s).
#include "acquisition/recording.h"
#include "acquisition/schedule.h"
#include "fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace opmloc;
  return fuzz::guarded([&] {
    const ScheduleFile s = parse_schedule(parse_json_text(fuzz::bytes(data, size), "fuzz.json"), "fuzz.json",
                                          fuzz::layout());
    RecordingInfo info;
    info.sample_rate = 1000;
    info.samples = 10000;
    info.schedule = to_recording_schedule(s, fuzz::layout(), info.sample_rate, 0.0, info.samples, "fuzz.json");
    validate_recording(info, fuzz::layout(), "fuzz.json");
  });
}
