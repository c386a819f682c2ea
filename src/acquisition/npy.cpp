#include "acquisition/npy.h"

#include <cstdint>
#include <cstring>
#include <fstream>
#include <regex>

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

NpyArray read_npy(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path + ": cannot open file for reading");
  char magic[8];
  in.read(magic, 8);
  if (!in || std::memcmp(magic, "\x93NUMPY", 6) != 0) throw InputError(path + ": not a .npy file");
  uint32_t hlen = 0;
  if (magic[6] == 1) {
    unsigned char l[2];
    in.read(reinterpret_cast<char*>(l), 2);
    hlen = l[0] | (l[1] << 8);
  } else {
    unsigned char l[4];
    in.read(reinterpret_cast<char*>(l), 4);
    hlen = l[0] | (l[1] << 8) | (l[2] << 16) | (static_cast<uint32_t>(l[3]) << 24);
  }
  if (hlen > (1u << 20)) throw InputError(path + ": implausible .npy header");
  std::string header(hlen, '\0');
  in.read(header.data(), hlen);
  if (!in) throw InputError(path + ": truncated .npy header");
  if (header.find("'<f8'") == std::string::npos)
    throw InputError(path + ": descr: expected little-endian float64 ('<f8')");
  if (header.find("'fortran_order': False") == std::string::npos)
    throw InputError(path + ": fortran_order: expected C order");
  std::smatch m;
  if (!std::regex_search(header, m, std::regex(R"('shape':\s*\((\d+),\s*(\d+)\s*\))")))
    throw InputError(path + ": shape: expected a 2-D array");
  NpyArray a;
  a.rows = std::stol(m[1]);
  a.cols = std::stol(m[2]);
  a.data.resize(static_cast<size_t>(a.rows) * a.cols);
  in.read(reinterpret_cast<char*>(a.data.data()), static_cast<std::streamsize>(sizeof(double) * a.data.size()));
  if (!in) throw InputError(path + ": truncated data (expected " + std::to_string(a.rows) + " x " +
                            std::to_string(a.cols) + " float64)");
  return a;
}

}  // namespace opmloc
