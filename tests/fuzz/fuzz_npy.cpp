// NPY reader (a recording's samples.npy).
#include "acquisition/npy.h"
#include "fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace opmloc;
  return fuzz::guarded([&] {
    const NpyArray a = parse_npy(fuzz::bytes(data, size), "fuzz.npy");
    fuzz::require(a.data.size() == static_cast<size_t>(a.rows) * static_cast<size_t>(a.cols), "npy shape");
  });
}
