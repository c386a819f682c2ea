// opmloc — command-line interface. Thin layer over the library: each command registers
// its options (commands.h) and calls one library function. Every failure is one line
// "opmloc: file: key: reason" on stderr with exit status 2.
#include <dirent.h>
#include <dlfcn.h>
#include <malloc.h>
#include <unistd.h>

#include <glog/logging.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdarg>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <iostream>
#include <new>
#include <regex>
#include <sstream>
#include <iterator>
#include <string>
#include <thread>

#include "cli/commands.h"
#include "io/file_guard.h"
#include "io/file_util.h"
#include "io/json_util.h"
#include "io/parallel.h"
#include "opmloc_version.h"

namespace opmloc::cli {

namespace {
bool g_quiet = false;
bool g_verbose = false;
}  // namespace

bool quiet() { return g_quiet; }
bool progress_enabled() { return !g_quiet && isatty(fileno(stderr)); }

void progress(const std::string& stage, double fraction) {
  if (!progress_enabled()) return;
  std::fprintf(stderr, "\r[%s] %3.0f%%", stage.c_str(), 100.0 * fraction);
  if (fraction >= 1.0) std::fprintf(stderr, "\n");
  std::fflush(stderr);
}

void info(const char* fmt, ...) {
  if (g_quiet) return;
  va_list ap;
  va_start(ap, fmt);
  std::vfprintf(stderr, fmt, ap);
  va_end(ap);
}

void warn(const char* fmt, ...) {
  va_list ap;
  va_start(ap, fmt);
  std::vfprintf(stderr, fmt, ap);
  va_end(ap);
}

// CLI11's "The following arguments were not expected: b a" lists them last first: in the
// order they were typed.
static std::string extras_in_order(const std::string& message, int argc, char** argv) {
  const std::string lead = "not expected: ";
  const size_t at = message.find(lead);
  if (at == std::string::npos) return message;
  std::istringstream words(message.substr(at + lead.size()));
  std::vector<std::string> extras{std::istream_iterator<std::string>(words), std::istream_iterator<std::string>()};
  const auto position = [&](const std::string& w) {
    for (int k = 1; k < argc; ++k)
      if (w == argv[k]) return k;
    return argc;
  };
  std::stable_sort(extras.begin(), extras.end(),
                   [&](const std::string& a, const std::string& b) { return position(a) < position(b); });
  std::string out = message.substr(0, at + lead.size());
  for (size_t k = 0; k < extras.size(); ++k) out += (k ? " " : "") + extras[k];
  return out;
}

void check_output(const std::string& output, const std::vector<std::string>& inputs, const std::string& flag) {
  refuse_overwriting_inputs(output, inputs, flag);
}

void check_output_file(const std::string& output, const std::vector<std::string>& inputs, const std::string& flag) {
  check_output(output, inputs, flag);
  refuse_unwritable(output);
}

Layout read_layout_within_limits(const std::string& path) {
  Layout L = read_layout(path);
  if (L.num_sensors() + L.num_sources() + L.num_head_coils() > kMaxSensors)
    throw InputError(path + ": sensors: " + std::to_string(L.num_sensors()) + " sensors and " +
                     std::to_string(L.num_sources() + L.num_head_coils()) + " other emitters; opmloc takes at most " +
                     std::to_string(kMaxSensors) + " elements");
  return L;
}

void write_layout_checked(const std::string& path, const Layout& layout) {
  const Json j = layout_to_json(layout);
  parse_layout(j, path);
  write_layout(path, layout);
}

void write_schedule_checked(const std::string& path, const ScheduleFile& schedule, const Layout& layout) {
  parse_schedule(schedule_to_json(schedule), path, layout);
  write_schedule(path, schedule);
}

FieldModel field_model(const std::string& s) {
  if (s == "exact") return FieldModel::kExact;
  if (s == "dipole") return FieldModel::kDipole;
  throw InputError("--model: expected exact or dipole, got \"" + s + "\"");
}

Loss parse_loss(const std::string& s) {
  try {
    return loss_from_string(s);
  } catch (const InputError& e) {
    throw InputError(std::string("--") + e.what());  // "loss: ..." -> "--loss: ..."
  }
}

namespace {

// "field_name: reason" -> "--field-name: reason" when the command has that flag.
std::string with_flag_names(const std::string& msg, const CLI::App* sub) {
  static const std::regex head(R"(^([a-z][a-z0-9_]*): )");
  std::smatch m;
  if (!sub || !std::regex_search(msg, m, head)) return msg;
  std::string flag = "--" + m[1].str();
  for (auto& c : flag)
    if (c == '_') c = '-';
  for (const CLI::Option* o : sub->get_options())
    for (const auto& n : o->get_lnames())
      if ("--" + n == flag) return flag + ": " + msg.substr(m.length(0));
  return msg;
}

// One line: newlines inside a message (CLI11's, a library's) become "; ", other control
// bytes (an ESC in a path) are shown escaped, never sent to the terminal.
std::string one_line(std::string s) {
  while (!s.empty() && (s.back() == '\n' || s.back() == ' ')) s.pop_back();
  for (auto& c : s)
    if (c == '\n' || c == '\r') c = ';';
  return escape_control(s);
}

int fail(const std::string& msg) {
  std::fprintf(stderr, "opmloc: %s\n", one_line(msg).c_str());
  return 2;
}

// Out of memory where no handler can catch it (a destructor, a worker thread): still
// one line and exit 2, never an abort.
[[noreturn]] void on_terminate() {
  const char* what = "internal error: terminated";
  if (const auto e = std::current_exception()) {
    try {
      std::rethrow_exception(e);
    } catch (const std::bad_alloc&) {
      what = "out of memory: the request is too large for this machine";
    } catch (...) {
    }
  }
  std::fprintf(stderr, "opmloc: %s\n", what);
  std::_Exit(2);
}

void silence_ceres_logging() {
  FLAGS_logtostderr = false;
  FLAGS_minloglevel = g_verbose ? 0 : 3;  // FATAL only
  FLAGS_stderrthreshold = g_verbose ? 0 : 3;
  google::InitGoogleLogging("opmloc");
}

}  // namespace
}  // namespace opmloc::cli

