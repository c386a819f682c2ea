// opmloc/io/stage_timer.h — wall-clock of a command's stages, for profiling whole
// commands as users time them (docs/performance.md). With OPMLOC_PROFILE=1 in the
// environment each StageTimer prints "profile: NAME S s" on stderr when it ends; without
// it a StageTimer costs one getenv at construction (cached) and nothing else.
#pragma once

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>

namespace opmloc {

inline bool profiling_enabled() {
  static const bool on = [] {
    const char* v = std::getenv("OPMLOC_PROFILE");
    return v && *v && std::strcmp(v, "0") != 0;
  }();
  return on;
}

class StageTimer {
 public:
  explicit StageTimer(const char* name) : name_(name), t0_(std::chrono::steady_clock::now()) {}
  ~StageTimer() {
    if (!profiling_enabled()) return;
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count();
    std::fprintf(stderr, "profile: %-28s %8.4f s\n", name_, s);
  }
  StageTimer(const StageTimer&) = delete;
  StageTimer& operator=(const StageTimer&) = delete;

 private:
  const char* name_;
  std::chrono::steady_clock::time_point t0_;
};

}  // namespace opmloc
