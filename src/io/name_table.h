// opmloc/io/name_table.h — an enum's names as they appear in files, one table per enum
// (fault kinds, sample flags, ...): both directions looked up in the same table, so a
// name cannot be written one way and read another.
#pragma once

#include <cstddef>
#include <string>
#include <utility>

namespace opmloc {

template <class E>
using NameEntry = std::pair<E, const char*>;

/// The name of `value` in `table`, or `fallback` when it has none.
template <class E, size_t N>
const char* name_in(const NameEntry<E> (&table)[N], E value, const char* fallback) {
  for (const auto& [k, name] : table)
    if (k == value) return name;
  return fallback;
}

/// The value named `name` in `table`, or `fallback` when none is.
template <class E, size_t N>
E value_in(const NameEntry<E> (&table)[N], const std::string& name, E fallback) {
  for (const auto& [k, n] : table)
    if (name == n) return k;
  return fallback;
}

}  // namespace opmloc
