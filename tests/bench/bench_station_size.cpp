// Registration against station size: a simulated pair (`simulate --stations 2 --seed 3`, the same site and
// layout at every size, only --points-per-station changes) registered at 1, 3, 10 and 30 million points a
// station: per step (load and colour, photo features, planes, the pair's registration) its time and the
// process's peak memory, and each step's accuracy against the simulator's ground truth (the coarse estimate,
// the planes' own solve, the final pose); beside it Open3D's FPFH + RANSAC + point-to-plane ICP on the same
// pair (one thread), until it exceeds its time or memory limit (where it stopped is printed, and it is not run
// on larger stations). Ratios: ours / peer, and ours against the limits (within 0.02 deg and 5 mm at
// every size, a 30M pair within 3 GB peak and 3x the time of the 1M pair).
//
// Run (Release build; the peer needs Debian's python3-open3d):
//   ninja -C build bench_station_size
//   build/bench/bench_station_size [--sizes 1,3,10,30] [--work DIR] [--seed 3] [--threads N] [--no-peer]
//                                  [--peer-seconds 1800] [--peer-mb 6000]
// Simulated projects are kept in DIR/N (reused when present). Each size runs in a child process (this program
// with --child) so that each peak memory is its own; the peer runs under `ulimit -v` and `timeout`.
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "core/io/cloud_io.h"
#include "core/io/project_io.h"
#include "core/pipeline/pipeline.h"
#include "core/sim/simulator.h"

namespace fs = std::filesystem;
using namespace stationreg;

namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

long StatusKb(const char* key) {
  std::ifstream in("/proc/self/status");
  std::string line;
  const size_t n = std::strlen(key);
  while (std::getline(in, line))
    if (line.compare(0, n, key) == 0) return std::atol(line.c_str() + n + 1);
  return -1;
}
double PeakMb() { return StatusKb("VmHWM:") * 1024.0 / 1e6; }
double CpuSeconds() {
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  return ru.ru_utime.tv_sec + ru.ru_utime.tv_usec * 1e-6 + ru.ru_stime.tv_sec + ru.ru_stime.tv_usec * 1e-6;
}

// The child: registers DIR's pair, one line per step: "step NAME SECONDS PEAK_MB ROT_DEG TRANS_MM CPU_SECONDS" (-1
// where a step has no pose; CPU time is the process's over the step, all threads), then "points N" and, with a peer
// folder, writes both clouds there as binary PLY.
int Child(const std::string& project_path, int threads, const std::string& ply_dir) {
  Session session(LoadProject(project_path));
  PipelineOptions o;
  o.threads = threads;
  o.texture.threads = o.planes.threads = o.coarse.surf.threads = o.coarse.match.threads = threads;
  o.geometry_coarse.threads = threads;
  auto t0 = Clock::now();
  double c0 = CpuSeconds();
  auto step = [&](const char* name) {
    std::printf("step %s %.2f %.0f -1 -1 %.2f\n", name, Since(t0), PeakMb(), CpuSeconds() - c0);
    std::fflush(stdout);
    t0 = Clock::now();
    c0 = CpuSeconds();
  };
  for (int i = 0; i < 2; ++i) session.PrepareStationFor(i, o, false, false);
  step("load+colour");
  for (int i = 0; i < 2; ++i) session.PrepareStationFor(i, o, true, false);
  step("features");
  for (int i = 0; i < 2; ++i) session.PrepareStationFor(i, o, true, true);
  step("planes");
  const Project& p = session.project();
  const PairResult r = session.RegisterPair(p.stations[0].id, p.stations[1].id, o);
  const double pair_s = Since(t0), pair_cpu = CpuSeconds() - c0;
  const Mat4 truth = HeldFromFile(
      InverseRigid(*p.stations[0].ground_truth_world_from_station) * *p.stations[1].ground_truth_world_from_station,
      p.stations[0].cloud.shift, p.stations[1].cloud.shift);
  auto line = [](const char* name, double s, double mb, const std::optional<PoseError>& e, double cpu) {
    std::printf("step %s %.2f %.0f %.5f %.3f %.2f\n", name, s, mb, e ? e->rotation_error_deg : -1.0,
                e ? 1000 * e->translation_error_m : -1.0, cpu);
  };
  line("coarse", 0, 0, r.coarse_evaluation, 0);
  std::optional<PoseError> planes;
  if (r.fine && r.fine->success) planes = ComparePoses(r.fine->target_from_source, truth);
  line("fine-planes", 0, 0, planes, 0);
  std::optional<PoseError> final_pose = r.ok ? r.evaluation : r.refused_evaluation;
  line(r.ok ? "pair" : "pair-failed", pair_s, PeakMb(), final_pose, pair_cpu);
  std::printf("method %s\n", r.FineOk() ? ToString(r.fine_decision->method) : "none");
  // The pose in full precision, so that runs can be compared for identical results.
  std::printf("pose");
  for (int i = 0; i < 16; ++i) std::printf(" %.17g", r.target_from_source(i / 4, i % 4));
  std::printf("\n");
  std::printf("points %zu %zu\n", p.stations[0].cloud.size(), p.stations[1].cloud.size());
  std::printf("cpu %.2f\n", CpuSeconds());
  std::fflush(stdout);
  if (!ply_dir.empty()) {
    for (int i = 0; i < 2; ++i) {
      Cloud c;
      c.positions = p.stations[i].cloud.positions;
      WritePly(ply_dir + "/" + p.stations[i].id + ".ply", c);
    }
    std::string m;
    for (int i = 0; i < 16; ++i) m += (i ? "," : "") + std::to_string(truth(i / 4, i % 4));
    std::printf("truth %s\n", m.c_str());
  }
  return 0;
}

