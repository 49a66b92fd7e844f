// PLY loading speed against PCL on the same file, in one run.
// Run: ninja -C BUILD bench_ply_pcl && BUILD/bench/bench_ply_pcl [POINTS] [RUNS]
// (defaults 10000000 points, 3 runs). Writes /tmp/stationreg_bench_<pid>.ply (binary little-endian,
// float x y z, uchar red green blue), loads it warm with ReadPly and with pcl::io::loadPLYFile into
// PointCloud<PointXYZRGB>, and prints the median times and the ratio. The file is removed at the end.
#include <pcl/io/ply_io.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <string>
#include <vector>

#include "core/io/cloud_io.h"
#include "tests/bench/bench_support.h"

namespace bench = stationreg::bench;

namespace {}  // namespace

int main(int argc, char** argv) {
  const size_t n = argc > 1 ? std::strtoull(argv[1], nullptr, 10) : 10000000;
  const int runs = argc > 2 ? std::atoi(argv[2]) : 3;
  const std::string path = "/tmp/stationreg_bench_" + std::to_string(::getpid()) + ".ply";

  stationreg::Cloud cloud;
  cloud.Reserve(n, true, false, false);
  std::mt19937 rng(1);
  std::uniform_real_distribution<float> u(-20.f, 20.f);
  for (size_t i = 0; i < n; ++i) {
    cloud.positions.emplace_back(u(rng), u(rng), u(rng));
    cloud.colors.push_back({uint8_t(rng()), uint8_t(rng()), uint8_t(rng())});
  }
  stationreg::WritePly(path, cloud);
  cloud = stationreg::Cloud();
  std::printf("file: %s, %zu points (binary little-endian, float xyz + uchar rgb)\n", path.c_str(), n);

  // Warm the page cache.
  stationreg::ReadPly(path);

  std::vector<double> ours, pcl_times;
  size_t ours_n = 0, pcl_n = 0;
  for (int r = 0; r < runs; ++r) {
    auto t0 = std::chrono::steady_clock::now();
    stationreg::Cloud c = stationreg::ReadPly(path);
    ours.push_back(bench::SecondsSince(t0));
    ours_n = c.size();
  }
  for (int r = 0; r < runs; ++r) {
    pcl::PointCloud<pcl::PointXYZRGB> pc;
    auto t0 = std::chrono::steady_clock::now();
    if (pcl::io::loadPLYFile(path, pc) < 0) {
      std::fprintf(stderr, "PCL could not load %s\n", path.c_str());
      std::remove(path.c_str());
      return 1;
    }
    pcl_times.push_back(bench::SecondsSince(t0));
    pcl_n = pc.size();
  }
  std::remove(path.c_str());
  const double a = bench::Median(ours), b = bench::Median(pcl_times);
  std::printf("stationreg ReadPly:   %.3f s (median of %d, %zu points)\n", a, runs, ours_n);
  std::printf("pcl::io::loadPLYFile: %.3f s (median of %d, %zu points)\n", b, runs, pcl_n);
  std::printf("ratio: %.1fx faster\n", b / a);
  return 0;
}
