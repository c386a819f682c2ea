// opmloc/math/stage_timer.h — wall-clock time per named stage, for profiling whole
// commands: with OPMLOC_PROFILE set in the environment, every StageTimer adds its
// lifetime to its stage, and the totals (seconds, calls) go to stderr at exit.
// Without it a StageTimer costs one branch. Nested stages count in both.
#pragma once

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <mutex>
#include <string>

namespace opmloc {

class StageTimes {
 public:
  static StageTimes& get() {
    static StageTimes t;
    return t;
  }
  bool enabled() const { return enabled_; }
  void add(const char* stage, double seconds) {
    std::lock_guard<std::mutex> lock(mutex_);
    auto& e = totals_[stage];
    e.first += seconds;
    ++e.second;
  }
  ~StageTimes() {
    if (!enabled_ || totals_.empty()) return;
    std::fprintf(stderr, "stage times (OPMLOC_PROFILE):\n");
    for (const auto& [name, e] : totals_) std::fprintf(stderr, "  %-32s %8.3f s %6d calls\n", name.c_str(), e.first, e.second);
  }

 private:
  StageTimes() : enabled_(std::getenv("OPMLOC_PROFILE") != nullptr) {}
  bool enabled_;
  std::mutex mutex_;
  std::map<std::string, std::pair<double, int>> totals_;
};

class StageTimer {
 public:
  explicit StageTimer(const char* stage) : stage_(StageTimes::get().enabled() ? stage : nullptr) {
    if (stage_) t0_ = std::chrono::steady_clock::now();
  }
  ~StageTimer() { stop(); }
  /// Ends the stage before the end of the scope (once; the destructor then adds nothing).
  void stop() {
    if (stage_) StageTimes::get().add(stage_, std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count());
    stage_ = nullptr;
  }
  StageTimer(const StageTimer&) = delete;
  StageTimer& operator=(const StageTimer&) = delete;

 private:
  const char* stage_;
  std::chrono::steady_clock::time_point t0_;
};

}  // namespace opmloc
