#include "io/file_guard.h"
#include "io/file_util.h"

#include <fcntl.h>
#include <pthread.h>
#include <semaphore.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <csignal>
#include <cstdarg>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <mutex>
#include <random>
#include <set>
#include <thread>

#include "io/json_util.h"

namespace opmloc {

namespace {
std::string reason() { return std::strerror(errno); }

// Every byte, retrying short writes; false on error (errno set). In pieces of 1 MiB: a
// signal's handler (the temporaries' removal) runs between them, not after gigabytes.
bool write_all(int fd, const char* p, size_t n) {
  constexpr size_t kPiece = size_t(1) << 20;
  while (n > 0) {
    const ssize_t k = ::write(fd, p, std::min(n, kPiece));
    if (k < 0) {
      if (errno == EINTR) continue;
      return false;
    }
    p += k;
    n -= static_cast<size_t>(k);
  }
  return true;
}

bool write_parts(int fd, const std::vector<std::string_view>& parts) {
  for (const auto& p : parts)
    if (!write_all(fd, p.data(), p.size())) return false;
  return true;
}

// --- the inputs of this process (the CLI's "every file a command reads is an input") ---
std::mutex g_inputs_mutex;
bool g_guard = false;
std::set<std::pair<dev_t, ino_t>> g_inputs;

void note_input_stat(const struct stat& st) {
  std::lock_guard<std::mutex> lock(g_inputs_mutex);
  if (g_guard) g_inputs.insert({st.st_dev, st.st_ino});
}

bool is_input(const struct stat& st) {
  std::lock_guard<std::mutex> lock(g_inputs_mutex);
  return g_guard && g_inputs.count({st.st_dev, st.st_ino}) > 0;
}

// --- temporaries of writes in progress, removed by the signal handler ---------------
constexpr int kTmpSlots = 8;
constexpr size_t kTmpPathMax = 4096;
char g_tmp_path[kTmpSlots][kTmpPathMax];
std::atomic<int> g_tmp_used[kTmpSlots];

int register_temporary(const std::string& tmp) {
  if (tmp.size() >= kTmpPathMax) return -1;
  for (int k = 0; k < kTmpSlots; ++k) {
    int expected = 0;
    if (g_tmp_used[k].compare_exchange_strong(expected, 2)) {  // 2: being filled
      std::memcpy(g_tmp_path[k], tmp.c_str(), tmp.size() + 1);
      g_tmp_used[k].store(1);
      return k;
    }
  }
  return -1;
}

void release_temporary(int slot) {
  if (slot >= 0) g_tmp_used[slot].store(0);
}

// Creating a temporary and registering it happen under this mutex, and the cleanup takes
// it: no temporary exists that the cleanup does not know. The signal handler itself only
// wakes the cleanup thread (sem_post is async-signal-safe; a mutex is not), because the
// signal may land on any thread (OpenBLAS's are created before main and do not block it),
// and blocking the signal on the writing thread alone left a window in which another
// thread ran the cleanup between the temporary's creation and its registration.
std::mutex g_tmp_mutex;
sem_t g_signal_sem;
std::atomic<int> g_signal{0};

std::atomic<pid_t> g_cleanup_pid{0};  // the process whose cleanup thread runs

void unlink_temporaries() {
  for (int k = 0; k < kTmpSlots; ++k)
    if (g_tmp_used[k].load() == 1) ::unlink(g_tmp_path[k]);
}

extern "C" void wake_cleanup(int sig) {
  if (::getpid() != g_cleanup_pid.load()) {  // a forked child: no cleanup thread here
    unlink_temporaries();
    std::signal(sig, SIG_DFL);
    std::raise(sig);
    return;
  }
  int none = 0;
  if (g_signal.compare_exchange_strong(none, sig)) ::sem_post(&g_signal_sem);
}

void cleanup_thread() {
  while (::sem_wait(&g_signal_sem) != 0) {
  }
  std::lock_guard<std::mutex> lock(g_tmp_mutex);  // held until the process ends
  unlink_temporaries();
  const int sig = g_signal.load();
  std::signal(sig, SIG_DFL);
  sigset_t one;
  sigemptyset(&one);
  sigaddset(&one, sig);
  ::pthread_sigmask(SIG_UNBLOCK, &one, nullptr);
  std::raise(sig);
  std::_Exit(128 + sig);  // not reached: the default action ends the process
}

// The file a path finally names: symbolic links followed (relative ones from their own
// directory), so that a write replaces the target, never the link. A link inside /proc
// (/dev/stdout -> /proc/self/fd/1) names an open descriptor, not a path: `*in_place`.
std::string follow_links(std::string p, bool* in_place) {
  namespace fs = std::filesystem;
  for (int hop = 0; hop < 40; ++hop) {
    struct stat ls;
    if (::lstat(p.c_str(), &ls) != 0 || !S_ISLNK(ls.st_mode)) return p;
    const std::string abs = fs::absolute(fs::path(p)).lexically_normal().string();
    if (abs.rfind("/proc/", 0) == 0) {
      *in_place = true;
      return p;
    }
    std::error_code ec;
    const fs::path t = fs::read_symlink(p, ec);
    if (ec) throw InputError(p + ": cannot read the symbolic link: " + ec.message());
    p = (t.is_absolute() ? t : fs::path(p).parent_path() / t).lexically_normal().string();
  }
  throw InputError(p + ": too many levels of symbolic links");
}

// A special file (device, FIFO, a descriptor of /proc): written in place, every write
// checked. A FIFO is opened without blocking first: with no reader it is refused (it
// would hang), with one the writes then block as usual.
void write_in_place(const std::string& path, const struct stat& st, const std::vector<std::string_view>& parts) {
  const bool fifo = S_ISFIFO(st.st_mode);
  const int flags = O_WRONLY | (S_ISREG(st.st_mode) ? O_TRUNC : 0) | (fifo ? O_NONBLOCK : 0);
  const int fd = ::open(path.c_str(), flags);
  if (fd < 0) {
    if (fifo && errno == ENXIO) throw InputError(path + ": a FIFO with no reader; refusing to wait for one");
    throw InputError(path + ": cannot open for writing: " + reason());
  }
  if (fifo) ::fcntl(fd, F_SETFL, ::fcntl(fd, F_GETFL) & ~O_NONBLOCK);
  const bool ok = write_parts(fd, parts);
  const int e = errno;
  if (::close(fd) != 0 || !ok) {
    errno = ok ? errno : e;
    throw InputError(path + ": write failed: " + reason());
  }
}

// A temporary name beside the target that stays short (a target of 255 characters
// keeps a legal temporary): ".opmloc." and six random characters.
int create_temporary(const std::filesystem::path& dir, std::string* tmp) {
  static const char kAlphabet[] = "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789";
  std::mt19937_64 rng(std::random_device{}());
  for (int attempt = 0; attempt < 100; ++attempt) {
    std::string name = ".opmloc.";
    for (int k = 0; k < 6; ++k) name += kAlphabet[rng() % (sizeof(kAlphabet) - 1)];
    *tmp = (dir / name).string();
    const int fd = ::open(tmp->c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
    if (fd >= 0 || errno != EEXIST) return fd;
  }
  return -1;
}
}  // namespace

void guard_inputs(bool on) {
  std::lock_guard<std::mutex> lock(g_inputs_mutex);
  g_guard = on;
  if (!on) g_inputs.clear();
}

void note_input(const std::string& path) {
  struct stat st;
  if (::stat(path.c_str(), &st) == 0) note_input_stat(st);
}

bool is_noted_input(const std::string& path) {
  struct stat st;
  return ::stat(path.c_str(), &st) == 0 && is_input(st);
}

void release_input(const std::string& path) {
  struct stat st;
  if (::stat(path.c_str(), &st) != 0) return;
  std::lock_guard<std::mutex> lock(g_inputs_mutex);
  g_inputs.erase({st.st_dev, st.st_ino});
}

void remove_temporaries_on_signals() {
  static std::once_flag once;
  std::call_once(once, [] {
    ::sem_init(&g_signal_sem, 0, 0);
    g_cleanup_pid.store(::getpid());
    std::thread(cleanup_thread).detach();
    for (int sig : {SIGINT, SIGTERM, SIGHUP}) {
      struct sigaction sa;
      std::memset(&sa, 0, sizeof sa);
      sa.sa_handler = wake_cleanup;
      sigemptyset(&sa.sa_mask);
      ::sigaction(sig, &sa, nullptr);
    }
  });
}

void write_text_file(const std::string& path, const std::string& content) { write_file_parts(path, {content}); }

namespace {
// Where a write of `path` goes, after the checks every write makes first: a name, not a
// directory, not an input of the command.
struct WriteTarget {
  std::string target;  ///< links followed
  bool in_place = false, exists = false;
  struct stat st {};
  std::filesystem::path dir() const {
    const std::filesystem::path t(target);
    return t.has_parent_path() ? t.parent_path() : std::filesystem::path(".");
  }
  bool special() const { return exists && (in_place || !S_ISREG(st.st_mode)); }
};

WriteTarget write_target(const std::string& path) {
  if (path.empty()) throw InputError("output: empty file name");
  WriteTarget w;
  w.target = follow_links(path, &w.in_place);
  w.exists = ::stat(w.target.c_str(), &w.st) == 0;
  if (w.exists && S_ISDIR(w.st.st_mode)) throw InputError(path + ": is a directory, not a file");
  if (w.exists && is_input(w.st)) throw InputError(path + ": is also an input of this command; refusing to overwrite it");
  return w;
}
}  // namespace

void refuse_unwritable(const std::string& path, bool regular_only) {
  const WriteTarget w = write_target(path);
  if (w.special() && regular_only)
    throw InputError(path + ": is not a regular file (a device, FIFO or descriptor); this file is written only to a "
                            "regular file");
  if (w.special()) return;
  const std::filesystem::path dir = w.dir();
  struct stat ds;
  if (::stat(dir.c_str(), &ds) != 0) throw InputError(path + ": cannot write in " + dir.string() + ": " + reason());
  if (!S_ISDIR(ds.st_mode)) throw InputError(path + ": cannot write in " + dir.string() + ": not a directory");
  if (::access(dir.c_str(), W_OK) != 0) throw InputError(path + ": cannot write in " + dir.string() + ": " + reason());
}

void write_file_parts(const std::string& path, const std::vector<std::string_view>& parts) {
  const WriteTarget w = write_target(path);
  const std::string& target = w.target;
  const struct stat& st = w.st;
  const bool exists = w.exists;
  if (w.special()) return write_in_place(target, st, parts);
  const std::filesystem::path dir = w.dir();
  std::string tmp;
  // Created and registered under the cleanup's mutex: a signal in between would otherwise
  // leave a temporary the cleanup does not know.
  int fd = -1, slot = -1;
  {
    std::lock_guard<std::mutex> lock(g_tmp_mutex);
    fd = create_temporary(dir, &tmp);
    const int create_errno = errno;
    slot = fd >= 0 ? register_temporary(tmp) : -1;
    errno = create_errno;
  }
  if (fd < 0) throw InputError(path + ": cannot write in " + dir.string() + ": " + reason());
  if (exists) ::fchmod(fd, st.st_mode & 07777);  // a replaced file keeps its mode
  const bool ok = write_parts(fd, parts);
  const int write_errno = errno;
  const bool closed = ::close(fd) == 0;
  if (!ok || !closed) {
    const std::string why = std::strerror(ok ? errno : write_errno);
    ::unlink(tmp.c_str());
    release_temporary(slot);
    throw InputError(path + ": write failed (" + why + "); the previous file, if any, is unchanged");
  }
  if (::rename(tmp.c_str(), target.c_str()) != 0) {
    const std::string why = reason();
    ::unlink(tmp.c_str());
    release_temporary(slot);
    throw InputError(path + ": cannot replace the file: " + why);
  }
  release_temporary(slot);
}

namespace {
// Opens for reading without blocking on a FIFO with no writer (it then reads as empty).
int open_input(const std::string& path, struct stat* st) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0) throw InputError(path + ": cannot open file for reading");
  if (::fstat(fd, st) != 0 || S_ISDIR(st->st_mode)) {
    ::close(fd);
    throw InputError(path + ": is a directory, not a file");
  }
  ::fcntl(fd, F_SETFL, ::fcntl(fd, F_GETFL) & ~O_NONBLOCK);
  note_input_stat(*st);
  return fd;
}

// Reads up to `bytes` into dst (fewer at the end of the file); returns how many.
size_t read_fd(int fd, char* dst, size_t bytes, const std::string& path) {
  size_t got = 0;
  while (got < bytes) {
    const ssize_t k = ::read(fd, dst + got, std::min<size_t>(bytes - got, 1u << 30));
    if (k < 0 && errno == EINTR) continue;
    if (k < 0) {
      const std::string why = reason();
      ::close(fd);
      throw InputError(path + ": read failed: " + why);
    }
    if (k == 0) break;
    got += static_cast<size_t>(k);
  }
  return got;
}

// A regular file is read straight into the string (one read of its size, no copy
// through a buffer: issue 25); a pipe or a file that grows, in chunks after that.
std::string read_up_to(const std::string& path, size_t limit) {
  struct stat st;
  const int fd = open_input(path, &st);
  std::string s;
  if (S_ISREG(st.st_mode)) {
    resize_large(&s, std::min<size_t>(limit, static_cast<size_t>(std::max<off_t>(st.st_size, 0))));
    s.resize(read_fd(fd, s.data(), s.size(), path));
  }
  char buf[1 << 16];
  while (s.size() < limit) {
    const size_t k = read_fd(fd, buf, std::min(sizeof buf, limit - s.size()), path);
    if (k == 0) break;
    s.append(buf, k);
  }
  ::close(fd);
  return s;
}
}  // namespace

