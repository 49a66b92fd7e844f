#pragma once
// Clocks and statistics the benchmarks share: wall time on the steady clock, this process's CPU time, its peak
// resident size, and the median of repeated runs.
#include <sys/resource.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <vector>

namespace stationreg::bench {

using Clock = std::chrono::steady_clock;

// Seconds on the steady clock since t0.
inline double SecondsSince(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// The steady clock in seconds (differences only).
inline double WallNow() { return std::chrono::duration<double>(Clock::now().time_since_epoch()).count(); }

// User + system CPU seconds of this process so far (all its threads; not its children).
inline double ProcessCpuSeconds() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_utime.tv_sec + u.ru_stime.tv_sec) +
         1e-6 * static_cast<double>(u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

// This process's peak resident size so far, KiB.
inline long PeakRssKiB() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_maxrss;
}

// The median of the values that are numbers (the mean of the middle two for an even count); NaN when none are.
inline double Median(std::vector<double> v) {
  v.erase(std::remove_if(v.begin(), v.end(), [](double x) { return std::isnan(x); }), v.end());
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

}  // namespace stationreg::bench
