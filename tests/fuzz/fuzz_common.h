// opmloc/tests/fuzz/fuzz_common.h — what every libFuzzer target shares.
//
// The contract under test: a parser given any bytes either returns a value that the next
// stage accepts, or throws InputError. Any other exception, a signal, or a sanitizer
// report (ASan, UBSan) is a finding; libFuzzer then writes the reproducer (crash-*) and
// stops. Run one target: build-fuzz/fuzz/fuzz_layout tests/fuzz/corpus/layout
// (scripts/fuzz.sh runs them all for a bounded time).
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "io/json_util.h"
#include "io/layout_json.h"
#include "io/layout.h"

namespace opmloc::fuzz {

/// The 8-sensor helmet of tests/data: the layout that couplings, schedules and
/// recordings are checked against.
inline const Layout& layout() {
  static const Layout L = read_layout(OPMLOC_SOURCE_DIR "/tests/data/mini8_nominal_layout.json");
  return L;
}

inline std::string bytes(const uint8_t* data, size_t size) { return std::string(reinterpret_cast<const char*>(data), size); }

/// Inputs accepted so far (replay_main reports it: the seeds must parse).
inline long accepted = 0;

/// Runs `f`; InputError is the expected answer to bad bytes, anything else aborts.
template <class F>
int guarded(F f) {
  try {
    f();
    ++accepted;
  } catch (const InputError&) {
  }
  return 0;
}

/// A property that must hold for accepted input (a round trip, a consumer).
inline void require(bool ok, const char* what) {
  if (!ok) {
    std::fprintf(stderr, "fuzz: property violated: %s\n", what);
    std::abort();
  }
}

/// Runs `f` on a value the library produced itself: it must not throw at all.
template <class F>
void must_accept(F f, const char* what) {
  try {
    f();
  } catch (const std::exception& e) {
    std::fprintf(stderr, "fuzz: %s rejected its own output: %s\n", what, e.what());
    std::abort();
  }
}

}  // namespace opmloc::fuzz
