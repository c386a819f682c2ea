// Couplings parser (opmloc.couplings/1) against the mini8 layout (ids resolved, shapes
// and noise models checked: what the measurement graph then trusts).
#include "fuzz_common.h"
#include "io/couplings_io.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace opmloc;
  return fuzz::guarded([&] {
    const CouplingSet c = parse_couplings(parse_json_text(fuzz::bytes(data, size), "fuzz.json"), "fuzz.json",
                                          fuzz::layout());
    fuzz::must_accept([&] {
      const CouplingSet r = parse_couplings(couplings_to_json(c), "round-trip", fuzz::layout());
      fuzz::require(r.measurements.size() == c.measurements.size(), "couplings round trip");
    }, "parse_couplings");
  });
}
