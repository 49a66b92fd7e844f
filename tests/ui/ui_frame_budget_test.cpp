// The moving view's point budget from measured frame times (ui/frame_budget.h): synthetic frames of a
// fixed cost plus a cost per point, as a renderer has, with and without noise and a load that comes
// and goes.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>

#include "ui/frame_budget.h"

using stationreg::ui::FrameBudget;

namespace {

// A frame of `points` on a machine with `fixed_ms` per frame and `points_per_ms` for the points.
double FrameMs(size_t points, double fixed_ms, double points_per_ms) {
  return fixed_ms + double(points) / points_per_ms;
}

// Runs `frames` moving frames; returns the last frame's time.
double RunFrames(FrameBudget& b, int frames, double fixed_ms, double points_per_ms, double* max_after = nullptr,
                 int settle = 0) {
  double ms = 0;
  for (int f = 0; f < frames; ++f) {
    const size_t p = b.Budget();
    ms = FrameMs(p, fixed_ms, points_per_ms);
    if (max_after && f >= settle) *max_after = std::max(*max_after, ms);
    b.AddFrame(p, ms);
  }
  return ms;
}

}  // namespace

TEST(FrameBudget, CeilingUntilMeasuredAndWhenOff) {
  FrameBudget b;
  b.SetLimits(20000, 300000);
  b.SetTarget(100);
  EXPECT_EQ(b.Budget(), 300000u) << "nothing measured yet: the configured budget";
  b.AddFrame(300000, 600);
  EXPECT_LT(b.Budget(), 300000u);
  b.SetTarget(0);
  EXPECT_EQ(b.Budget(), 300000u) << "adaptation off: the configured budget whatever was measured";
}

TEST(FrameBudget, ConvergesToTheBudgetThatMeetsTheTarget) {
  // 30 ms a frame whatever is drawn (node selection, clearing) and 4000 points a ms: the configured
  // 300000 points take 105 ms, over a 100 ms target.
  FrameBudget b;
  b.SetLimits(20000, 300000);
  b.SetTarget(100);
  const double last = RunFrames(b, 40, 30, 4000);
  EXPECT_LE(last, 100.0);
  // Without noise the margin is the tenth below the mean rate: the frame settles at 90 ms.
  EXPECT_NEAR(last, 90.0, 1.0);
  const size_t p = b.Budget();
  EXPECT_NEAR(double(p), (90.0 - 30.0) * 4000, 4000.0);
  // Deterministic: the same frames give the same budget.
  FrameBudget c;
  c.SetLimits(20000, 300000);
  c.SetTarget(100);
  RunFrames(c, 40, 30, 4000);
  EXPECT_EQ(c.Budget(), p);
}

TEST(FrameBudget, StaysAtTheCeilingWhenTheMachineIsFast) {
  FrameBudget b;
  b.SetLimits(20000, 300000);
  b.SetTarget(100);
  double max_ms = 0;
  RunFrames(b, 30, 5, 20000, &max_ms);
  EXPECT_EQ(b.Budget(), 300000u) << "20 ms frames: no reason to draw less than configured";
  EXPECT_LT(max_ms, 100.0);
}

TEST(FrameBudget, NeverBelowTheFloor) {
  FrameBudget b;
  b.SetLimits(50000, 300000);
  b.SetTarget(100);
  // A fixed cost over the target alone: no budget meets it, the floor holds.
  RunFrames(b, 30, 150, 4000);
  EXPECT_EQ(b.Budget(), 50000u);
  for (int f = 0; f < 20; ++f) {
    EXPECT_GE(b.Budget(), 50000u);
    b.AddFrame(b.Budget(), 1e6);
  }
  EXPECT_EQ(b.Budget(), 50000u);
  // A floor above the ceiling gives the ceiling.
  b.SetLimits(400000, 300000);
  EXPECT_EQ(b.Budget(), 300000u);
}

TEST(FrameBudget, FollowsALoadThatComesAndGoes) {
  FrameBudget b;
  b.SetLimits(20000, 1000000);
  b.SetTarget(100);
  RunFrames(b, 30, 20, 5000);
  const size_t quiet = b.Budget();
  // A registration takes half the machine: the rate halves. Within two frames the frames are back
  // under the target, and stay there.
  double max_loaded = 0;
  RunFrames(b, 30, 20, 2500, &max_loaded, 2);
  EXPECT_LE(max_loaded, 100.0);
  const size_t loaded = b.Budget();
  EXPECT_LT(double(loaded), 0.6 * double(quiet));
  // The load ends: the budget grows back to about where it was.
  RunFrames(b, 60, 20, 5000);
  EXPECT_NEAR(double(b.Budget()), double(quiet), 0.05 * double(quiet));
}

