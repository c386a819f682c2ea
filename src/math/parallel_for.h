// opmloc/math/parallel_for.h — independent work items over a few threads: f(k) for
// k = 0..n-1, each item on exactly one thread (items taken in order from a shared
// counter), results written by f into per-item slots (no shared state). The number of
// threads: `jobs` > 0, else OPMLOC_JOBS from the environment, else 2 (the machines this
// runs on have two cores to spare, and more threads than items are not started).
#pragma once

#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <exception>
#include <thread>
#include <vector>

namespace opmloc {

/// OPMLOC_JOBS when set to a positive integer, else 2.
inline int default_jobs() {
  const char* s = std::getenv("OPMLOC_JOBS");
  const int v = s ? std::atoi(s) : 0;
  return v > 0 ? std::min(v, 64) : 2;
}

/// Runs f(0..n-1) on min(jobs, n) threads (jobs <= 0: default_jobs()); the first
/// exception thrown by an item is rethrown after every thread has stopped.
template <class F>
void parallel_for(int n, F&& f, int jobs = 0) {
  const int threads = std::max(1, std::min(jobs > 0 ? jobs : default_jobs(), n));
  if (threads == 1) {
    for (int k = 0; k < n; ++k) f(k);
    return;
  }
  std::atomic<int> next{0};
  std::exception_ptr error;
  std::atomic<bool> failed{false};
  auto work = [&] {
    for (int k; !failed && (k = next++) < n;) {
      try {
        f(k);
      } catch (...) {
        if (!failed.exchange(true)) error = std::current_exception();
      }
    }
  };
  std::vector<std::thread> pool;
  for (int t = 1; t < threads; ++t) pool.emplace_back(work);
  work();
  for (auto& t : pool) t.join();
  if (error) std::rethrow_exception(error);
}

}  // namespace opmloc
