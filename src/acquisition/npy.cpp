#include "acquisition/npy.h"

#include <cstdint>
#include <cstring>
#include <fstream>

#include "io/file_guard.h"
#include "io/file_util.h"
#include "io/json_util.h"

namespace opmloc {

void write_npy(const std::string& path, const double* data, long rows, long cols) {
  std::string header = "{'descr': '<f8', 'fortran_order': False, 'shape': (" +
                       std::to_string(rows) + ", " + std::to_string(cols) + "), }";
  // Magic (6) + version (2) + header length (2) + header, padded to a multiple of 64.
  const size_t unpadded = 10 + header.size() + 1;
  header.append((64 - unpadded % 64) % 64, ' ');
  header.push_back('\n');
  std::string head("\x93NUMPY\x01\x00", 8);
  const uint16_t len = static_cast<uint16_t>(header.size());
  head.push_back(static_cast<char>(len & 0xff));
  head.push_back(static_cast<char>(len >> 8));
  head += header;
  const std::string_view body(reinterpret_cast<const char*>(data), sizeof(double) * static_cast<size_t>(rows * cols));
  write_file_parts(path, {head, body});
}

namespace {
// 'shape': (D0, D1) in the header dictionary, spaces allowed: the two digit strings.
bool shape_2d(const std::string& h, std::string* d0, std::string* d1) {
  size_t i = h.find("'shape':");
  if (i == std::string::npos) return false;
  i += 8;
  auto spaces = [&] { while (i < h.size() && (h[i] == ' ' || h[i] == '\t')) ++i; };
  auto digits = [&](std::string* d) {
    const size_t b = i;
    while (i < h.size() && h[i] >= '0' && h[i] <= '9') ++i;
    *d = h.substr(b, i - b);
    return !d->empty();
  };
  auto expect = [&](char c) {
    spaces();
    if (i >= h.size() || h[i] != c) return false;
    ++i;
    spaces();
    return true;
  };
  return expect('(') && digits(d0) && expect(',') && digits(d1) && expect(')');
}

// A shape dimension: digits only, at most kMaxNpyDim (no std::stol overflow).
long npy_dim(const std::string& digits, const std::string& what) {
  if (digits.size() > 12) throw InputError(what + ": shape: dimension " + digits.substr(0, 16) + "... is too large");
  const long v = std::stol(digits);
  if (v > kMaxNpyDim) throw InputError(what + ": shape: dimension " + digits + " is too large");
  return v;
}
}  // namespace

namespace {
// The header: shape, and the offset of the data in `start`.
NpyArray parse_header(const std::string& bytes, const std::string& what, size_t* data_start) {
  if (bytes.size() < 10 || std::memcmp(bytes.data(), "\x93NUMPY", 6) != 0) throw InputError(what + ": not a .npy file");
  const auto u8 = [&](size_t k) { return static_cast<uint32_t>(static_cast<unsigned char>(bytes[k])); };
  const int major = static_cast<unsigned char>(bytes[6]);
  if (major < 1 || major > 3) throw InputError(what + ": unknown .npy version " + std::to_string(major));
  const size_t lenbytes = major == 1 ? 2 : 4;
  if (bytes.size() < 8 + lenbytes) throw InputError(what + ": truncated .npy header");
  uint32_t hlen = u8(8) | (u8(9) << 8);
  if (lenbytes == 4) hlen |= (u8(10) << 16) | (u8(11) << 24);
  if (hlen > (1u << 20)) throw InputError(what + ": implausible .npy header");
  const size_t start = 8 + lenbytes + hlen;
  if (bytes.size() < start) throw InputError(what + ": truncated .npy header");
  const std::string header = bytes.substr(8 + lenbytes, hlen);
  if (header.find("'<f8'") == std::string::npos)
    throw InputError(what + ": descr: expected little-endian float64 ('<f8')");
  if (header.find("'fortran_order': False") == std::string::npos)
    throw InputError(what + ": fortran_order: expected C order");
  std::string d0, d1;
  if (!shape_2d(header, &d0, &d1)) throw InputError(what + ": shape: expected a 2-D array");
  NpyArray a;
  a.rows = npy_dim(d0, what);
  a.cols = npy_dim(d1, what);
  *data_start = start;
  return a;
}
}  // namespace

NpyShape read_npy_shape(const std::string& path) {
  const std::string head = read_file_prefix(path, 12 + (1u << 20));
  size_t start = 0;
  const NpyArray a = parse_header(head, path, &start);
  NpyShape s{a.rows, a.cols, static_cast<long long>(start), file_size(path)};
  const long long need = s.data_offset + static_cast<long long>(a.rows) * a.cols * static_cast<long long>(sizeof(double));
  if (s.file_bytes >= 0 && s.file_bytes < need)
    throw InputError(path + ": truncated data (the header announces " + std::to_string(a.rows) + " x " +
                     std::to_string(a.cols) + " float64, the file has " + std::to_string(s.file_bytes) + " bytes)");
  return s;
}

NpyArray parse_npy(const std::string& bytes, const std::string& what) {
  size_t start = 0;
  NpyArray a = parse_header(bytes, what, &start);
  const size_t n = static_cast<size_t>(a.rows) * static_cast<size_t>(a.cols);  // < 2^62: no overflow
  if ((bytes.size() - start) / sizeof(double) < n)
    throw InputError(what + ": truncated data (expected " + std::to_string(a.rows) + " x " + std::to_string(a.cols) +
                     " float64, the file holds " + std::to_string((bytes.size() - start) / sizeof(double)) + ")");
  a.data.resize(n);
  if (n) std::memcpy(a.data.data(), bytes.data() + start, n * sizeof(double));
  return a;
}

// The header, then the data read in place into the array (no copy of the file).
NpyArray read_npy(const std::string& path) {
  const NpyShape shape = read_npy_shape(path);
  size_t start = 0;
  NpyArray a = parse_header(read_file_prefix(path, static_cast<size_t>(shape.data_offset)), path, &start);
  const size_t n = static_cast<size_t>(a.rows) * static_cast<size_t>(a.cols);
  resize_large(&a.data, n);
  if (n) read_file_range(path, shape.data_offset, reinterpret_cast<char*>(a.data.data()), n * sizeof(double));
  return a;
}

}  // namespace opmloc
