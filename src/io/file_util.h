// opmloc/io/file_util.h — writing output files so that nothing the user had is lost:
// every output is written to a temporary file in the same directory, every write and the
// close are checked, and only then is it renamed over the target (atomic on POSIX). A
// failure (full disk, a file-size limit, a missing directory) leaves the old file as it
// was and throws InputError "path: reason".
#pragma once

#include <cstdint>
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

/// Reads exactly `bytes` bytes of a file from `offset` into dst (a large array read in
/// place, no copy); InputError "path: truncated ..." when the file is shorter.
void read_file_range(const std::string& path, long long offset, char* dst, size_t bytes);

/// Asks the kernel for transparent huge pages on the 2 MB-aligned interior of a large
/// buffer before it is first touched (a 78 MB sample array: 40 faults instead of 19,000).
/// A hint only: nothing happens where the kernel does not offer them.
void advise_huge_pages(void* p, size_t bytes);
/// A vector or string resized to n (value-initialised), huge pages asked for first when
/// it grows: page faults are what large buffers cost most on a virtual machine.
template <class Container>
void resize_large(Container* v, size_t n) {
  if (v->capacity() < n) {
    Container().swap(*v);
    v->reserve(n);
    advise_huge_pages(v->data(), n * sizeof(*v->data()));
  }
  v->resize(n);
}

/// A 64-bit hash of a byte string for tying files together (a stale companion, samples
/// that are not the sidecar's): four interleaved FNV-style lanes over 64-bit words, so it
/// runs at memory speed (~8 bytes per cycle) where byte-wise FNV-1a is a serial chain
/// of multiplies. Not cryptographic. 16 hex digits: content_hash_hex.
uint64_t content_hash64(const void* data, size_t bytes);
std::string content_hash_hex(const void* data, size_t bytes);

/// Throws InputError when `output` names the same file as one of `inputs` (after
/// resolving links), or lies inside an input directory.
void refuse_overwriting_inputs(const std::string& output, const std::vector<std::string>& inputs,
                               const std::string& what);
/// True when two names are one file: the same path once links and ".." are resolved (the
/// file need not exist yet), or the same existing file.
bool same_path(const std::string& a, const std::string& b);
/// Whether s ends with tail (a file name's suffix).
bool ends_with(const std::string& s, const std::string& tail);

/// printf-style formatting into a std::string of whatever length it needs (no fixed
/// buffers: a 1e308 printed with %f or a 256-character id is never cut).
std::string strformat(const char* fmt, ...) __attribute__((format(printf, 1, 2)));

/// printf-style formatting of one number (strformat with one double).
std::string format_number(double v, const char* fmt);

}  // namespace opmloc
