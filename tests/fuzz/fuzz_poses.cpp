// Poses parser (opmloc.poses/1), read by export, report and the Python bindings.
#include "fuzz_common.h"
#include "io/poses_io.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace opmloc;
  return fuzz::guarded([&] {
    const PosesFile p = parse_poses(parse_json_text(fuzz::bytes(data, size), "fuzz.json"), "fuzz.json");
    fuzz::must_accept([&] {
      const PosesFile r = parse_poses(poses_to_json(p), "round-trip");
      fuzz::require(r.sensors.size() == p.sensors.size(), "poses round trip");
    }, "parse_poses");
  });
}