std::string read_file(const std::string& path) { return read_up_to(path, std::string().max_size()); }

std::string read_file_prefix(const std::string& path, size_t n) { return read_up_to(path, n); }

void read_file_range(const std::string& path, long long offset, char* dst, size_t bytes) {
  struct stat st;
  const int fd = open_input(path, &st);
  if (offset > 0 && ::lseek(fd, static_cast<off_t>(offset), SEEK_SET) != static_cast<off_t>(offset)) {
    ::close(fd);
    throw InputError(path + ": cannot seek to byte " + std::to_string(offset));
  }
  const size_t got = read_fd(fd, dst, bytes, path);
  ::close(fd);
  if (got != bytes)
    throw InputError(path + ": truncated (expected " + std::to_string(bytes) + " bytes from byte " +
                     std::to_string(offset) + ", got " + std::to_string(got) + ")");
}

void advise_huge_pages(void* p, size_t bytes) {
#ifdef MADV_HUGEPAGE
  constexpr uintptr_t kHuge = 2u << 20;
  const uintptr_t a = (reinterpret_cast<uintptr_t>(p) + kHuge - 1) & ~(kHuge - 1);
  const uintptr_t b = (reinterpret_cast<uintptr_t>(p) + bytes) & ~(kHuge - 1);
  if (b > a) ::madvise(reinterpret_cast<void*>(a), b - a, MADV_HUGEPAGE);  // a hint: failure is harmless
#else
  (void)p;
  (void)bytes;
#endif
}

