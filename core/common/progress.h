#pragma once
// Progress and cancel for long jobs. The UI polls progress once a frame and sets cancel; batch
// commands print it. Implementations of long steps call Check() between units of work.
#include <atomic>
#include <functional>
#include <mutex>
#include <string>

#include "core/common/error.h"

namespace stationreg {

class JobControl {
 public:
  using Callback = std::function<void(double fraction, const std::string& stage)>;

  JobControl() = default;
  explicit JobControl(Callback cb) : callback_(std::move(cb)) {}

  void Cancel() { cancelled_ = true; }
  bool IsCancelled() const { return cancelled_; }
  // Throws Cancelled when cancel was requested.
  void Check() const {
    if (cancelled_) throw Cancelled();
  }
  // fraction in [0, 1] of the current stage.
  void Report(double fraction, const std::string& stage) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      fraction_ = fraction;
      stage_ = stage;
    }
    if (callback_) callback_(fraction, stage);
    Check();
  }
  double Fraction() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return fraction_;
  }
  std::string Stage() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return stage_;
  }

 private:
  std::atomic<bool> cancelled_{false};
  mutable std::mutex mutex_;
  double fraction_ = 0.0;
  std::string stage_;
  Callback callback_;
};

// A null-safe helper: many functions take JobControl* that may be null.
inline void ReportProgress(JobControl* job, double fraction, const std::string& stage) {
  if (job) job->Report(fraction, stage);
}
inline void CheckCancel(const JobControl* job) {
  if (job) job->Check();
}

}  // namespace stationreg