namespace {

// This process's own running threads: the BLAS starts its workers when it is loaded,
// and they spin for a while, so they are in the run queue too.
int own_running_threads() {
  DIR* d = opendir("/proc/self/task");
  if (!d) return 1;
  int running = 0;
  while (const dirent* e = readdir(d)) {
    if (e->d_name[0] == '.') continue;
    std::FILE* f = std::fopen((std::string("/proc/self/task/") + e->d_name + "/stat").c_str(), "r");
    if (!f) continue;
    char buf[512] = {0};
    const size_t got = std::fread(buf, 1, sizeof buf - 1, f);
    std::fclose(f);
    const char* close = std::strrchr(buf, ')');  // "tid (name) S ...": the name may hold spaces
    running += got > 0 && close && close[1] == ' ' && close[2] == 'R';
  }
  closedir(d);
  return std::max(1, running);
}

int other_running_tasks() {
  constexpr int kSamples = 4;  // a few reads 0.5 ms apart: a task that runs is seen in most
  int total = 0;
  for (int k = 0; k < kSamples; ++k) {
    if (k > 0) std::this_thread::sleep_for(std::chrono::microseconds(500));
    std::FILE* f = std::fopen("/proc/stat", "r");
    if (!f) return 0;
    char line[256];
    int running = 1;
    while (std::fgets(line, sizeof line, f))
      if (std::sscanf(line, "procs_running %d", &running) == 1) break;
    std::fclose(f);
    total += std::max(0, running - own_running_threads());
  }
  return static_cast<int>(std::lround(static_cast<double>(total) / kSamples));
}

// The dense factorizations of a calibrated solve and its covariance run in the BLAS;
// scripts/setup.sh installs Debian's threaded OpenBLAS. It splits each product evenly
// between its threads, so one thread on a core that something else holds stalls the
// whole product (128 sensors calibrated, 2 cores busy with other work: 10.5 s on two
// BLAS threads, 6.7 s on one). Its threads: OPMLOC_JOBS when given, else the cores that
// other running tasks leave free at start-up (at least 1). "Running" is the run queue
// now (procs_running in /proc/stat, less this process), not the load average: that
// average decays over a minute, so the command a user ran just before made an idle
// machine look busy and halved the BLAS (localize --calibrate full, 128 sensors: 4.0 s
// on one thread against 3.2 s on two, issue 25). Looked up at run time, so any other
// BLAS behind liblapack.so.3 works unchanged.
int blas_threads() {
  if (std::getenv("OPMLOC_JOBS")) return opmloc::default_jobs();
  const int cores = std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
  return std::clamp(cores - other_running_tasks(), 1, cores);
}

void limit_blas_threads() {
  using SetThreads = void (*)(int);
  if (auto* set = reinterpret_cast<SetThreads>(dlsym(RTLD_DEFAULT, "openblas_set_num_threads"))) set(blas_threads());
}

bool contains(const char* haystack, const char* needle) { return haystack && std::strstr(haystack, needle); }

// Transparent huge pages for the heap. The large working sets (a 78 MB recording, a
// 3,195-square information matrix, the factorizations) fault in 4 kB at a time, a tenth
// of `localize --calibrate full` on a virtual machine. When the kernel gives huge pages
// on request only ("madvise", Debian's default), glibc asks for them when the tunable
// glibc.malloc.hugetlb=1 is set at start-up; the process re-executes itself once with it
// (same pid, arguments and environment). Not under valgrind, and never when
// OPMLOC_NO_HUGEPAGES is set or the re-execution fails (then it simply runs on).
void reexec_with_huge_pages(char** argv) {
  if (std::getenv("OPMLOC_NO_HUGEPAGES") || contains(std::getenv("GLIBC_TUNABLES"), "glibc.malloc.hugetlb") ||
      contains(std::getenv("LD_PRELOAD"), "vgpreload"))
    return;
  std::FILE* f = std::fopen("/sys/kernel/mm/transparent_hugepage/enabled", "r");
  if (!f) return;
  char mode[128] = {0};
  const bool read = std::fgets(mode, sizeof mode, f) != nullptr;
  std::fclose(f);
  if (!read || !std::strstr(mode, "[madvise]")) return;
  const char* old = std::getenv("GLIBC_TUNABLES");
  const std::string tunables = (old && *old ? std::string(old) + ":" : std::string()) + "glibc.malloc.hugetlb=1";
  if (setenv("GLIBC_TUNABLES", tunables.c_str(), 1) != 0) return;
  execv("/proc/self/exe", argv);
  if (old) setenv("GLIBC_TUNABLES", old, 1);  // exec failed: run on as we are
  else unsetenv("GLIBC_TUNABLES");
}

}  // namespace