uint64_t content_hash64(const void* data, size_t bytes) {
  constexpr uint64_t kPrime = 1099511628211ULL;
  uint64_t h[4] = {1469598103934665603ULL, 0x9e3779b97f4a7c15ULL, 0xc2b2ae3d27d4eb4fULL, 0x165667b19e3779f9ULL};
  const auto* p = static_cast<const unsigned char*>(data);
  const size_t words = bytes / 8;
  size_t k = 0;
  for (; k + 4 <= words; k += 4)
    for (int l = 0; l < 4; ++l) {
      uint64_t w;
      std::memcpy(&w, p + 8 * (k + l), 8);
      h[l] = ((h[l] ^ w) * kPrime) ^ (h[l] >> 29);
    }
  uint64_t tail = 0;
  for (size_t b = 8 * k; b < bytes; ++b) tail = (tail << 8) | p[b];  // the last < 32 bytes
  uint64_t out = bytes;
  for (int l = 0; l < 4; ++l) out = (out ^ h[l]) * 0xff51afd7ed558ccdULL;
  out = (out ^ tail) * 0xc4ceb9fe1a85ec53ULL;
  return out ^ (out >> 33);
}

std::string content_hash_hex(const void* data, size_t bytes) {
  return strformat("%016llx", static_cast<unsigned long long>(content_hash64(data, bytes)));
}

