// opmloc/io/file_util.h — writing output files so that nothing the user had is lost:
// every output is written to a temporary file in the same directory, every write and the
// close are checked, and only then is it renamed over the target (atomic on POSIX). A
// failure (full disk, a file-size limit, a missing directory) leaves the old file as it
// was and throws InputError "path: reason".
#pragma once

#include <string>
#include <vector>

namespace opmloc {

void write_text_file(const std::string& path, const std::string& content);
inline void write_binary_file(const std::string& path, const std::string& bytes) { write_text_file(path, bytes); }

/// Reads a whole file; InputError when it is missing, a directory, or unreadable.
std::string read_file(const std::string& path);

/// Throws InputError when `output` names the same file as one of `inputs` (after
/// resolving links), or lies inside an input directory.
void refuse_overwriting_inputs(const std::string& output, const std::vector<std::string>& inputs,
                               const std::string& what);

/// printf-style formatting of one number into a std::string (no fixed buffers).
std::string format_number(double v, const char* fmt);

}  // namespace opmloc
