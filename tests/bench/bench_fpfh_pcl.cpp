// FPFH descriptors side by side: ours (core/registration/geometry_coarse: the geometric coarse step's
// descriptors) and PCL 1.13's pcl::FPFHEstimationOMP, on the same voxel points with the same normals
// and the same feature radius, in the same run. What matters for the coarse step is how many of the
// descriptor matches are right, so each side's descriptors are matched the way the coarse step
// matches them (mutual nearest neighbours in descriptor space) and the matches are checked against
// the pair's ground truth: a match is right when the source point, moved by the true transform, lies
// within two voxels of its target point. Printed per pair: time (wall, CPU), matches, right matches
// and their share, RANSAC-Kabsch on the matches (the coarse step's settings: inliers, rotation and
// translation error against the ground truth), and the ratios ours / PCL.
//
// Differences that stay: PCL takes every neighbour within the radius, ours at most
// feature_max_neighbours (the nearest), so ours costs at most a fixed amount a point in dense regions.
//
// Run (benchmarks on):
//   ninja -C build bench_fpfh_pcl
//   build/bench/bench_fpfh_pcl [--threads T] [--repeat R] [--data DIR] [--max-neighbours N]
//                              [--project FILE.stationreg.json]...
// --max-neighbours: our cap on the neighbours of a descriptor (default: the option's, 100).
// Pairs: the 3DMatch fragment pair in DIR/3dmatch-geotransformer-demo-pair (DIR defaults to
// ../shared/data beside the repository; skipped with a note when absent), and each --project given
// (its first two stations with their ground-truth poses; `stationreg simulate --stations 2 --seed S`
// writes such projects). Without --project, a simulated pair is written to a temporary folder by the
// stationreg executable beside this program (build/stationreg simulate --stations 2 --seed 3).
#include <pcl/features/fpfh_omp.h>
#include <pcl/point_types.h>
#include <pcl/search/kdtree.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include <sys/resource.h>
#include <unistd.h>

#include "core/common/error.h"
#include "core/common/parallel_for.h"
#include "core/geometry/point_grid.h"
#include "core/io/project_io.h"
#include "core/registration/geometry_coarse.h"
#include "tests/bench/bench_support.h"

namespace fs = std::filesystem;
using namespace stationreg;

namespace {

// A NumPy .npy file of float64 rows (format 1.0 or 2.0, little-endian, C order) as rows of `cols`.
std::vector<double> ReadNpy(const std::string& path, size_t cols, size_t* rows) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw InputError(path + ": cannot open");
  char magic[8];
  f.read(magic, 8);
  if (!f || std::memcmp(magic, "\x93NUMPY", 6) != 0) throw InputError(path + ": not a .npy file");
  uint32_t header_len = 0;
  if (magic[6] == 1) {
    uint16_t h = 0;
    f.read(reinterpret_cast<char*>(&h), 2);
    header_len = h;
  } else {
    f.read(reinterpret_cast<char*>(&header_len), 4);
  }
  if (header_len > 65536) throw InputError(path + ": .npy header of " + std::to_string(header_len) + " bytes");
  std::string header(header_len, '\0');
  f.read(header.data(), header_len);
  if (header.find("'<f8'") == std::string::npos || header.find("'fortran_order': False") == std::string::npos)
    throw InputError(path + ": expected little-endian float64 in C order");
  const size_t begin = static_cast<size_t>(f.tellg());
  const size_t size = fs::file_size(path);
  if ((size - begin) % (8 * cols) != 0) throw InputError(path + ": data is not a whole number of rows");
  *rows = (size - begin) / (8 * cols);
  std::vector<double> v(*rows * cols);
  f.read(reinterpret_cast<char*>(v.data()), static_cast<std::streamsize>(v.size() * 8));
  if (!f) throw InputError(path + ": truncated");
  return v;
}

struct BenchPair {
  std::string name;
  Cloud target, source;
  Vec3 target_origin = Vec3::Zero(), source_origin = Vec3::Zero();
  Mat4 target_from_source = Mat4::Identity();  // ground truth
};

