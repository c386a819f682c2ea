// opmloc/io/file_util.h — writing output files so that nothing the user had is lost:
// every output is written to a temporary file in the same directory, every write and the
// close are checked, and only then is it renamed over the target (atomic on POSIX). A
// failure (full disk, a file-size limit, a missing directory) leaves the old file as it
// was and throws InputError "path: reason".
#pragma once

#include <string>
#include <string_view>
#include <vector>

namespace opmloc {

void write_text_file(const std::string& path, const std::string& content);
inline void write_binary_file(const std::string& path, const std::string& bytes) { write_text_file(path, bytes); }
/// The same, for content in several pieces (a header and a large array: no copy).
void write_file_parts(const std::string& path, const std::vector<std::string_view>& parts);

/// Reads a whole file; InputError when it is missing, a directory, or unreadable.
std::string read_file(const std::string& path);

/// Throws InputError when `output` names the same file as one of `inputs` (after
/// resolving links), or lies inside an input directory.
void refuse_overwriting_inputs(const std::string& output, const std::vector<std::string>& inputs,
                               const std::string& what);

/// printf-style formatting into a std::string of whatever length it needs (no fixed
/// buffers: a 1e308 printed with %f or a 256-character id is never cut).
std::string strformat(const char* fmt, ...) __attribute__((format(printf, 1, 2)));

/// printf-style formatting of one number (strformat with one double).
std::string format_number(double v, const char* fmt);

}  // namespace opmloc
