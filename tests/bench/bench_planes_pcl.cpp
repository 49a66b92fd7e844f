// Plane extraction speed on a 1-million-point station: our ExtractPlanes (voxel subsampling,
// normals, RANSAC with normal agreement, connected patches, refits, full-cloud inliers) next to
// PCL 1.13's usual recipe on the same input in the same run: pcl::VoxelGrid at the same resolution,
// then pcl::SACSegmentation (SACMODEL_PLANE, RANSAC, same distance threshold and iteration cap)
// repeated with pcl::ExtractIndices until as many planes as ours are found (PCL gives no patches,
// no normals check and no full-cloud inliers, so it does less work).
//
// Run (Release build, benchmarks on):
//   cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release -DSTATIONREG_BUILD_BENCHMARKS=ON
//   ninja -C build bench_planes_pcl
//   build/bench/bench_planes_pcl [--points N] [--threads T] [--repeat R] [--cloud FILE.ply|.pcd|.xyz]
// Default: a synthetic levelled station of 1,000,000 points (ground, building walls, clutter,
// 5 mm noise), 2 threads, median of 3 runs.
#include <pcl/ModelCoefficients.h>
#include <pcl/filters/extract_indices.h>
#include <pcl/filters/voxel_grid.h>
#include <pcl/point_types.h>
#include <pcl/segmentation/sac_segmentation.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <string>
#include <vector>

#include <sys/resource.h>

#include "core/io/cloud_io.h"
#include "core/registration/planes.h"
#include "tests/bench/bench_support.h"

using namespace stationreg;

namespace {

// Process CPU time (user + system): on a shared machine it shows the work done, free of waiting.

// A scanner at the origin, 1.5 m above the ground: ground points thin out with distance as in a
// real scan, building walls around, clutter (boxes, poles) and a few per cent of stray points.
Cloud SyntheticStation(size_t n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  std::normal_distribution<double> g(0, 0.005);
  Cloud c;
  c.Reserve(n, true, false, false);
  auto add = [&](const Eigen::Vector3d& p, Rgb col) {
    c.positions.push_back(p.cast<float>());
    c.colors.push_back(col);
  };
  const size_t n_ground = n * 45 / 100, n_walls = n * 45 / 100, n_clutter = n - n_ground - n_walls;
  for (size_t i = 0; i < n_ground; ++i) {
    const double r = 1.0 * std::pow(35.0, u(rng)), a = 2 * M_PI * u(rng);
    add(Eigen::Vector3d(r * std::cos(a), r * std::sin(a), -1.5 + g(rng)), {110, 110, 100});
  }
  struct Wall {
    Eigen::Vector3d o, a, b;
  };
  std::vector<Wall> walls;
  // Four buildings around the station, each showing two faces; a long fence.
  const double bx[4] = {12, -15, -10, 18}, by[4] = {8, 10, -14, -12};
  for (int k = 0; k < 4; ++k) {
    const double w = 8 + 2 * k, d = 6 + k, h = 6 + 1.5 * k;
    const Eigen::Vector3d o(bx[k], by[k], -1.5);
    walls.push_back({o, Eigen::Vector3d(w, 0, 0), Eigen::Vector3d(0, 0, h)});
    walls.push_back({o, Eigen::Vector3d(0, d, 0), Eigen::Vector3d(0, 0, h)});
  }
  walls.push_back({Eigen::Vector3d(-25, -25, -1.5), Eigen::Vector3d(50, 0, 0), Eigen::Vector3d(0, 0, 2)});
  double total_area = 0;
  for (const Wall& w : walls) total_area += w.a.cross(w.b).norm();
  for (const Wall& w : walls) {
    const size_t m = static_cast<size_t>(n_walls * w.a.cross(w.b).norm() / total_area);
    const Eigen::Vector3d nrm = w.a.cross(w.b).normalized();
    for (size_t i = 0; i < m; ++i) add(w.o + u(rng) * w.a + u(rng) * w.b + nrm * g(rng), {180, 90, 60});
  }
  while (c.size() < n_ground + n_walls) add(Eigen::Vector3d(0, 0, -1.5 + g(rng)), {110, 110, 100});
  for (size_t i = 0; i < n_clutter; ++i) {
    if (i % 3 == 0) {  // stray points
      add(Eigen::Vector3d(60 * u(rng) - 30, 60 * u(rng) - 30, 8 * u(rng) - 1.5), {0, 0, 0});
    } else {  // poles (cylinders, 10 cm radius)
      const int k = static_cast<int>(i % 20);
      const double a = 2 * M_PI * u(rng);
      const Eigen::Vector3d base(-12 + 1.3 * k, 4 - 0.4 * k, -1.5);
      add(base + Eigen::Vector3d(0.1 * std::cos(a), 0.1 * std::sin(a), 3 * u(rng)), {60, 60, 60});
    }
  }
  return c;
}

}  // namespace

