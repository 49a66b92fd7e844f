#include "ui/frame_budget.h"

#include <algorithm>
#include <cmath>

namespace stationreg::ui {

namespace {
// Weights of a new frame's rate in the running mean: slower frames at once (half), faster ones over
// about eight frames; the mean deviation over about four.
constexpr double kSlower = 0.5, kFaster = 0.125, kDeviation = 0.25;
// The overrun's excess over 1 fades by this a frame; the load factor is measured this many frames
// into a job.
constexpr double kOverrunFade = 1.0 / 16;
constexpr int kLoadFrames = 8;
}  // namespace

void FrameBudget::SetTarget(double target_ms) { target_ms_ = std::isfinite(target_ms) ? target_ms : 0.0; }

void FrameBudget::SetLimits(size_t floor_points, size_t ceiling_points) {
  ceiling_ = std::max<size_t>(ceiling_points, 1);
  floor_ = std::max<size_t>(floor_points, 1);
}

void FrameBudget::SetFixedRate(double points_per_ms) {
  fixed_rate_ = std::isfinite(points_per_ms) && points_per_ms > 0 ? points_per_ms : 0.0;
}

void FrameBudget::Reset() {
  mean_rate_ = deviation_ = 0;
  frames_ = 0;
  from_rest_ = false;
  overrun_ = 1;
  loaded_frames_ = 0;
  quiet_rate_ = 0;
  last_points_ = 0;
}

void FrameBudget::AddRestFrame(size_t points, double ms) {
  if (!(ms > 0) || !std::isfinite(ms) || points == 0) return;
  if (frames_ > 0 && !from_rest_) return;
  mean_rate_ = double(points) / ms;
  deviation_ = 0;
  frames_ = 1;
  from_rest_ = true;
  last_points_ = points;
}

void FrameBudget::SetBackgroundWork(bool on) {
  if (on == loaded_) return;
  loaded_ = on;
  loaded_frames_ = 0;
  if (on && frames_ > 0) {
    quiet_rate_ = mean_rate_;
    mean_rate_ *= load_factor_;
  }
}

void FrameBudget::AddFrame(size_t points, double ms) {
  if (!(ms > 0) || !std::isfinite(ms) || points == 0) return;
  // A frame over the target, against the time it was planned at (points over the planning rate). Only
  // those: a smaller frame takes longer than its share of a larger one's time (the fixed costs), which
  // the mean rate follows by itself.
  const double planned = planning_rate();
  overrun_ = 1 + (overrun_ - 1) * (1 - kOverrunFade);
  if (planned > 0 && fixed_rate_ <= 0 && !from_rest_ && target_ms_ > 0 && ms > target_ms_)
    overrun_ = std::max(overrun_, ms / (double(points) / planned));
  last_points_ = points;
  const double r = double(points) / ms;
  if (frames_ == 0 || from_rest_) {
    from_rest_ = false;
    mean_rate_ = r;
    deviation_ = 0;
  } else {
    const double old = mean_rate_;
    mean_rate_ += (r < old ? kSlower : kFaster) * (r - old);
    // Only frames slower than the mean are a risk: faster ones (the budget growing back, a load that
    // ended) do not widen the margin.
    deviation_ += kDeviation * (std::max(0.0, old - r) - deviation_);
  }
  ++frames_;
  if (loaded_ && quiet_rate_ > 0 && ++loaded_frames_ == kLoadFrames)
    load_factor_ = std::clamp(mean_rate_ / quiet_rate_, 0.05, 1.0);
}

double FrameBudget::planning_rate() const {
  if (fixed_rate_ > 0) return fixed_rate_;
  if (frames_ == 0) return 0;
  return std::max(0.0, std::min(mean_rate_ - 2 * deviation_, 0.9 * mean_rate_));
}

size_t FrameBudget::Budget() const {
  if (target_ms_ <= 0) return ceiling_;
  const double rate = planning_rate();
  if (fixed_rate_ <= 0 && frames_ == 0) return ceiling_;
  double b = rate * target_ms_ / (fixed_rate_ > 0 ? 1.0 : std::max(1.0, overrun_));
  if (fixed_rate_ <= 0 && last_points_ > 0) b = std::min(b, 2.0 * double(last_points_));
  const double lo = double(floor()), hi = double(ceiling_);
  return size_t(std::llround(std::clamp(b, lo, hi)));
}

}  // namespace stationreg::ui
