// The couplings' binary companion (io/couplings_bin.h) against the mini8 layout: any
// payload, framed with a header that matches it (so the decoder itself meets the bytes,
// not just the hash check), is either refused (read_couplings then parses the JSON) or a
// set that the JSON reader accepts, value for value, once written as its JSON.
#include "fuzz_common.h"
#include "io/couplings_bin.h"
#include "io/couplings_fast.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace opmloc;
  return fuzz::guarded([&] {
    const std::string payload = fuzz::bytes(data, size);
    const std::optional<CouplingSet> c =
        couplings_from_bin(couplings_bin_header(payload, "") + payload, "", fuzz::layout());
    if (!c) throw InputError("companion refused");
    fuzz::must_accept([&] {
      const CouplingSet r = parse_couplings(parse_json_text(couplings_text(*c, "rt"), "rt"), "rt", fuzz::layout());
      fuzz::require(r.measurements.size() == c->measurements.size(), "companion round trip");
      for (size_t i = 0; i < r.measurements.size(); ++i)
        fuzz::require(r.measurements[i].coupling == c->measurements[i].coupling &&
                      r.measurements[i].covariance == c->measurements[i].covariance,
                      "companion round trip values");
    }, "couplings_from_bin");
  });
}
