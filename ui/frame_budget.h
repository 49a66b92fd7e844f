#pragma once
// The point budget of the moving 3D view, driven by the frame times measured. The model: a frame that
// draws p points takes p / rate ms, the rate (points drawn per ms, the frame's fixed costs included)
// measured over the recent moving frames, so it follows the renderer (a software one is slow) and the
// machine's load (a registration running beside the window). The next budget is the one that meets the
// target frame time at a rate the recent frames did not fall below with a margin measured from their
// spread (the mean rate less twice the mean shortfall of the frames slower than it, and at least a
// tenth below the mean), within a floor and the configured budget as ceiling, growing at most to twice
// the points of the last frame. Slower frames count at once, faster ones are taken in gradually, so a
// load that starts shortens the next frame and a load that ends lets the budget grow back over a few
// frames. A frame over the target (a spike of the load) widens the margin by its overrun of the time
// planned, which fades over about sixteen frames. When the window starts a job of its own
// (SetBackgroundWork) the rate is lowered at once by the slowdown measured under the last job (half
// before one was measured), so the job's first frames are within the target too.
// No GL or VTK here: tested without a display.
#include <cstddef>

namespace stationreg::ui {

class FrameBudget {
 public:
  // target_ms <= 0: no adaptation, the budget is the ceiling.
  void SetTarget(double target_ms);
  double target_ms() const { return target_ms_; }
  // The budget stays within [floor, ceiling] (the floor is lowered to the ceiling when above it).
  void SetLimits(size_t floor_points, size_t ceiling_points);
  size_t floor() const { return floor_ < ceiling_ ? floor_ : ceiling_; }
  size_t ceiling() const { return ceiling_; }
  // A fixed rate in points per ms instead of the measured one (> 0; 0: measure again). Deterministic
  // budgets where tests need them.
  void SetFixedRate(double points_per_ms);
  // Forgets the measurements (another project: another cost per point); the load factor stays.
  void Reset();

  // A moving frame drew `points` in `ms`.
  void AddFrame(size_t points, double ms);
  // A frame at rest: the estimate until a moving frame was measured (each replaces the one before).
  void AddRestFrame(size_t points, double ms);
  // The window runs a job (registration, export) beside the view, or no longer.
  void SetBackgroundWork(bool on);
  // The rate under a job over the rate before it, as last measured (0.5 until measured).
  double load_factor() const { return load_factor_; }
  // The margin from the recent frames over the target, by their overrun of the time planned (1: none).
  double overrun() const { return overrun_; }
  // The budget for the next moving frame: the ceiling until a frame was measured.
  size_t Budget() const;
  // The rate the budget is planned at (points per ms; 0 before the first measurement), and the
  // measured mean rate and the mean shortfall below it.
  double planning_rate() const;
  double mean_rate() const { return fixed_rate_ > 0 ? fixed_rate_ : mean_rate_; }
  double rate_deviation() const { return fixed_rate_ > 0 ? 0.0 : deviation_; }
  int frames_measured() const { return frames_; }

 private:
  double target_ms_ = 100;
  size_t floor_ = 20000, ceiling_ = 300000;
  double fixed_rate_ = 0;
  double mean_rate_ = 0, deviation_ = 0;
  int frames_ = 0;          // frames in the estimate
  bool from_rest_ = false;  // the estimate is a frame at rest's
  double overrun_ = 1;
  bool loaded_ = false;
  double quiet_rate_ = 0, load_factor_ = 0.5;
  int loaded_frames_ = 0;
  size_t last_points_ = 0;
};

}  // namespace stationreg::ui
