// Layout parser (opmloc.layout/1): any bytes -> a Layout or InputError; an accepted
// layout survives its own writer (layout_to_json) and parser unchanged in size.
#include "fuzz_common.h"
#include "io/layout_json.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace opmloc;
  return fuzz::guarded([&] {
    const Layout L = parse_layout(parse_json_text(fuzz::bytes(data, size), "fuzz.json"), "fuzz.json");
    fuzz::must_accept([&] {
      const Layout R = parse_layout(layout_to_json(L), "round-trip");
      fuzz::require(R.num_sensors() == L.num_sensors() && R.num_sources() == L.num_sources(), "layout round trip");
    }, "parse_layout");
  });
}