struct Step {
  std::string name;
  double seconds = -1, peak_mb = -1, rot_deg = -1, trans_mm = -1, cpu_s = -1;
};
struct Ours {
  bool ran = false;
  std::vector<Step> steps;
  std::string method;
  double total_s = 0, peak_mb = 0, cpu_s = 0, rot_deg = -1, trans_mm = -1;
  bool ok = false;
  size_t points = 0;
  std::string truth;
};

Ours RunOurs(const std::string& self, const std::string& project, int threads, const std::string& ply_dir) {
  Ours o;
  const std::string cmd = "'" + self + "' --child '" + project + "' " + std::to_string(threads) + " '" + ply_dir + "'";
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) return o;
  char buf[4096];
  while (std::fgets(buf, sizeof buf, p)) {
    std::istringstream in(buf);
    std::string what;
    in >> what;
    if (what == "step") {
      Step s;
      in >> s.name >> s.seconds >> s.peak_mb >> s.rot_deg >> s.trans_mm >> s.cpu_s;
      o.steps.push_back(s);
      o.total_s += s.seconds;
      o.peak_mb = std::max(o.peak_mb, s.peak_mb);
      if (s.name == "pair" || s.name == "pair-failed") {
        o.ok = s.name == "pair";
        o.rot_deg = s.rot_deg;
        o.trans_mm = s.trans_mm;
      }
    } else if (what == "method") {
      in >> o.method;
    } else if (what == "points") {
      size_t a = 0, b = 0;
      in >> a >> b;
      o.points = a + b;
    } else if (what == "cpu") {
      in >> o.cpu_s;
    } else if (what == "truth") {
      in >> o.truth;
    }
  }
  o.ran = pclose(p) == 0 && !o.steps.empty();
  return o;
}

struct Peer {
  bool ran = false;
  std::string stopped;  // why it did not finish
  double seconds = 0, peak_mb = 0, rot_deg = -1, trans_mm = -1;
};

