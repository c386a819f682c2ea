// opmloc/io/big_endian.h — big-endian sample blocks (FIF and FIL/BIDS raw data) decoded
// into calibrated doubles at memory speed: a byte swap per sample in a loop the compiler
// vectorises, instead of byte-by-byte assembly behind a per-sample type switch (~10x;
// issue 25).
#pragma once

#include <cstdint>
#include <cstring>
#include <type_traits>

namespace opmloc {

/// One big-endian value of type T (int16_t, int32_t, float, double) as a double.
template <class T>
inline double be_value(const char* p) {
  using U = std::conditional_t<sizeof(T) == 2, uint16_t, std::conditional_t<sizeof(T) == 4, uint32_t, uint64_t>>;
  U u;
  std::memcpy(&u, p, sizeof(U));
  if constexpr (sizeof(U) == 2) u = __builtin_bswap16(u);
  else if constexpr (sizeof(U) == 4) u = __builtin_bswap32(u);
  else u = __builtin_bswap64(u);
  T v;
  std::memcpy(&v, &u, sizeof(T));
  return static_cast<double>(v);
}

/// ns samples x nch channels (sample-major) of big-endian T at src into out, channel c
/// multiplied by scale[c].
template <class T>
inline void decode_be_block(const char* src, long ns, size_t nch, const double* scale, double* out) {
  for (long s = 0; s < ns; ++s, src += nch * sizeof(T), out += nch)
    for (size_t c = 0; c < nch; ++c) out[c] = be_value<T>(src + c * sizeof(T)) * scale[c];
}

}  // namespace opmloc