int main(int argc, char** argv) {
  size_t n = 1000000;
  int threads = 2, repeat = 3;
  std::string file;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--points" && i + 1 < argc) n = std::strtoul(argv[++i], nullptr, 10);
    else if (a == "--threads" && i + 1 < argc) threads = std::atoi(argv[++i]);
    else if (a == "--repeat" && i + 1 < argc) repeat = std::max(1, std::atoi(argv[++i]));
    else if (a == "--cloud" && i + 1 < argc) file = argv[++i];
    else {
      std::fprintf(stderr, "usage: %s [--points N] [--threads T] [--repeat R] [--cloud FILE]\n", argv[0]);
      return 2;
    }
  }
  const Cloud cloud = file.empty() ? SyntheticStation(n, 5) : ReadCloudFile(file);
  PlaneOptions opt;
  opt.threads = threads;
  std::printf("input: %s, %zu points; voxel %.3f m, threshold %.3f m, %d iterations, %d threads\n",
              file.empty() ? "synthetic station" : file.c_str(), cloud.size(), opt.voxel_m, opt.distance_threshold_m,
              opt.max_iterations, threads);

  std::vector<double> ours, ours_cpu;
  std::vector<Plane> planes;
  for (int r = 0; r < repeat; ++r) {
    const double t0 = bench::WallNow(), c0 = bench::ProcessCpuSeconds();
    planes = ExtractPlanes(cloud, Eigen::Vector3d::Zero(), opt);
    ours.push_back(bench::WallNow() - t0);
    ours_cpu.push_back(bench::ProcessCpuSeconds() - c0);
  }
  size_t inl = 0;
  for (const Plane& p : planes) inl += p.inliers.size();
  std::printf(
      "ours: %zu planes (%zu horizontal, %zu vertical), %zu full-cloud inliers (%.1f %%)\n", planes.size(),
      static_cast<size_t>(std::count_if(planes.begin(), planes.end(), [](const Plane& p) { return p.horizontal; })),
      static_cast<size_t>(std::count_if(planes.begin(), planes.end(), [](const Plane& p) { return p.vertical; })), inl,
      100.0 * inl / std::max<size_t>(1, cloud.size()));

  // PCL: VoxelGrid + SACSegmentation loop.
  pcl::PointCloud<pcl::PointXYZ>::Ptr full(new pcl::PointCloud<pcl::PointXYZ>);
  full->resize(cloud.size());
  for (size_t i = 0; i < cloud.size(); ++i)
    (*full)[i] = pcl::PointXYZ(cloud.positions[i].x(), cloud.positions[i].y(), cloud.positions[i].z());
  std::vector<double> pcl_voxel, pcl_sac, pcl_cpu;
  size_t pcl_planes = 0, pcl_inliers = 0, voxels = 0;
  const size_t want = std::max<size_t>(1, planes.size());
  for (int r = 0; r < repeat; ++r) {
    double t0 = bench::WallNow();
    const double c0 = bench::ProcessCpuSeconds();
    pcl::PointCloud<pcl::PointXYZ>::Ptr vox(new pcl::PointCloud<pcl::PointXYZ>);
    pcl::VoxelGrid<pcl::PointXYZ> vg;
    vg.setInputCloud(full);
    vg.setLeafSize(opt.voxel_m, opt.voxel_m, opt.voxel_m);
    vg.filter(*vox);
    pcl_voxel.push_back(bench::WallNow() - t0);
    voxels = vox->size();
    t0 = bench::WallNow();
    pcl::SACSegmentation<pcl::PointXYZ> seg;
    seg.setOptimizeCoefficients(true);
    seg.setModelType(pcl::SACMODEL_PLANE);
    seg.setMethodType(pcl::SAC_RANSAC);
    seg.setDistanceThreshold(opt.distance_threshold_m);
    seg.setMaxIterations(opt.max_iterations);
    pcl::PointCloud<pcl::PointXYZ>::Ptr rest = vox;
    pcl_planes = 0;
    pcl_inliers = 0;
    while (pcl_planes < want && rest->size() >= static_cast<size_t>(opt.min_points)) {
      pcl::ModelCoefficients coeff;
      pcl::PointIndices::Ptr idx(new pcl::PointIndices);
      seg.setInputCloud(rest);
      seg.segment(*idx, coeff);
      if (idx->indices.size() < static_cast<size_t>(opt.min_points)) break;
      ++pcl_planes;
      pcl_inliers += idx->indices.size();
      pcl::PointCloud<pcl::PointXYZ>::Ptr next(new pcl::PointCloud<pcl::PointXYZ>);
      pcl::ExtractIndices<pcl::PointXYZ> ex;
      ex.setInputCloud(rest);
      ex.setIndices(idx);
      ex.setNegative(true);
      ex.filter(*next);
      rest = next;
    }
    pcl_sac.push_back(bench::WallNow() - t0);
    pcl_cpu.push_back(bench::ProcessCpuSeconds() - c0);
  }
  const double to = bench::Median(ours), tv = bench::Median(pcl_voxel), ts = bench::Median(pcl_sac);
  std::printf("PCL: %zu voxels, %zu planes (%zu voxel inliers), no patches / normals / full-cloud inliers\n", voxels,
              pcl_planes, pcl_inliers);
  const double co = bench::Median(ours_cpu), cp = bench::Median(pcl_cpu);
  std::printf("\n%-44s %10s %10s\n", "time (median of runs)", "wall s", "CPU s");
  std::printf("%-44s %10.3f %10.3f\n", "ours: ExtractPlanes, everything", to, co);
  std::printf("%-44s %10.3f\n", "PCL: VoxelGrid", tv);
  std::printf("%-44s %10.3f\n", "PCL: SACSegmentation loop", ts);
  std::printf("%-44s %10.3f %10.3f\n", "PCL: total", tv + ts, cp);
  std::printf("ratio ours / PCL total: wall %.3f, CPU %.3f\n", to / (tv + ts), co / cp);
  std::printf("target, 1 M points under 1 s wall on 2 cores: %s (load average now %s)\n", to < 1.0 ? "met" : "NOT met",
              [] {
                static char buf[64] = "?";
                if (FILE* f = std::fopen("/proc/loadavg", "r")) {
                  if (!std::fgets(buf, sizeof(buf), f)) buf[0] = 0;
                  std::fclose(f);
                  for (char* c = buf; *c; ++c)
                    if (*c == ' ') {
                      *c = 0;
                      break;
                    }
                }
                return buf;
              }());
  return 0;
}
