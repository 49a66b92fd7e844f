// Colouring speed: 1 million points from four 2-megapixel images.
// Run: ninja -C BUILD bench_texture && BUILD/bench/bench_texture [POINTS] [RUNS] [THREADS]
// (defaults 1000000 points, 5 runs, all cores). The station is a 10 x 8 x 3 m room scanned from
// its middle, photographed by four 1632x1224 cameras looking in the four horizontal directions.
// Prints the median time of ColourStation (z-buffer visibility, bilinear sampling, best view,
// pixel <-> point maps) next to a naive peer on the same input: one pass that projects every point
// into every image and takes the nearest pixel's colour from the first image that contains it, with
// no visibility test and no maps (so it colours hidden points wrongly; it is a lower bound on cost).
// CPU time is printed too: on a busy machine the wall time mostly measures waiting for a core.
#include <sys/resource.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <vector>

#include <opencv2/core.hpp>

#include "core/station/texture.h"
#include "tests/bench/bench_support.h"

namespace bench = stationreg::bench;

namespace {

size_t NaiveColour(const stationreg::Project& p, stationreg::Station& s) {
  size_t coloured = 0;
  std::vector<stationreg::Mat4> cam_from_station;
  for (const auto& im : s.images) cam_from_station.push_back(stationreg::InverseRigid(im.station_from_camera));
  for (size_t i = 0; i < s.cloud.size(); ++i) {
    const Eigen::Vector3d q = s.cloud.positions[i].cast<double>();
    for (size_t k = 0; k < s.images.size(); ++k) {
      const stationreg::PinholeCamera& cam = *p.cameras.at(s.images[k].camera).pinhole();
      const Eigen::Vector3d pc =
          cam_from_station[k].topLeftCorner<3, 3>() * q + cam_from_station[k].topRightCorner<3, 1>();
      Eigen::Vector2d px;
      if (!cam.Project(pc, &px) || !cam.InImage(px)) continue;
      const cv::Vec3b c = s.images[k].image.at<cv::Vec3b>(int(px.y() + 0.5), int(px.x() + 0.5));
      s.cloud.colors[i] = {c[2], c[1], c[0]};
      ++coloured;
      break;
    }
  }
  return coloured;
}

}  // namespace

int main(int argc, char** argv) {
  using namespace stationreg;
  const size_t n = argc > 1 ? std::strtoull(argv[1], nullptr, 10) : 1000000;
  const int runs = argc > 2 ? std::atoi(argv[2]) : 5;
  TextureOptions opt;
  opt.threads = argc > 3 ? std::atoi(argv[3]) : 0;
  opt.point_maps = true;  // both ways, as the figures have always been measured

  Project project;
  PinholeCamera cam;
  cam.id = "cam";
  cam.width = 1632;
  cam.height = 1224;
  cam.fx = cam.fy = 816;  // 90 degrees across
  cam.cx = 815.5;
  cam.cy = 611.5;
  cam.distortion = {-0.05, 0.01, 0, 0, 0};
  project.cameras["cam"] = cam;

  Station base;
  base.id = "bench";
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> ux(-5, 5), uy(-4, 4), uz(-1.5f, 1.5f), pick(0, 1);
  for (size_t i = 0; i < n; ++i) {
    const float r = pick(rng);
    if (r < 0.3f) base.cloud.positions.emplace_back(ux(rng), pick(rng) < 0.5f ? -4.f : 4.f, uz(rng));
    else if (r < 0.55f) base.cloud.positions.emplace_back(pick(rng) < 0.5f ? -5.f : 5.f, uy(rng), uz(rng));
    else if (r < 0.9f) base.cloud.positions.emplace_back(ux(rng), uy(rng), pick(rng) < 0.5f ? -1.5f : 1.5f);
    else base.cloud.positions.emplace_back(ux(rng) * 0.2f, uy(rng) * 0.2f, uz(rng) * 0.5f);  // clutter in front
  }
  for (int k = 0; k < 4; ++k) {
    StationImage im;
    im.path = "cam" + std::to_string(k) + ".jpg";
    im.camera = "cam";
    // Camera z forward along station +x rotated by k * 90 degrees about the vertical (station z);
    // camera y down = station -z.
    const double a = k * M_PI / 2;
    Mat3 R;
    R.col(2) = Vec3(std::cos(a), std::sin(a), 0);
    R.col(1) = Vec3(0, 0, -1);
    R.col(0) = R.col(1).cross(R.col(2));
    im.station_from_camera = MakeRigid(R, Vec3(0, 0, 0));
    im.image = cv::Mat(cam.height, cam.width, CV_8UC3);
    cv::randu(im.image, 0, 255);
    base.images.push_back(im);
  }

  std::vector<double> ours, ours_cpu, naive, naive_cpu;
  size_t coloured = 0, naive_coloured = 0;
  for (int r = 0; r < runs; ++r) {
    Station s = base;
    const double c0 = bench::ProcessCpuSeconds();
    auto t0 = std::chrono::steady_clock::now();
    const TextureMaps maps = ColourStation(project, s, opt);
    ours.push_back(bench::SecondsSince(t0));
    ours_cpu.push_back(bench::ProcessCpuSeconds() - c0);
    coloured = maps.coloured_points;
  }
  for (int r = 0; r < std::min(runs, 3); ++r) {
    Station s = base;
    s.cloud.colors.assign(s.cloud.size(), Rgb{128, 128, 128});
    const double c0 = bench::ProcessCpuSeconds();
    auto t0 = std::chrono::steady_clock::now();
    naive_coloured = NaiveColour(project, s);
    naive.push_back(bench::SecondsSince(t0));
    naive_cpu.push_back(bench::ProcessCpuSeconds() - c0);
  }
  const double a = bench::Median(ours), b = bench::Median(naive);
  std::printf("%zu points, 4 images %dx%d, threads %d (0 = all cores)\n", n, cam.width, cam.height, opt.threads);
  std::printf(
      "stationreg ColourStation (z-buffer, maps): %.3f s wall, %.3f s CPU over all threads, %zu points coloured\n", a,
      bench::Median(ours_cpu), coloured);
  std::printf(
      "naive one-pass projection (no visibility, no maps, one thread): %.3f s wall, %.3f s CPU, %zu points coloured\n",
      b, bench::Median(naive_cpu), naive_coloured);
  std::printf("ratio naive / ours: %.2f wall, %.2f CPU\n", b / a, bench::Median(naive_cpu) / bench::Median(ours_cpu));
  return 0;
}
