// Frame times of the 3D view while orbiting large clouds on the software renderer, with the level
// of detail on and off (off is the plain VTK point rendering every frame, the reference the level
// of detail is measured against).
//
// Run (needs an X display; Mesa llvmpipe under Xvfb is the case that matters):
//   Xvfb :91 -screen 0 1600x1000x24 &   DISPLAY=:91 BUILD/bench/bench_frames [--points 1000000,10000000]
//        [--frames 12] [--budget 300000] [--width 1170] [--height 600]
//
// With --octree DIR: clouds of the given sizes are written to DIR (PLY, streamed; reused when there),
// their octrees built once (the build timed), then each is opened from its cache and drawn out of core:
// time to the first picture, frame times while orbiting, frame times while a registration runs in the
// background (`stationreg register` on a small simulated pair, --stationreg PATH), resident memory;
// beside it the same view from the cloud held in memory with the in-memory level of detail (SetLod),
// for the sizes that fit in half the memory available (--compare-max N to limit it).
//   DISPLAY=:91 BUILD/bench/bench_frames --octree /tmp/frames --points 10000000,100000000
//        [--memory-mb 1024] [--rest-budget 1000000] [--keep]
// --target-ms MS (default 100, the window's default): the moving frame target the budget adapts to
// (ui/frame_budget.h); 0: the fixed moving budget. Each run prints its frame times against the 100 ms
// limit (and 10 frames/s while orbiting) and the points a moving frame drew.
#define GL_GLEXT_PROTOTYPES 1
#include <GLFW/glfw3.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <sstream>
#include <string>
#include <vector>

#include <malloc.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <filesystem>
#include <fstream>
#include <thread>

#include "core/io/cloud_io.h"
#include "core/io/octree.h"
#include "ui/controller.h"
#include "ui/scene.h"