// Open3D 0.16's standard pipeline (as peers.md runs it on 7-Scenes, scaled to a construction site: 10 cm
// voxels for the features, normals at 25 cm, FPFH at 50 cm, RANSAC on mutual feature matches with 100k
// iterations, then point-to-plane ICP on 2 cm voxels, 5 cm threshold, 50 iterations), one thread.
Peer RunPeer(const fs::path& dir, const std::string& truth, double limit_s, double limit_mb) {
  Peer r;
  std::ofstream py(dir / "peer_register.py");
  py << "import sys, time, resource, numpy as np, open3d as o3d\n"
        "o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)\n"
        "t0 = time.perf_counter()\n"
        "tgt = o3d.io.read_point_cloud(sys.argv[1]); src = o3d.io.read_point_cloud(sys.argv[2])\n"
        "def prep(c):\n"
        "    d = c.voxel_down_sample(0.10)\n"
        "    d.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.25, max_nn=30))\n"
        "    f = o3d.pipelines.registration.compute_fpfh_feature(d, o3d.geometry.KDTreeSearchParamHybrid(radius=0.5, "
        "max_nn=100))\n"
        "    return d, f\n"
        "td, tf = prep(tgt); sd, sf = prep(src)\n"
        "reg = o3d.pipelines.registration\n"
        "ransac = reg.registration_ransac_based_on_feature_matching(sd, td, sf, tf, True, 0.15,\n"
        "    reg.TransformationEstimationPointToPoint(False), 3,\n"
        "    [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(0.15)],\n"
        "    reg.RANSACConvergenceCriteria(100000, 0.999))\n"
        "tf2 = tgt.voxel_down_sample(0.02); sf2 = src.voxel_down_sample(0.02)\n"
        "del tgt, src\n"
        "tf2.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.06, max_nn=30))\n"
        "icp = reg.registration_icp(sf2, tf2, 0.05, ransac.transformation, reg.TransformationEstimationPointToPlane(),\n"
        "    reg.ICPConvergenceCriteria(max_iteration=50))\n"
        "dt = time.perf_counter() - t0\n"
        "print('result', dt, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, ' '.join(str(x) for x in "
        "icp.transformation.flatten()))\n";
  py.close();
  const long limit_kb = static_cast<long>(limit_mb * 1000.0 / 1.024);
  const std::string cmd = "ulimit -v " + std::to_string(limit_kb) + "; OMP_NUM_THREADS=1 timeout " +
                          std::to_string(static_cast<long>(limit_s)) + " /usr/bin/python3 '" +
                          (dir / "peer_register.py").string() + "' '" + (dir / "S1.ply").string() + "' '" +
                          (dir / "S2.ply").string() + "' 2>&1";
  const auto t0 = Clock::now();
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) {
    r.stopped = "could not start /usr/bin/python3";
    return r;
  }
  char buf[8192];
  std::string out, result;
  while (std::fgets(buf, sizeof buf, p)) {
    out += buf;
    if (std::strncmp(buf, "result ", 7) == 0) result = buf + 7;
  }
  const int status = pclose(p);
  const double wall = Since(t0);
  if (result.empty()) {
    const int code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    if (code == 124) r.stopped = "time limit of " + std::to_string(static_cast<long>(limit_s)) + " s exceeded";
    else if (out.find("MemoryError") != std::string::npos || out.find("bad_alloc") != std::string::npos ||
             out.find("Cannot allocate") != std::string::npos || code == 137 || code == 134 || code == 139)
      r.stopped = "memory limit of " + std::to_string(static_cast<long>(limit_mb)) + " MB exceeded";
    else r.stopped = "failed after " + std::to_string(static_cast<long>(wall)) + " s: " + out.substr(0, 200);
    return r;
  }
  std::istringstream in(result);
  long maxrss = 0;
  Mat4 T;
  in >> r.seconds >> maxrss;
  for (int i = 0; i < 16; ++i) in >> T(i / 4, i % 4);
  r.peak_mb = maxrss * 1024.0 / 1e6;
  Mat4 G;
  std::istringstream tin(truth);
  std::string v;
  for (int i = 0; i < 16 && std::getline(tin, v, ','); ++i) G(i / 4, i % 4) = std::atof(v.c_str());
  const PoseError e = ComparePoses(MakeRigid(ProjectToRotation(T.topLeftCorner<3, 3>()), T.topRightCorner<3, 1>()), G);
  r.rot_deg = e.rotation_error_deg;
  r.trans_mm = 1000 * e.translation_error_m;
  r.ran = true;
  return r;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc >= 5 && std::string(argv[1]) == "--child") return Child(argv[2], std::atoi(argv[3]), argv[4]);
  std::vector<long> sizes = {1, 3, 10, 30};
  std::string work = (fs::temp_directory_path() / "stationreg-bench-station-size").string();
  uint64_t seed = 3;
  int threads = 0;
  bool peer = true;
  double peer_s = 1800, peer_mb = 6000;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() { return i + 1 < argc ? std::string(argv[++i]) : std::string(); };
    if (a == "--sizes") {
      sizes.clear();
      std::stringstream ss(next());
      std::string t;
      while (std::getline(ss, t, ','))
        if (!t.empty()) sizes.push_back(std::atol(t.c_str()));
    } else if (a == "--work") work = next();
    else if (a == "--seed") seed = std::strtoull(next().c_str(), nullptr, 10);
    else if (a == "--threads") threads = std::atoi(next().c_str());
    else if (a == "--no-peer") peer = false;
    else if (a == "--peer-seconds") peer_s = std::atof(next().c_str());
    else if (a == "--peer-mb") peer_mb = std::atof(next().c_str());
    else {
      std::fprintf(stderr, "unknown argument %s\n", a.c_str());
      return 2;
    }
  }
  const double kRotDeg = 0.02, kTransMm = 5.0, kPeakMb = 3000, kTimeRatio = 3.0;
  const std::string self = fs::read_symlink("/proc/self/exe").string();
  std::printf(
      "simulated pair, seed %llu, 2 stations; our threads %d (0 = all cores); peer one thread, limits %.0f s, "
      "%.0f MB\n",
      static_cast<unsigned long long>(seed), threads, peer_s, peer_mb);
  double first_s = -1, first_cpu = -1;
  long first_size = 0;
  bool peer_stopped = !peer;
  for (long m : sizes) {
    sim::SimulationOptions so;
    so.stations = 2;
    so.seed = seed;
    so.points_per_station = m * 1000000;
    const fs::path dir = fs::path(work) / (std::to_string(m) + "M");
    const fs::path project = dir / "site.stationreg.json";
    double sim_s = -1;
    if (!fs::exists(project)) {
      const auto t0 = Clock::now();
      sim::WriteSimulatedProject(so, dir.string());
      sim_s = Since(t0);
    }
    const fs::path peer_dir = dir / "peer";
    if (!peer_stopped) fs::create_directories(peer_dir);
    const Ours o = RunOurs(self, project.string(), threads, peer_stopped ? "" : peer_dir.string());
    std::printf("\n%ldM points a station (%zu in the pair)%s\n", m, o.points,
                sim_s >= 0 ? (", simulated in " + std::to_string(sim_s).substr(0, 5) + " s").c_str() : "");
    if (!o.ran) {
      std::printf("  stationreg failed (see above)\n");
      continue;
    }
    std::printf("  %-14s %9s %9s %10s %10s %9s\n", "step", "time s", "cpu s", "peak MB", "rot deg", "trans mm");
    for (const Step& s : o.steps) {
      std::printf("  %-14s ", s.name.c_str());
      if (s.seconds > 0 || s.peak_mb > 0) std::printf("%9.2f %9.2f %10.0f ", s.seconds, s.cpu_s, s.peak_mb);
      else std::printf("%9s %9s %10s ", "-", "-", "-");
      if (s.rot_deg >= 0) std::printf("%10.4f %9.2f\n", s.rot_deg, s.trans_mm);
      else std::printf("%10s %9s\n", "-", "-");
    }
    if (first_s < 0) {
      first_s = o.total_s;
      first_cpu = o.cpu_s;
      first_size = m;
    }
    const bool acc_ok = o.ok && o.rot_deg <= kRotDeg && o.trans_mm <= kTransMm;
    std::printf(
        "  stationreg: %.2f s (cpu %.2f s), peak %.0f MB, fine %s, %.4f deg %.2f mm -> within %.2f deg and %.0f "
        "mm: %s\n",
        o.total_s, o.cpu_s, o.peak_mb, o.method.c_str(), o.rot_deg, o.trans_mm, kRotDeg, kTransMm,
        acc_ok ? "yes" : "NO");
    std::printf(
        "  ours / limit: time %.2fx (cpu %.2fx) of the %ldM pair (limit %.0fx), peak %.2f of %.0f MB, rotation %.2f, "
        "translation %.2f\n",
        o.total_s / first_s, o.cpu_s / first_cpu, first_size, kTimeRatio, o.peak_mb / kPeakMb, kPeakMb,
        o.rot_deg / kRotDeg, o.trans_mm / kTransMm);
    if (peer_stopped) {
      std::printf("  open3d: not run%s\n", peer ? " (stopped at a smaller size)" : "");
      continue;
    }
    const Peer pr = RunPeer(peer_dir, o.truth, peer_s, peer_mb);
    std::error_code ec;
    fs::remove_all(peer_dir, ec);
    if (!pr.ran) {
      std::printf("  open3d FPFH+RANSAC+ICP: stopped: %s\n", pr.stopped.c_str());
      peer_stopped = true;
      continue;
    }
    std::printf("  open3d FPFH+RANSAC+ICP (1 thread): %.2f s, peak %.0f MB, %.4f deg %.2f mm\n", pr.seconds, pr.peak_mb,
                pr.rot_deg, pr.trans_mm);
    std::printf("  ours / open3d: time %.2fx, peak %.2fx, rotation error %.2fx, translation error %.2fx\n",
                o.total_s / pr.seconds, o.peak_mb / pr.peak_mb, o.rot_deg / std::max(1e-9, pr.rot_deg),
                o.trans_mm / std::max(1e-9, pr.trans_mm));
    std::fflush(stdout);
  }
  return 0;
}
