#include "io/file_util.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstdarg>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>

#include "io/json_util.h"

namespace opmloc {

namespace {
std::string reason() { return std::strerror(errno); }

// Every byte, retrying short writes; false on error (errno set).
bool write_all(int fd, const char* p, size_t n) {
  while (n > 0) {
    const ssize_t k = ::write(fd, p, n);
    if (k < 0) {
      if (errno == EINTR) continue;
      return false;
    }
    p += k;
    n -= static_cast<size_t>(k);
  }
  return true;
}
}  // namespace

void write_text_file(const std::string& path, const std::string& content) { write_file_parts(path, {content}); }

namespace {
bool write_parts(int fd, const std::vector<std::string_view>& parts) {
  for (const auto& p : parts)
    if (!write_all(fd, p.data(), p.size())) return false;
  return true;
}
}  // namespace

void write_file_parts(const std::string& path, const std::vector<std::string_view>& parts) {
  if (path.empty()) throw InputError("output: empty file name");
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) throw InputError(path + ": is a directory, not a file");
  const std::filesystem::path target(path);
  const std::filesystem::path dir = target.has_parent_path() ? target.parent_path() : std::filesystem::path(".");
  // Special files (/dev/null, /dev/full, a FIFO): written in place, checked, no rename.
  struct stat st;
  if (::stat(path.c_str(), &st) == 0 && !S_ISREG(st.st_mode)) {
    const int fd = ::open(path.c_str(), O_WRONLY);
    if (fd < 0) throw InputError(path + ": cannot open for writing: " + reason());
    const bool ok = write_parts(fd, parts);
    const int e = errno;
    if (::close(fd) != 0 || !ok) {
      errno = ok ? errno : e;
      throw InputError(path + ": write failed: " + reason());
    }
    return;
  }
  std::mt19937_64 rng(std::random_device{}());
  std::string name = ".";  // (built step by step: GCC 12 warns falsely on "." + string, -Wrestrict)
  name += target.filename().string();
  name += ".tmp";
  name += std::to_string(rng() % 1000000);
  const std::string tmp = (dir / name).string();
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL, 0644);
  if (fd < 0) throw InputError(path + ": cannot write in " + dir.string() + ": " + reason());
  const bool ok = write_parts(fd, parts);
  const int write_errno = errno;
  const bool closed = ::close(fd) == 0;
  if (!ok || !closed) {
    const std::string why = std::strerror(ok ? errno : write_errno);
    ::unlink(tmp.c_str());
    throw InputError(path + ": write failed (" + why + "); the previous file, if any, is unchanged");
  }
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    const std::string why = reason();
    ::unlink(tmp.c_str());
    throw InputError(path + ": cannot replace the file: " + why);
  }
}

std::string read_file(const std::string& path) {
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) throw InputError(path + ": is a directory, not a file");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path + ": cannot open file for reading");
  std::string s((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (in.bad()) throw InputError(path + ": read failed");
  return s;
}

void refuse_overwriting_inputs(const std::string& output, const std::vector<std::string>& inputs,
                               const std::string& what) {
  namespace fs = std::filesystem;
  std::error_code ec;
  const fs::path out = fs::weakly_canonical(fs::absolute(output, ec), ec);
  for (const auto& in : inputs) {
    if (in.empty()) continue;
    const fs::path p = fs::weakly_canonical(fs::absolute(in, ec), ec);
    if (ec) continue;
    if (out == p) throw InputError(what + ": " + output + " is also an input; refusing to overwrite it");
    if (fs::is_directory(p, ec)) {
      const auto rel = out.lexically_relative(p);
      if (!rel.empty() && *rel.begin() != "..")
        throw InputError(what + ": " + output + " lies inside the input " + in + "; refusing to write there");
    }
  }
}

std::string strformat(const char* fmt, ...) {
  va_list a, b;
  va_start(a, fmt);
  va_copy(b, a);
  const int n = std::vsnprintf(nullptr, 0, fmt, a);
  va_end(a);
  std::string s(static_cast<size_t>(std::max(n, 0)) + 1, '\0');
  std::vsnprintf(s.data(), s.size(), fmt, b);
  va_end(b);
  s.resize(static_cast<size_t>(std::max(n, 0)));
  return s;
}

#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wformat-nonliteral"
std::string format_number(double v, const char* fmt) { return strformat(fmt, v); }
#pragma GCC diagnostic pop

}  // namespace opmloc