int main(int argc, char** argv) {
  using namespace opmloc;
  using namespace opmloc::cli;
  reexec_with_huge_pages(argv);
  // Beyond a file-size limit a write fails (EFBIG, reported) instead of killing us.
  std::signal(SIGXFSZ, SIG_IGN);
  std::set_terminate(on_terminate);
  // Buffers up to 1 GB (a span's samples and design, the 80 MB information matrices and
  // Ceres' Jacobians of a 128-sensor calibrated solve) come from the heap and are reused,
  // instead of a fresh mmap each whose pages the kernel zeroes as they fault in: page
  // faults were a fifth of `demodulate` on a virtual machine, and halving them took
  // 0.4 s of system time off `localize --calibrate full` (issue 25). Freed memory stays
  // with the process until it exits (a command, not a server).
  // (glibc before 2.35 refuses a threshold above 32 MB: then 32 MB, and the trim
  // threshold is left alone, since setting it alone would freeze the mmap threshold low.)
  if (mallopt(M_MMAP_THRESHOLD, 1 << 30) == 1 || mallopt(M_MMAP_THRESHOLD, 32 << 20) == 1) mallopt(M_TRIM_THRESHOLD, 1 << 30);
  limit_blas_threads();
  guard_inputs(true);                // an output that replaces any file read is refused
  remove_temporaries_on_signals();   // SIGINT/SIGTERM leave no temporary behind
  CLI::App app{
      "opmloc — localize every sensor of a wearable OPM array with the sensors' own coils "
      "(EP 3343240).\nFiles and APIs are in SI units (m, T, A, A m^2, s, rad); a few options take the unit their name says\n(--delay-ms, --target-position-um, --target-axis-deg, ...). Every command has --help."};
  app.require_subcommand(1);
  app.fallthrough();  // --quiet may follow the subcommand
  app.add_flag("--quiet,-q", g_quiet, "no progress or informational messages on stderr (warnings and faults are still printed)");
  app.set_version_flag("--version", std::string(kVersion), "print the version and exit");
  app.add_flag("--verbose", g_verbose, "let the solver libraries log (Ceres/glog) on stderr");
  std::vector<Command> commands = {register_layout(app),   register_couplings(app), register_simulate(app),
                                   register_demodulate(app), register_schedule(app), register_plan(app), register_clean(app), register_localize(app),
                                   register_crb(app),      register_track(app),     register_report(app),
                                   register_export(app),   register_demo(app)};
  const CLI::App* active = nullptr;
  if (argc > 1 && argv[1][0] != '-') {
    std::string names;
    bool known = false;
    for (const Command& c : commands) {
      known = known || c.app->get_name() == argv[1];
      names += (names.empty() ? "" : ", ") + c.app->get_name();
    }
    if (!known) return fail(std::string("command line: unknown command \"") + argv[1] + "\" (expected " + names + ")");
  }
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ExtrasError& e) {
    return fail("command line: " + extras_in_order(e.what(), argc, argv) + " (see --help)");
  } catch (const CLI::ParseError& e) {
    return fail(std::string("command line: ") + e.what() + " (see --help)");
  }
  silence_ceres_logging();
  try {
    for (const Command& c : commands) {
      if (!c.app->parsed()) continue;
      active = c.app;
      return c.run();
    }
  } catch (const InputError& e) {
    return fail(with_flag_names(e.what(), active));
  } catch (const std::bad_alloc&) {
    return fail("out of memory: the request is too large for this machine");
  } catch (const std::exception& e) {
    return fail(std::string("internal error: ") + e.what());
  } catch (...) {
    return fail("internal error");
  }
  return 0;
}