namespace {

// A room-like synthetic cloud: floor, ceiling, four walls and a few boxes, with colour.
stationreg::Cloud MakeCloud(size_t n, uint64_t seed = 88172645463325252ull) {
  stationreg::Cloud c;
  c.positions.resize(n);
  c.colors.resize(n);
  c.intensity.resize(n);
  uint64_t s = seed;
  auto rnd = [&]() {
    s ^= s << 13;
    s ^= s >> 7;
    s ^= s << 17;
    return float((s >> 11) * (1.0 / 9007199254740992.0));
  };
  for (size_t i = 0; i < n; ++i) {
    const int face = int(rnd() * 7);
    float x = rnd() * 12 - 6, y = rnd() * 9 - 4.5f, z = rnd() * 3;
    switch (face) {
      case 0: z = 0; break;
      case 1: z = 3; break;
      case 2: x = -6; break;
      case 3: x = 6; break;
      case 4: y = -4.5f; break;
      case 5: y = 4.5f; break;
      default:
        x = 1 + rnd();
        y = -1 + rnd() * 0.5f;
        z = rnd() * 1.2f;
        break;
    }
    c.positions[i] = {x, y, z};
    c.colors[i] = {uint8_t(80 + 40 * face % 170), uint8_t(120 + 17 * face), uint8_t(200 - 25 * face)};
    c.intensity[i] = rnd();
  }
  return c;
}

using Clock = std::chrono::steady_clock;
bool g_each = false;  // --each: every frame's time and points
double Ms(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }

// VmRSS / VmHWM / MemAvailable in MB.
double ProcField(const char* file, const char* key) {
  std::ifstream f(file);
  std::string line;
  while (std::getline(f, line))
    if (line.rfind(key, 0) == 0) return std::atof(line.c_str() + std::strlen(key)) / 1024.0;
  return 0;
}

// The same room as MakeCloud, streamed to a binary PLY chunk by chunk (x y z float, rgb, intensity).
void WriteRoomPly(const std::string& path, size_t n) {
  const std::string tmp = path + ".part";
  {
    std::ofstream f(tmp, std::ios::binary);
    f << "ply\nformat binary_little_endian 1.0\nelement vertex " << n
      << "\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\n"
         "property uchar blue\nproperty float intensity\nend_header\n";
    const size_t chunk = 1 << 20;
    std::vector<char> buf;
    size_t done = 0;
    uint64_t seed = 88172645463325252ull;
    while (done < n) {
      const size_t k = std::min(chunk, n - done);
      stationreg::Cloud c = MakeCloud(k, seed);
      buf.resize(k * 19);
      char* d = buf.data();
      for (size_t i = 0; i < k; ++i) {
        std::memcpy(d, c.positions[i].data(), 12);
        std::memcpy(d + 12, c.colors[i].data(), 3);
        std::memcpy(d + 15, &c.intensity[i], 4);
        d += 19;
      }
      f.write(buf.data(), std::streamsize(buf.size()));
      done += k;
      seed = seed * 6364136223846793005ull + 1442695040888963407ull;
    }
    if (!f) throw std::runtime_error(tmp + ": write error (disk full?)");
  }
  std::filesystem::rename(tmp, path);
}

double CpuMs() {
  timespec t;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return t.tv_sec * 1e3 + t.tv_nsec / 1e6;
}

struct FrameStats {
  double mean = 0, max = 0, cpu = 0;  // wall ms a frame (mean, max), process CPU ms a frame
  int over100 = 0, n = 0;
  double points = 0;              // drawn a frame (mean)
  double select = 0, upload = 0;  // octree: node selection, new draw buffers (ms a frame, mean)
  size_t min_points = 0, max_points = 0;
};

double Load1() {
  double l = 0;
  std::ifstream f("/proc/loadavg");
  f >> l;
  return l;
}

// One run against the limits: frames within 100 ms, orbit above 10 frames/s.
void PrintLimits(size_t n, const char* view, const char* run, const FrameStats& st) {
  if (st.n == 0) return;
  std::printf(
      "%11zu %-9s %-6s mean %6.1f ms (%4.1f frames/s, limit >10: %s), max %6.1f ms (%.2fx the 100 ms limit: %s), "
      "%d of %d over; points a frame %.0f (%zu..%zu); node selection %.2f ms, new draw buffers %.1f ms a frame; "
      "load %.2f\n",
      n, view, run, st.mean, 1000.0 / std::max(1e-9, st.mean), st.mean < 100 ? "met" : "NOT met", st.max,
      st.max / 100.0, st.max <= 100 ? "met" : "NOT met", st.over100, st.n, st.points, st.min_points, st.max_points,
      st.select, st.upload, Load1());
}

template <class F>
FrameStats Frames(stationreg::ui::Scene& scene, int frames, F&& before) {
  FrameStats st;
  double sum = 0, points = 0;
  const double c0 = CpuMs();
  st.min_points = size_t(-1);
  for (int f = 0; f < frames; ++f) {
    before();
    scene.Orbit(3.0);
    const auto t0 = Clock::now();
    scene.Render(true);
    const double ms = Ms(t0);
    sum += ms;
    st.max = std::max(st.max, ms);
    if (ms > 100) ++st.over100;
    const size_t p = scene.last_drawn_points();
    if (g_each)
      std::printf("#   frame %2d: %6.1f ms, %zu points, next moving budget %zu\n", f, ms, p, scene.moving_budget());
    points += double(p);
    st.min_points = std::min(st.min_points, p);
    st.max_points = std::max(st.max_points, p);
    st.select += scene.octree_stats().select_ms / std::max(1, frames);
    st.upload += scene.octree_stats().upload_ms / std::max(1, frames);
    glfwPollEvents();
  }
  st.n = frames;
  if (frames == 0) st.min_points = 0;
  st.points = points / std::max(1, frames);
  st.mean = sum / std::max(1, frames);
  st.cpu = (CpuMs() - c0) / std::max(1, frames);
  return st;
}

// A registration in the background: `stationreg register` on a simulated pair, restarted until stopped.
class BackgroundRegistration {
 public:
  BackgroundRegistration(const std::string& stationreg, const std::string& dir) : exe_(stationreg), dir_(dir) {}
  bool Prepare() {
    if (exe_.empty() || ::access(exe_.c_str(), X_OK) != 0) return false;
    if (!std::filesystem::exists(dir_ + "/pair/site.stationreg.json")) {
      const std::string cmd = exe_ + " simulate --out " + dir_ + "/pair --stations 2 --seed 3 --points-per-station " +
                              "1000000 --quiet > /dev/null 2>&1";
      if (std::system(cmd.c_str()) != 0) return false;
    }
    return true;
  }
  void Start() {
    stop_ = false;
    thread_ = std::thread([this] {
      while (!stop_) {
        // At the priority the window gives its own jobs (kJobNiceness below its drawing).
        const std::string cmd = "nice -n " + std::to_string(stationreg::ui::kJobNiceness) + " " + exe_ + " register " +
                                dir_ + "/pair/site.stationreg.json --json " + dir_ +
                                "/pair/result.json > /dev/null 2>&1";
        if (std::system(cmd.c_str()) != 0) {
          failed_ = true;
          return;
        }
        ++runs_;
      }
    });
    std::this_thread::sleep_for(std::chrono::milliseconds(1500));  // loading done, registering
  }
  void Stop() {
    stop_ = true;
    if (thread_.joinable()) thread_.join();
  }
  bool failed() const { return failed_; }