long long file_size(const std::string& path) {
  struct stat st;
  if (::stat(path.c_str(), &st) != 0 || !S_ISREG(st.st_mode)) return -1;
  return static_cast<long long>(st.st_size);
}

namespace {
// A recording's sidecars: what read_fil_raw reads beside a _meg.bin.
std::vector<std::string> with_sidecars(const std::string& in) {
  std::vector<std::string> out{in};
  const std::string bin = "_meg.bin";
  if (in.size() > bin.size() && in.compare(in.size() - bin.size(), bin.size(), bin) == 0) {
    const std::string root = in.substr(0, in.size() - bin.size());
    for (const char* s : {"_meg.json", "_channels.tsv"}) out.push_back(root + s);
  }
  return out;
}

bool same_file(const std::string& a, const std::string& b) {
  struct stat sa, sb;
  return ::stat(a.c_str(), &sa) == 0 && ::stat(b.c_str(), &sb) == 0 && sa.st_dev == sb.st_dev && sa.st_ino == sb.st_ino;
}

std::filesystem::path canonical_name(const std::string& p, std::error_code& ec) {
  return std::filesystem::weakly_canonical(std::filesystem::absolute(p, ec), ec);
}
}  // namespace

bool ends_with(const std::string& s, const std::string& tail) {
  return s.size() >= tail.size() && s.compare(s.size() - tail.size(), tail.size(), tail) == 0;
}