Cloud CloudOfRows(const std::vector<double>& v, size_t rows) {
  Cloud c;
  c.Reserve(rows, false, false, false);
  for (size_t i = 0; i < rows; ++i) c.positions.emplace_back(float(v[3 * i]), float(v[3 * i + 1]), float(v[3 * i + 2]));
  return c;
}

bool Load3DMatch(const std::string& dir, BenchPair* p) {
  if (!fs::exists(dir + "/gt.npy")) return false;
  size_t rows = 0;
  const std::vector<double> src = ReadNpy(dir + "/src.npy", 3, &rows);
  p->source = CloudOfRows(src, rows);
  const std::vector<double> ref = ReadNpy(dir + "/ref.npy", 3, &rows);
  p->target = CloudOfRows(ref, rows);
  const std::vector<double> gt = ReadNpy(dir + "/gt.npy", 4, &rows);
  if (rows != 4) throw InputError(dir + "/gt.npy: expected a 4x4 matrix");
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) p->target_from_source(r, c) = gt[4 * r + c];
  p->name = "3DMatch demo pair";
  return true;
}

BenchPair LoadProjectPair(const std::string& path) {
  Project project = LoadProject(path);
  if (project.stations.size() < 2) throw InputError(path + ": needs two stations");
  BenchPair p;
  for (int k = 0; k < 2; ++k) {
    Station& st = project.stations[k];
    if (!st.ground_truth_world_from_station) throw InputError(path + ": station " + st.id + " has no ground truth");
    LoadStationData(project, st);
  }
  p.target = project.stations[0].cloud;
  p.source = project.stations[1].cloud;
  p.target_from_source = InverseRigid(*project.stations[0].ground_truth_world_from_station) *
                         *project.stations[1].ground_truth_world_from_station;
  p.name = fs::path(path).filename().string() + " (" + project.stations[0].id + ", " + project.stations[1].id + ")";
  return p;
}

using Descriptors = std::vector<std::array<float, 33>>;

// PCL's FPFH of `f`'s points with `f`'s normals, radius `radius`.
Descriptors PclFpfh(const GeometryFeatures& f, double radius, int threads) {
  pcl::PointCloud<pcl::PointXYZ>::Ptr pts(new pcl::PointCloud<pcl::PointXYZ>);
  pcl::PointCloud<pcl::Normal>::Ptr nrm(new pcl::PointCloud<pcl::Normal>);
  pts->resize(f.points.size());
  nrm->resize(f.points.size());
  for (size_t i = 0; i < f.points.size(); ++i) {
    (*pts)[i] = pcl::PointXYZ(f.points[i].x(), f.points[i].y(), f.points[i].z());
    (*nrm)[i] = pcl::Normal(f.normals[i].x(), f.normals[i].y(), f.normals[i].z());
  }
  pcl::FPFHEstimationOMP<pcl::PointXYZ, pcl::Normal, pcl::FPFHSignature33> est(threads);
  est.setInputCloud(pts);
  est.setInputNormals(nrm);
  est.setSearchMethod(pcl::search::KdTree<pcl::PointXYZ>::Ptr(new pcl::search::KdTree<pcl::PointXYZ>));
  est.setRadiusSearch(radius);
  pcl::PointCloud<pcl::FPFHSignature33> out;
  est.compute(out);
  Descriptors d(out.size());
  for (size_t i = 0; i < out.size(); ++i)
    for (int k = 0; k < 33; ++k) d[i][k] = std::isfinite(out[i].histogram[k]) ? out[i].histogram[k] : 0.0f;
  return d;
}

float Dist2(const std::array<float, 33>& a, const std::array<float, 33>& b) {
  float s = 0;
  for (int k = 0; k < 33; ++k) {
    const float d = a[k] - b[k];
    s += d * d;
  }
  return s;
}

// The nearest descriptor of `from[i]` in `to` (brute force, the same for both sides).
std::vector<int> Nearest(const Descriptors& from, const Descriptors& to, int threads) {
  std::vector<int> nn(from.size(), -1);
  ParallelRanges(static_cast<int>(from.size()), 64, threads, [&](int b, int e) {
    for (int i = b; i < e; ++i) {
      float best = std::numeric_limits<float>::max();
      for (size_t j = 0; j < to.size(); ++j) {
        const float d = Dist2(from[i], to[j]);
        if (d < best) {
          best = d;
          nn[i] = static_cast<int>(j);
        }
      }
    }
  });
  return nn;
}

