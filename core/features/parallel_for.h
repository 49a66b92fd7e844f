#pragma once
// A small work-sharing loop over std::thread for the feature code. Tasks are handed out in any order,
// so callers write each task's result into its own slot; the outcome never depends on the thread count.
#include <algorithm>
#include <atomic>
#include <exception>
#include <mutex>
#include <thread>
#include <vector>

namespace stationreg::features_detail {

// 0 = all cores.
inline int ResolveThreads(int requested) {
  if (requested > 0) return requested;
  const unsigned h = std::thread::hardware_concurrency();
  return h ? static_cast<int>(h) : 1;
}

// Calls task(k) for k in [0, n) on up to `threads` threads (the calling thread included). The first
// exception thrown by a task is rethrown here after all threads have stopped.
template <class Task>
void ParallelTasks(int n, int threads, const Task& task) {
  if (n <= 0) return;
  const int t = std::max(1, std::min(ResolveThreads(threads), n));
  if (t == 1) {
    for (int k = 0; k < n; ++k) task(k);
    return;
  }
  std::atomic<int> next{0};
  std::exception_ptr error;
  std::mutex error_mutex;
  auto worker = [&]() {
    for (;;) {
      const int k = next.fetch_add(1);
      if (k >= n) return;
      try {
        task(k);
      } catch (...) {
        std::lock_guard<std::mutex> lock(error_mutex);
        if (!error) error = std::current_exception();
        next.store(n);
      }
    }
  };
  std::vector<std::thread> pool;
  pool.reserve(t - 1);
  for (int i = 1; i < t; ++i) pool.emplace_back(worker);
  worker();
  for (auto& th : pool) th.join();
  if (error) std::rethrow_exception(error);
}

// Splits [0, n) into contiguous ranges of about `grain` items and calls body(begin, end) for each.
template <class Body>
void ParallelRanges(int n, int grain, int threads, const Body& body) {
  if (n <= 0) return;
  grain = std::max(1, grain);
  const int chunks = (n + grain - 1) / grain;
  ParallelTasks(chunks, threads, [&](int c) { body(c * grain, std::min(n, (c + 1) * grain)); });
}

}  // namespace stationreg::features_detail