bool same_path(const std::string& a, const std::string& b) {
  std::error_code ea, eb;
  const auto ca = canonical_name(a, ea), cb = canonical_name(b, eb);
  return (!ea && !eb && ca == cb) || same_file(a, b);
}

void refuse_overwriting_inputs(const std::string& output, const std::vector<std::string>& inputs,
                               const std::string& what) {
  namespace fs = std::filesystem;
  std::error_code ec;
  const fs::path out = canonical_name(output, ec);
  for (const auto& given : inputs) {
    if (given.empty()) continue;
    for (const auto& in : with_sidecars(given)) {
      const fs::path p = canonical_name(in, ec);
      if (ec) continue;
      if (same_path(output, in))
        throw InputError(what + ": " + output + " is also an input (" + in + "); refusing to overwrite it");
      if (fs::is_directory(p, ec)) {
        const auto rel = out.lexically_relative(p);
        if (!rel.empty() && *rel.begin() != "..")
          throw InputError(what + ": " + output + " lies inside the input " + in + "; refusing to write there");
      }
    }
  }
}

std::string name_problem(const std::string& s) {
  constexpr size_t kMaxName = 256;
  if (s.empty()) return "empty name";
  if (s.size() > kMaxName) return "name longer than 256 characters";
  for (const char ch : s) {
    const auto c = static_cast<unsigned char>(ch);
    if (c < 0x20 || c == 0x7f) return "name \"" + escape_control(s) + "\" contains a control character (tab, newline, ...)";
    if (c >= 0x80) return "name \"" + s + "\" contains a non-ASCII character";
  }
  return "";
}

std::string escape_control(const std::string& s) {
  std::string out;
  out.reserve(s.size());
  for (const char ch : s) {
    const auto c = static_cast<unsigned char>(ch);
    if (c < 0x20 || c == 0x7f) {
      out += strformat("\\x%02x", c);
    } else {
      out.push_back(ch);
    }
  }
  return out;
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