struct MatchQuality {
  int matches = 0, right = 0;
  // RANSAC-Kabsch (the geometric coarse step's settings) on the matches: its inliers and its error.
  bool ransac_ok = false;
  int ransac_inliers = 0;
  PoseError error;
};

MatchQuality Quality(const GeometryFeatures& t, const Descriptors& td, const GeometryFeatures& s, const Descriptors& sd,
                     const Mat4& target_from_source, double tolerance, int threads, const GeometryCoarseOptions& o) {
  const std::vector<int> st = Nearest(sd, td, threads), ts = Nearest(td, sd, threads);
  MatchQuality q;
  std::vector<Vec3> src, dst;
  const Eigen::Matrix3f R = target_from_source.topLeftCorner<3, 3>().cast<float>();
  const Eigen::Vector3f tr = target_from_source.topRightCorner<3, 1>().cast<float>();
  for (size_t i = 0; i < st.size(); ++i) {
    if (st[i] < 0 || ts[st[i]] != static_cast<int>(i)) continue;
    ++q.matches;
    if ((R * s.points[i] + tr - t.points[st[i]]).norm() <= tolerance) ++q.right;
    src.push_back(s.points[i].cast<double>());
    dst.push_back(t.points[st[i]].cast<double>());
  }
  RansacKabschOptions ro = o.ransac;
  ro.inlier_threshold_m = o.inlier_threshold_voxels * t.voxel_m;
  const RansacKabschResult r = RansacKabsch(src, dst, ro);
  q.ransac_ok = r.success;
  q.ransac_inliers = static_cast<int>(r.inliers.size());
  q.error = ComparePoses(r.target_from_source, target_from_source);
  return q;
}

struct SideFigures {
  double wall = 0, cpu = 0;
  MatchQuality q;
};

void RunPair(const BenchPair& p, int threads, int repeat, int max_neighbours) {
  GeometryCoarseOptions o;
  o.threads = threads;
  if (max_neighbours > 0) o.feature_max_neighbours = max_neighbours;
  const double voxel = GeometryVoxel(p.target, p.source, o);
  const double radius = o.feature_radius_voxels * voxel;
  std::printf(
      "\n%s: %zu and %zu points, voxel %.4f m, feature radius %.4f m (ours: at most %d neighbours), %d thread%s, median of %d\n",
      p.name.c_str(), p.target.positions.size(), p.source.positions.size(), voxel, radius, o.feature_max_neighbours,
      threads, threads == 1 ? "" : "s", repeat);
  // Ours: the whole ComputeGeometryFeatures (voxel averages, normals, descriptors); PCL: descriptors
  // only, on our points and normals (so PCL is given the subsampling and normals for free).
  std::vector<double> ours_wall, ours_cpu, pcl_wall, pcl_cpu;
  GeometryFeatures ft, fs;
  Descriptors pt, ps;
  for (int r = 0; r < repeat; ++r) {
    double w = bench::WallNow(), c = bench::ProcessCpuSeconds();
    ft = ComputeGeometryFeatures(p.target, p.target_origin, voxel, o);
    fs = ComputeGeometryFeatures(p.source, p.source_origin, voxel, o);
    ours_wall.push_back(bench::WallNow() - w);
    ours_cpu.push_back(bench::ProcessCpuSeconds() - c);
    w = bench::WallNow();
    c = bench::ProcessCpuSeconds();
    pt = PclFpfh(ft, radius, threads);
    ps = PclFpfh(fs, radius, threads);
    pcl_wall.push_back(bench::WallNow() - w);
    pcl_cpu.push_back(bench::ProcessCpuSeconds() - c);
  }
  const double tolerance = 2.0 * voxel;
  SideFigures ours{bench::Median(ours_wall), bench::Median(ours_cpu),
                   Quality(ft, ft.descriptors, fs, fs.descriptors, p.target_from_source, tolerance, threads, o)};
  SideFigures pcl{bench::Median(pcl_wall), bench::Median(pcl_cpu),
                  Quality(ft, pt, fs, ps, p.target_from_source, tolerance, threads, o)};
  std::printf("  %-34s %9s %9s %8s %8s %8s %9s %9s %9s\n", "", "wall s", "CPU s", "matches", "right", "share",
              "RANSAC in", "rot deg", "trans m");
  auto row = [](const char* name, const SideFigures& f) {
    std::printf("  %-34s %9.3f %9.3f %8d %8d %7.1f%% %9d %9.3f %9.3f%s\n", name, f.wall, f.cpu, f.q.matches, f.q.right,
                f.q.matches ? 100.0 * f.q.right / f.q.matches : 0.0, f.q.ransac_inliers, f.q.error.rotation_error_deg,
                f.q.error.translation_error_m, f.q.ransac_ok ? "" : " (RANSAC refused)");
  };
  row("ours (subsample+normals+FPFH)", ours);
  row("PCL FPFHEstimationOMP (FPFH only)", pcl);
  std::printf("  ratio ours/PCL: time %.2fx (CPU %.2fx), right matches %.2fx, share %.2fx\n", ours.wall / pcl.wall,
              ours.cpu / pcl.cpu, pcl.q.right ? double(ours.q.right) / pcl.q.right : 0.0,
              (pcl.q.matches && ours.q.matches && pcl.q.right)
                  ? (double(ours.q.right) / ours.q.matches) / (double(pcl.q.right) / pcl.q.matches)
                  : 0.0);
}

}  // namespace

