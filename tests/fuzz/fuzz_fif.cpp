// FIF raw reader (FieldLine and MNE files): tags, blocks, buffers of every type.
#include "fuzz_common.h"
#include "io/fif_reader.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace opmloc;
  return fuzz::guarded([&] {
    const FifRaw f = parse_fif_raw(fuzz::bytes(data, size), "fuzz.fif");
    fuzz::require(f.data.size() == static_cast<size_t>(f.samples) * f.channels.size(), "fif shape");
  });
}