 private:
  std::string exe_, dir_;
  std::thread thread_;
  std::atomic<bool> stop_{false}, failed_{false};
  std::atomic<int> runs_{0};
};

int RunOctree(const std::string& dir, const std::vector<size_t>& sizes, int frames, int width, int height,
              size_t budget, size_t rest_budget, size_t memory_mb, size_t compare_max, bool keep,
              const std::string& stationreg, double target_ms) {
  std::filesystem::create_directories(dir);
  BackgroundRegistration reg(stationreg, dir);
  const bool have_reg = reg.Prepare();
  if (!have_reg) std::printf("no background registration (stationreg binary not found at '%s')\n", stationreg.c_str());
  std::printf("view %dx%d, %d orbit frames a run, moving budget %zu points, rest budget %zu, memory budget %zu MB\n",
              width, height, frames, budget, rest_budget, memory_mb);
  if (target_ms > 0)
    std::printf("moving frame target %.0f ms: the moving budget adapts to the frame times measured (at most %zu)\n",
                target_ms, budget);
  else std::printf("moving frame target off: every moving frame draws up to %zu points\n", budget);
  std::printf("load average at start: %.2f\n", Load1());
  std::printf(
      "limits: first picture within 2000 ms of opening a cached octree; frames (orbit, and while a registration "
      "runs) within 100 ms. 'cpu ms' is the process's CPU a frame (the renderer's threads included), the "
      "figure a shared machine does not inflate\n");
  if (have_reg)
    std::printf("the background registration runs %d nice steps below the view, as the window's jobs do\n",
                stationreg::ui::kJobNiceness);
  std::printf("%11s %-9s %9s %9s %10s %10s %9s %8s %8s %10s %10s %8s %9s\n", "points", "view", "build s", "open ms",
              "1st pic ms", "detail ms", "orbit ms", "cpu ms", "max ms", "w/reg ms", "w/reg max", ">100ms", "RSS MB");
  for (size_t n : sizes) {
    const std::string ply = dir + "/room_" + std::to_string(n) + ".ply";
    const std::string cache = dir + "/room_" + std::to_string(n) + ".octree";
    if (!std::filesystem::exists(ply)) {
      const auto t0 = Clock::now();
      WriteRoomPly(ply, n);
      std::printf("# wrote %s in %.1f s\n", ply.c_str(), Ms(t0) / 1000);
    }
    malloc_trim(0);
    stationreg::OctreeOptions o;
    stationreg::OctreeBuildStats bs;
    {
      stationreg::OpenOrBuildOctree(ply, cache, o, nullptr, &bs);
      if (!bs.reused)
        std::printf("# octree of %zu points: %zu nodes, %d spill passes, built in %.1f s\n", bs.points, bs.nodes,
                    bs.spill_passes, bs.build_seconds);
    }
    const std::string build_s = bs.reused ? std::string("cached") : std::to_string(bs.build_seconds).substr(0, 6);
    FrameStats orbit, busy;
    double open_ms = 0, first_ms = 0, detail_ms = 0, rss = 0;
    {
      stationreg::ui::Scene scene;
      scene.Initialize(width, height);
      scene.SetLod(true, budget);
      scene.SetLodTarget(target_ms);
      scene.SetRestBudget(rest_budget);
      scene.SetMemoryBudget(memory_mb << 20);
      const auto t0 = Clock::now();
      auto tree = stationreg::OpenOrBuildOctree(ply, cache, o);
      scene.SetStationOctree(0, tree, {}, 0);
      open_ms = Ms(t0);
      scene.ApplyCamera(stationreg::ui::CameraPreset::kFit);
      while (true) {
        scene.Render(true);
        glfwPollEvents();
        if (scene.octree_stats().points_drawn > 0) break;
        if (Ms(t0) > 60000) break;
      }
      first_ms = Ms(t0);
      while (scene.NeedsRefine() && Ms(t0) < 120000) {
        scene.Render();
        glfwPollEvents();
      }
      detail_ms = Ms(t0);
      orbit = Frames(scene, frames, [] {});
      malloc_trim(0);  // what earlier sizes freed is not counted
      rss = ProcField("/proc/self/status", "VmRSS:");
      if (have_reg) {
        reg.Start();
        scene.SetBackgroundWork(true);  // as the window does while its job runs
        busy = Frames(scene, frames, [] {});
        reg.Stop();
        scene.SetBackgroundWork(false);
      }
    }
    std::printf("%11zu %-9s %9s %9.0f %10.0f %10.0f %9.1f %8.1f %8.1f %10.1f %10.1f %8d %9.0f\n", n, "octree",
                build_s.c_str(), open_ms, first_ms, detail_ms, orbit.mean, orbit.cpu, orbit.max, busy.mean, busy.max,
                orbit.over100 + busy.over100, rss);
    PrintLimits(n, "octree", "orbit", orbit);
    PrintLimits(n, "octree", "w/reg", busy);
    std::fflush(stdout);
    // The same view from the cloud in memory with the in-memory level of detail.
    const double avail = ProcField("/proc/meminfo", "MemAvailable:");
    const double need = double(n) * 90 / 1048576.0;  // cloud, the scene's copies and the draw buffers
    if (n > compare_max || need > avail / 2) {
      std::printf("%11zu %-9s not run: needs about %.0f MB, %.0f MB available (limit: half)\n", n, "in-memory", need,
                  avail);
    } else {
      FrameStats mo, mb;
      double mfirst = 0, mrss = 0;
      {
        stationreg::ui::Scene scene;
        scene.Initialize(width, height);
        const auto t0 = Clock::now();
        {
          const stationreg::Cloud cloud = stationreg::ReadCloudFile(ply);
          scene.SetStation(0, cloud, {}, 0);
        }
        scene.SetLod(true, budget);
        scene.SetLodTarget(target_ms);
        scene.ApplyCamera(stationreg::ui::CameraPreset::kFit);
        scene.Render(true);
        mfirst = Ms(t0);
        scene.Orbit(1.0);
        scene.Render(true);  // the subsample's buffers
        mo = Frames(scene, frames, [] {});
        malloc_trim(0);
        mrss = ProcField("/proc/self/status", "VmRSS:");
        if (have_reg) {
          reg.Start();
          scene.SetBackgroundWork(true);
          mb = Frames(scene, frames, [] {});
          reg.Stop();
          scene.SetBackgroundWork(false);
        }
      }
      std::printf("%11zu %-9s %9s %9s %10.0f %10s %9.1f %8.1f %8.1f %10.1f %10.1f %8d %9.0f\n", n, "in-memory", "-",
                  "-", mfirst, "-", mo.mean, mo.cpu, mo.max, mb.mean, mb.max, mo.over100 + mb.over100, mrss);
      PrintLimits(n, "in-memory", "orbit", mo);
      PrintLimits(n, "in-memory", "w/reg", mb);
      std::printf("%11zu ratio in-memory/octree: first picture %.1fx, orbit frame %.1fx, resident memory %.1fx\n", n,
                  mfirst / first_ms, mo.mean / orbit.mean, mrss / rss);
    }
    std::fflush(stdout);
    if (!keep) {
      std::filesystem::remove(ply);
      std::filesystem::remove(cache);
    }
  }
  if (reg.failed()) std::printf("note: the background registration failed\n");
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<size_t> sizes = {1000000, 10000000};
  int frames = 12, width = 1170, height = 600;
  size_t budget = 300000, rest_budget = 1000000, memory_mb = 1024, compare_max = size_t(-1);
  double target_ms = 100;
  std::string octree_dir;
  bool keep = false;
  std::string stationreg = (std::filesystem::path(argv[0]).parent_path().parent_path() / "stationreg").string();
  for (int i = 1; i < argc; ++i) {
    if (std::string(argv[i]) == "--help" || std::string(argv[i]) == "-h") {
      std::printf(
          "usage: bench_frames [--points N[,N...]] [--frames N] [--budget POINTS] [--width W] [--height H]\n"
          "                    [--octree DIR [--rest-budget POINTS] [--memory-mb MB] [--compare-max POINTS]\n"
          "                     [--stationreg PATH] [--keep]] [--target-ms MS] [--each]\n"
          "Frame times of the 3D view under the display in DISPLAY (Xvfb). Without --octree: the in-memory view\n"
          "with and without its level of detail (default sizes 1M and 10M points). With --octree: clouds\n"
          "generated in DIR, drawn from their octree beside the in-memory view up to --compare-max points:\n"
          "first picture, orbit frames, frames while `stationreg register` runs in the background, memory.\n"
          "--target-ms: the moving frame target the moving budget adapts to (default 100; 0: fixed budget).\n"
          "--each: every orbit frame's time and points.\n");
      return 0;
    }
    if (std::string(argv[i]) == "--keep" || std::string(argv[i]) == "--each") {
      (std::string(argv[i]) == "--keep" ? keep : g_each) = true;
      for (int j = i; j + 1 < argc; ++j) argv[j] = argv[j + 1];
      --argc;
      --i;
    }
  }
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string k = argv[i], v = argv[i + 1];
    if (k == "--octree") {
      octree_dir = v;
    } else if (k == "--rest-budget") {
      rest_budget = std::stoull(v);
    } else if (k == "--memory-mb") {
      memory_mb = std::stoull(v);
    } else if (k == "--target-ms") {
      target_ms = std::stod(v);
    } else if (k == "--compare-max") {
      compare_max = std::stoull(v);
    } else if (k == "--stationreg") {
      stationreg = v;
    } else if (k == "--points") {
      sizes.clear();
      std::stringstream ss(v);
      for (std::string t; std::getline(ss, t, ',');) sizes.push_back(std::stoull(t));
    } else if (k == "--frames") {
      frames = std::stoi(v);
    } else if (k == "--budget") {
      budget = std::stoull(v);
    } else if (k == "--width") {
      width = std::stoi(v);
    } else if (k == "--height") {
      height = std::stoi(v);
    } else {
      std::fprintf(stderr, "unknown option %s\n", k.c_str());
      return 2;
    }
  }
  if (!glfwInit()) {
    std::fprintf(stderr, "bench_frames: no display (run under Xvfb with DISPLAY set)\n");
    return 2;
  }
  glfwWindowHint(GLFW_CONTEXT_VERSION_MAJOR, 3);
  glfwWindowHint(GLFW_CONTEXT_VERSION_MINOR, 2);
  glfwWindowHint(GLFW_OPENGL_PROFILE, GLFW_OPENGL_CORE_PROFILE);
  glfwWindowHint(GLFW_OPENGL_FORWARD_COMPAT, GL_TRUE);
  GLFWwindow* win = glfwCreateWindow(width, height, "bench_frames", nullptr, nullptr);
  if (!win) return 2;
  glfwMakeContextCurrent(win);
  glfwSwapInterval(0);
  std::printf("GL renderer: %s\n", reinterpret_cast<const char*>(glGetString(GL_RENDERER)));
  if (!octree_dir.empty()) {
    const int rc = RunOctree(octree_dir, sizes, frames, width, height, budget, rest_budget, memory_mb, compare_max,
                             keep, stationreg, target_ms);
    glfwDestroyWindow(win);
    glfwTerminate();
    return rc;
  }
  std::printf("view %dx%d, %d orbit frames per run, moving budget %zu points\n", width, height, frames, budget);
  std::printf("%12s  %14s  %14s  %14s  %8s  %14s  %10s\n", "points", "LOD off ms/fr", "LOD on ms/fr", "rest frame ms",
              "speed-up", "upload+1st ms", "pick ms");
  {
    stationreg::ui::Scene scene;
    scene.Initialize(width, height);
    for (size_t n : sizes) {
      const stationreg::Cloud cloud = MakeCloud(n);
      auto t0 = std::chrono::steady_clock::now();
      scene.ClearStations();
      scene.SetStation(0, cloud, {}, 0);
      scene.ApplyCamera(stationreg::ui::CameraPreset::kFit);
      scene.SetLod(false, budget);
      scene.Render(true);
      const double first = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
      double ms[2] = {0, 0};
      double rest = 0;
      for (int lod = 0; lod < 2; ++lod) {
        scene.SetLod(lod == 1, budget);
        scene.Orbit(1.0);
        scene.Render(true);  // warm-up: uploads the subsample's buffers
        double sum = 0;
        for (int f = 0; f < frames; ++f) {
          scene.Orbit(3.0);
          scene.Render(true);
          sum += scene.last_render_ms();
          glfwPollEvents();
        }
        ms[lod] = sum / frames;
        if (lod == 1) {
          // At rest the full cloud is drawn again.
          const auto until = std::chrono::steady_clock::now() + std::chrono::milliseconds(300);
          while (std::chrono::steady_clock::now() < until) glfwPollEvents();
          scene.Render(true);
          rest = scene.last_render_ms();
        }
      }
      // A click in the view: the point under the centre of the view, over the full cloud.
      const auto p0 = std::chrono::steady_clock::now();
      const auto pick = scene.PickPoint(width / 2.0, height / 2.0);
      const double pick_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - p0).count();
      std::printf("%12zu  %14.1f  %14.1f  %14.1f  %7.1fx  %14.1f  %10.1f%s\n", n, ms[0], ms[1], rest, ms[0] / ms[1],
                  first, pick_ms, pick.station < 0 ? " (nothing under the cursor)" : "");
      std::fflush(stdout);
    }
  }
  glfwDestroyWindow(win);
  glfwTerminate();
  return 0;
}
