// FIL/BIDS reader: the input holds the three files, `_channels.tsv`, `_meg.json` and
// `_meg.bin`, in that order, separated by the line "#-- next file --#".
#include "fuzz_common.h"
#include "io/fil_reader.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace opmloc;
  const std::string in = fuzz::bytes(data, size), sep = "\n#-- next file --#\n";
  const size_t a = in.find(sep);
  if (a == std::string::npos) return 0;
  const size_t b = in.find(sep, a + sep.size());
  if (b == std::string::npos) return 0;
  return fuzz::guarded([&] {
    const FilRaw f = parse_fil_raw(in.substr(b + sep.size()), in.substr(0, a), in.substr(a + sep.size(), b - a - sep.size()),
                                   "fuzz", size % 2 ? "double" : "single");
    fuzz::require(f.data.size() == static_cast<size_t>(f.samples) * f.names.size(), "fil shape");
  });
}
