// opmloc/io/option_checks.h — range checks for the fields of an Options struct, shared by
// every Options::validate(): bad configuration is an InputError "field: expected LO to HI,
// got V" (the field's name, never a flag: the CLI turns a leading option name into its
// flag). NaN and infinities never pass.
#pragma once

#include <cmath>
#include <cstdio>
#include <string>

#include "io/input_error.h"

namespace opmloc {

/// Whether LO itself is allowed.
enum class LowBound { kClosed, kOpen };

inline std::string option_number(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%g", v);
  return b;
}

/// lo <= v <= hi (lo < v with kOpen), v finite.
inline void check_range(double v, double lo, double hi, const char* field, LowBound low = LowBound::kClosed) {
  const bool above = low == LowBound::kOpen ? v > lo : v >= lo;
  if (std::isfinite(v) && above && v <= hi) return;
  const std::string range = low == LowBound::kOpen ? "more than " + option_number(lo) + " and at most " + option_number(hi)
                                                   : option_number(lo) + " to " + option_number(hi);
  throw InputError(std::string(field) + ": expected " + range + ", got " + option_number(v));
}

/// An integer count lo <= v <= hi.
inline void check_count(long v, long lo, long hi, const char* field) {
  if (v >= lo && v <= hi) return;
  throw InputError(std::string(field) + ": expected " + std::to_string(lo) + " to " + std::to_string(hi) + ", got " +
                   std::to_string(v));
}

}  // namespace opmloc
