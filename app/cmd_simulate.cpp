// stationreg simulate: a synthetic construction site scanned by the paper's hybrid LiDAR, written
// as a project with raw line scans, photos and ground-truth poses.
#include <chrono>
#include <cstdio>
#include <iostream>
#include <limits>

#include "app/command.h"
#include "core/common/error.h"
#include "core/sim/simulator.h"

namespace {

constexpr const char* kUsage =
    "simulate --out DIR [--stations N] [--seed S] [--points-per-station N] [--photos N] [--width W] "
    "[--height H] [--image-format jpg|png] [--range-noise M] [--no-shadows] [--threads N] [--quiet]";

int IntOption(const stationreg::app::Args& args, const std::string& name, long fallback) {
  const long v = args.GetInt(name, fallback);
  if (v < std::numeric_limits<int>::min() || v > std::numeric_limits<int>::max())
    throw stationreg::InputError("option --" + name + ": " + std::to_string(v) + " is out of range");
  return int(v);
}

int Run(const std::vector<std::string>& a) {
  using namespace stationreg;
  app::Args args(a, {"quiet", "no-shadows"},
                 {"out", "stations", "seed", "points-per-station", "photos", "width", "height", "image-format",
                  "range-noise", "threads"});
  args.ExpectPositional(0, 0, kUsage);
  if (!args.Has("out")) throw InputError("simulate needs --out DIR (usage: stationreg " + std::string(kUsage) + ")");
  sim::SimulationOptions o;
  o.stations = IntOption(args, "stations", o.stations);
  const long seed = args.GetInt("seed", 1);
  if (seed < 0) throw InputError("option --seed must not be negative (got " + std::to_string(seed) + ")");
  o.seed = uint64_t(seed);
  o.points_per_station = args.GetInt("points-per-station", o.points_per_station);
  o.photos = IntOption(args, "photos", o.photos);
  o.width = IntOption(args, "width", o.width);
  o.height = IntOption(args, "height", o.height);
  o.image_format = args.Get("image-format", o.image_format);
  if (o.image_format == "jpeg") o.image_format = "jpg";
  o.range_noise_m = args.GetDouble("range-noise", o.range_noise_m);
  o.shadows = !args.Flag("no-shadows");
  o.threads = IntOption(args, "threads", o.threads);
  o.Check();
  const bool quiet = args.Flag("quiet");
  JobControl job([&](double fraction, const std::string& stage) {
    if (!quiet) std::fprintf(stderr, "\rsimulate: %-32s %3d%%", stage.c_str(), int(fraction * 100 + 0.5));
  });
  const auto t0 = std::chrono::steady_clock::now();
  const std::string project = sim::WriteSimulatedProject(o, args.Get("out"), &job);
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (!quiet) std::fprintf(stderr, "\n");
  std::cout << "wrote " << project << " (" << o.stations << " stations, " << secs << " s)\n";
  return app::kExitOk;
}

stationreg::app::CommandRegistrar reg({"simulate", kUsage,
                                       "Write a synthetic construction site scanned by the hybrid LiDAR, with "
                                       "photos and ground-truth poses.",
                                       &Run});

}  // namespace