int main(int argc, char** argv) {
  int threads = 2, repeat = 3, max_neighbours = 0;
  std::string data = (fs::path(argv[0]).parent_path() / "../../../shared/data").lexically_normal().string();
  std::vector<std::string> projects;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "bench_fpfh_pcl: %s needs a value\n", a.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--threads") threads = std::max(1, std::atoi(next().c_str()));
    else if (a == "--repeat") repeat = std::max(1, std::atoi(next().c_str()));
    else if (a == "--data") data = next();
    else if (a == "--max-neighbours") max_neighbours = std::atoi(next().c_str());
    else if (a == "--project") projects.push_back(next());
    else {
      std::fprintf(
          stderr,
          "usage: bench_fpfh_pcl [--threads T] [--repeat R] [--data DIR] [--max-neighbours N] [--project FILE.stationreg.json]...\n");
      return 2;
    }
  }
  try {
    std::printf("FPFH descriptors: ours against PCL %s's FPFHEstimationOMP, same points, normals and radius\n",
                PCL_VERSION_PRETTY);
    std::printf("(a match is right when the true transform puts the source point within 2 voxels of its target)\n");
    BenchPair m;
    if (Load3DMatch(data + "/3dmatch-geotransformer-demo-pair", &m)) RunPair(m, threads, repeat, max_neighbours);
    else std::printf("\n3DMatch pair: skipped, %s/3dmatch-geotransformer-demo-pair is absent\n", data.c_str());
    std::string scratch;
    if (projects.empty()) {
      char tmpl[] = "/tmp/bench_fpfh_pcl-XXXXXX";
      if (!mkdtemp(tmpl)) throw std::runtime_error("cannot make a temporary folder");
      scratch = tmpl;
      const std::string exe = (fs::path(argv[0]).parent_path() / "../stationreg").string();
      const std::string cmd = exe + " simulate --out " + scratch + " --stations 2 --seed 3 --quiet > /dev/null";
      if (std::system(cmd.c_str()) != 0) throw std::runtime_error("failed: " + cmd);
      for (const auto& e : fs::directory_iterator(scratch))
        if (e.path().string().find(".stationreg.json") != std::string::npos) projects.push_back(e.path().string());
    }
    for (const std::string& p : projects) RunPair(LoadProjectPair(p), threads, repeat, max_neighbours);
    if (!scratch.empty()) fs::remove_all(scratch);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_fpfh_pcl: %s\n", e.what());
    return 1;
  }
  return 0;
}
