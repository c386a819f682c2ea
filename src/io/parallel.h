// opmloc/io/parallel.h — both cores for independent work (issue 25): the demodulator's
// spans and pairs, the tracker's sensor filters. Results never depend on the number of
// threads: each index writes only its own slot, and whatever is summed is summed
// afterwards in index order by the caller.
//
// Threads: `jobs` when > 0, else the OPMLOC_JOBS environment variable, else 2; never
// more than the work items.
#pragma once

#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <exception>
#include <mutex>
#include <thread>
#include <vector>

namespace opmloc {

inline int default_jobs() {
  const char* v = std::getenv("OPMLOC_JOBS");
  if (v && *v) {
    const int j = std::atoi(v);
    if (j >= 1) return std::min(j, 256);
  }
  return 2;
}

inline int resolve_jobs(int jobs) { return jobs > 0 ? std::min(jobs, 256) : default_jobs(); }

/// fn(i) for every i in [0, n), on up to `jobs` threads (the caller's among them), items
/// handed out one at a time; the first exception is rethrown after every thread ended.
template <class Fn>
void parallel_for(size_t n, int jobs, Fn&& fn) {
  const size_t threads = std::min<size_t>(static_cast<size_t>(resolve_jobs(jobs)), n);
  if (threads <= 1) {
    for (size_t i = 0; i < n; ++i) fn(i);
    return;
  }
  std::atomic<size_t> next{0};
  std::exception_ptr error;
  std::mutex error_mutex;
  auto work = [&] {
    for (size_t i; (i = next.fetch_add(1)) < n;) {
      try {
        fn(i);
      } catch (...) {
        std::lock_guard<std::mutex> lock(error_mutex);
        if (!error) error = std::current_exception();
        next = n;  // stop handing out work
      }
    }
  };
  std::vector<std::thread> pool;
  for (size_t t = 1; t < threads; ++t) pool.emplace_back(work);
  work();
  for (auto& t : pool) t.join();
  if (error) std::rethrow_exception(error);
}

}  // namespace opmloc
