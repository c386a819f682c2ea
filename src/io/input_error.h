// opmloc/io/input_error.h — the one exception type for bad input (a file, a key, a
// value the user gave): the CLI prints what() on one line and exits 2; the Python
// bindings raise opmloc.InputError. Its own header, so that code which only validates
// (options, losses) does not pull in the JSON layer.
#pragma once

#include <stdexcept>

namespace opmloc {

/// Bad input from the user (file, key, reason). The CLI prints what() and exits 2.
class InputError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

}  // namespace opmloc