TEST(FrameBudget, AJobOfTheWindowLowersTheBudgetBeforeItsFirstFrame) {
  FrameBudget b;
  b.SetLimits(20000, 1000000);
  b.SetTarget(100);
  RunFrames(b, 40, 20, 5000);
  // A job that slows the renderer to 40 %: half the rate is assumed until a job was measured, so the
  // first frame is a little over the target, the next ones within it.
  const size_t quiet = b.Budget();
  b.SetBackgroundWork(true);
  EXPECT_NEAR(double(b.Budget()), 0.5 * double(quiet), 0.02 * double(quiet)) << "lowered before any job frame";
  double max_ms = 0;
  RunFrames(b, 30, 20, 2000, &max_ms, 1);
  EXPECT_LE(max_ms, 100.0);
  EXPECT_NEAR(b.load_factor(), 0.4, 0.1) << "the slowdown measured under the job";
  b.SetBackgroundWork(false);
  RunFrames(b, 80, 20, 5000);
  // The next job: the measured slowdown from its first frame on.
  b.SetBackgroundWork(true);
  max_ms = 0;
  RunFrames(b, 30, 20, 2000, &max_ms);
  EXPECT_LE(max_ms, 100.0);
}

TEST(FrameBudget, ASpikeWidensTheMarginForTheFramesAfterIt) {
  FrameBudget b;
  b.SetLimits(20000, 1000000);
  b.SetTarget(100);
  RunFrames(b, 150, 20, 4000);
  EXPECT_NEAR(b.overrun(), 1.0, 0.01);
  // One frame 1.8 times slower than planned (the load of a job changing phase).
  const size_t p = b.Budget();
  const double spike = 1.8 * FrameMs(p, 20, 4000);
  b.AddFrame(p, spike);
  EXPECT_GT(b.overrun(), 1.5);
  // The same spike a few frames later stays within the target.
  RunFrames(b, 3, 20, 4000);
  const size_t q = b.Budget();
  EXPECT_LE(1.8 * FrameMs(q, 20, 4000), 100.0);
  // The margin fades: the budget grows back.
  RunFrames(b, 100, 20, 4000);
  EXPECT_NEAR(double(b.Budget()), double(p), 0.05 * double(p));
}

TEST(FrameBudget, NoisyFramesKeepAMarginFromTheirSpread) {
  FrameBudget b;
  b.SetLimits(20000, 2000000);
  b.SetTarget(100);
  uint64_t s = 12345;
  auto noise = [&] {  // deterministic, uniform in [-1, 1)
    s = s * 6364136223846793005ull + 1442695040888963407ull;
    return double(s >> 11) / double(uint64_t(1) << 52) - 1.0;
  };
  int over = 0;
  double sum = 0;
  const int n = 200;
  for (int f = 0; f < n + 20; ++f) {
    const size_t p = b.Budget();
    // The cost per point varies by up to 15 % from frame to frame.
    const double ms = FrameMs(p, 25, 3000 * (1 + 0.15 * noise()));
    if (f >= 20) {
      if (ms > 100) ++over;
      sum += ms;
    }
    b.AddFrame(p, ms);
  }
  EXPECT_GT(b.rate_deviation(), 0.0);
  EXPECT_LE(over, n / 50) << "at most 2 % of the frames over the target";
  EXPECT_GT(sum / n, 60.0) << "but not far below it either";
}

TEST(FrameBudget, FramesAtRestGiveTheFirstEstimate) {
  FrameBudget b;
  b.SetLimits(20000, 1000000);
  b.SetTarget(100);
  b.AddRestFrame(5000, 50);      // the first picture: a few points, mostly fixed costs
  b.AddRestFrame(1000000, 500);  // the full detail at rest: 2000 points a ms
  EXPECT_EQ(b.Budget(), 180000u) << "planned at the last rest frame's rate, a tenth below";
  b.AddFrame(180000, 60);  // the first moving frame replaces it: 3000 points a ms
  EXPECT_EQ(b.Budget(), 270000u);
  b.AddRestFrame(1000000, 2000);  // once moving frames were measured, frames at rest do not count
  EXPECT_EQ(b.Budget(), 270000u);
}

TEST(FrameBudget, FixedRateForDeterministicViews) {
  FrameBudget b;
  b.SetLimits(20000, 300000);
  b.SetTarget(50);
  b.SetFixedRate(2000);
  EXPECT_EQ(b.Budget(), 100000u);
  b.AddFrame(100000, 500);  // measurements do not count while the rate is fixed
  EXPECT_EQ(b.Budget(), 100000u);
  b.SetFixedRate(0);
  EXPECT_LT(b.Budget(), 100000u) << "measured again: the slow frame counts";
  b.Reset();
  EXPECT_EQ(b.Budget(), 300000u);
}
