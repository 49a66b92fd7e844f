// Whole sites with automatic pairs: simulated sites of N stations listed in a shuffled order with no
// pairs ("pairs": "auto"), registered in one run with the preparation cache, then again from the cache;
// beside it the naive way, every pair of the smallest site registered (all-pairs).
// Run: ninja -C BUILD bench_site && nice BUILD/bench/bench_site [--sizes 10,30,60] [--points N]
//      [--photos N] [--threads N] [--seed S] [--work DIR] [--no-naive] [--site street|corner]
//      [--set NAME=VALUE]... (a registration option of `stationreg options`, for every run)
// (defaults: sizes 10,30,60, 100000 points and 3 photos of 480x360 a station, all cores, seed 11,
// work folder under the system temporary folder; simulated sites are kept there and reused).
// Per size it prints:
// - pairs: candidates tried, links accepted, the truly overlapping pairs (under the ground-truth
//   poses at least min_overlap (5%) of one station's sample points lie within overlap_distance_m
//   (5 cm) of the other's, the pipeline's own overlap test) and the recall of accepted links among
//   them; false links: accepted links between stations that do not overlap, or whose transform is
//   off the ground truth by more than the loop check's limits (1 deg / 5 cm): must be 0;
// - stations registered, and within 0.05 deg and 1 cm of the ground truth (relative to the reference);
// - wall time, CPU time, time per station, and peak resident memory of the run (each run is a process of
//   its own, this program started again, so the peaks do not mix);
// - the second run from the cache: its time, how much faster it is, the pairs it reused, and whether its
//   result is identical to the first run's (timings aside);
// - planning alone from a fresh cache (every station prepared and summarised, then released): its peak
//   memory, against the whole run's.
// --site street (the default): the stations walk the street along both facades of a building as long as
// the walk needs (core/sim/site.h SiteShape), so each overlaps only the stations near it, some only through
// a gap between containers; up to 300 stations. --site corner: every station on an arc in front of one
// building corner (nearly every pair overlaps), up to 50 stations; a larger size is reported as not run.
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <string>
#include <unordered_map>
#include <vector>

#include "core/common/error.h"
#include "core/io/project_io.h"
#include "core/pipeline/jobs.h"
#include "core/pipeline/options_table.h"
#include "core/pipeline/pipeline.h"
#include "core/pipeline/station_cache.h"
#include "core/sim/simulator.h"

namespace {

using namespace stationreg;
namespace fs = std::filesystem;
using nlohmann::json;

double Seconds(std::chrono::steady_clock::time_point a) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - a).count();
}

struct RunStats {
  bool ok = false;
  double wall_s = 0, cpu_s = 0, peak_mb = 0;
  int cache_hits = 0, cache_written = 0, pairs_reused = 0, pairs_registered = 0;
  std::string error;
};

// The peak resident memory of this process image (VmHWM), in MB; 0 when unknown.
double PeakMb() {
  std::ifstream in("/proc/self/status");
  for (std::string line; std::getline(in, line);)
    if (line.rfind("VmHWM:", 0) == 0) return std::atof(line.c_str() + 6) / 1024.0;
  return 0;
}

// The work of one run, in a process of its own (bench_site --child-run ...): registers `project_path` (or
// only plans it) with the cache and writes the result and the stats.
int ChildRun(const std::string& project_path, const std::string& cache_dir, const std::string& result_path, int threads,
             bool plan_only, const std::string& sets) {
  const std::string stats_path = result_path + ".stats";
  try {
    Session s(LoadProject(project_path));
    auto cache = std::make_shared<StationCache>(cache_dir);
    s.UseCache(cache);
    PipelineOptions o;
    std::stringstream ss(sets);
    for (std::string set; std::getline(ss, set, '\n');) {
      const size_t eq = set.find('=');
      if (eq != std::string::npos) SetOption(&o, set.substr(0, eq), set.substr(eq + 1));
    }
    o.threads = threads;
    if (plan_only) {
      const JobPlan plan = PlanProject(s, o);
      WritePlan(result_path, plan);
    } else {
      const ProjectResult r = s.RegisterProject(o);
      WriteResultJson(result_path, r);
    }
    std::ofstream(stats_path) << cache->stats().hits << " " << cache->stats().written << " "
                              << cache->stats().pairs_reused << " " << cache->stats().pairs_registered << " "
                              << PeakMb() << "\n";
  } catch (const std::exception& e) {
    std::ofstream(stats_path) << "error " << e.what() << "\n";
    return 2;
  }
  return 0;
}

// Runs ChildRun in a new process image (fork, then exec of this program), so that its peak memory is its own
// and not the benchmark's (a forked child's resident set starts as the parent's).
std::string g_sets;  // --set NAME=VALUE, one a line

RunStats RunChild(const std::string& project_path, const std::string& cache_dir, const std::string& result_path,
                  int threads, bool plan_only = false) {
  RunStats st;
  const std::string stats_path = result_path + ".stats";
  fs::remove(stats_path);
  fflush(stdout);
  const std::string threads_text = std::to_string(threads);
  std::vector<std::string> args{
      "bench_site", "--child-run", project_path, cache_dir, result_path, threads_text, plan_only ? "plan" : "register",
      g_sets};
  std::vector<char*> argv;
  for (std::string& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  const auto t0 = std::chrono::steady_clock::now();
  const pid_t pid = fork();
  if (pid < 0) {
    st.error = "fork failed";
    return st;
  }
  if (pid == 0) {
    execv("/proc/self/exe", argv.data());
    _exit(127);
  }
  int status = 0;
  rusage ru{};
  wait4(pid, &status, 0, &ru);
  st.wall_s = Seconds(t0);
  st.cpu_s = ru.ru_utime.tv_sec + ru.ru_stime.tv_sec + 1e-6 * (ru.ru_utime.tv_usec + ru.ru_stime.tv_usec);
  std::ifstream in(stats_path);
  std::string first;
  in >> first;
  if (first == "error" || !WIFEXITED(status) || WEXITSTATUS(status) != 0) {
    std::string rest;
    std::getline(in, rest);
    st.error = first == "error" ? rest : "the run ended abnormally";
    return st;
  }
  st.cache_hits = std::atoi(first.c_str());
  in >> st.cache_written >> st.pairs_reused >> st.pairs_registered >> st.peak_mb;
  st.ok = true;
  return st;
}

// Overlap of b's sample in a (ground-truth poses): fraction of b's sample points within `dist` of a
// point of a (a voxel hash of a's points in the world frame).
double TruthOverlap(const std::vector<Eigen::Vector3d>& a_world, const std::vector<Eigen::Vector3d>& b_sample,
                    const std::unordered_map<uint64_t, std::vector<int>>& grid_a, double dist) {
  auto key = [&](long x, long y, long z) {
    return (uint64_t(x + (1 << 20)) << 42) | (uint64_t(y + (1 << 20)) << 21) | uint64_t(z + (1 << 20));
  };
  size_t near = 0;
  for (const Eigen::Vector3d& p : b_sample) {
    const long x = std::lround(std::floor(p.x() / dist)), y = std::lround(std::floor(p.y() / dist)),
               z = std::lround(std::floor(p.z() / dist));
    bool found = false;
    for (long dx = -1; dx <= 1 && !found; ++dx)
      for (long dy = -1; dy <= 1 && !found; ++dy)
        for (long dz = -1; dz <= 1 && !found; ++dz) {
          const auto it = grid_a.find(key(x + dx, y + dy, z + dz));
          if (it == grid_a.end()) continue;
          for (int i : it->second)
            if ((a_world[i] - p).squaredNorm() <= dist * dist) {
              found = true;
              break;
            }
        }
    near += found;
  }
  return b_sample.empty() ? 0 : double(near) / b_sample.size();
}

// The truly overlapping pairs (ids, ordered) of a project, from its ground truth.
using Truth = std::map<std::pair<std::string, std::string>, double>;  // overlapping pair -> overlap
Truth TrueOverlaps(const Project& project, double dist, double min_overlap) {
  const int n = static_cast<int>(project.stations.size());
  std::vector<std::vector<Eigen::Vector3d>> world(n), sample(n);
  std::vector<std::unordered_map<uint64_t, std::vector<int>>> grid(n);
  auto key = [&](long x, long y, long z) {
    return (uint64_t(x + (1 << 20)) << 42) | (uint64_t(y + (1 << 20)) << 21) | uint64_t(z + (1 << 20));
  };
  for (int i = 0; i < n; ++i) {
    Station st = project.stations[i];
    st.images.clear();  // the cloud is enough
    LoadStationData(project, st);
    const Mat4 W = *st.ground_truth_world_from_station;
    const size_t m = st.cloud.size();
    world[i].reserve(m);
    for (size_t k = 0; k < m; ++k) {
      const Eigen::Vector3d p =
          W.topLeftCorner<3, 3>() * st.cloud.positions[k].cast<double>() + W.topRightCorner<3, 1>();
      world[i].push_back(p);
      grid[i][key(std::lround(std::floor(p.x() / dist)), std::lround(std::floor(p.y() / dist)),
                  std::lround(std::floor(p.z() / dist)))]
          .push_back(static_cast<int>(k));
    }
    const size_t step = std::max<size_t>(1, m / 3000);
    for (size_t k = 0; k < m; k += step) sample[i].push_back(world[i][k]);
  }
  Truth out;
  for (int i = 0; i < n; ++i)
    for (int j = i + 1; j < n; ++j) {
      const double o =
          std::max(TruthOverlap(world[i], sample[j], grid[i], dist), TruthOverlap(world[j], sample[i], grid[j], dist));
      if (o >= min_overlap) {
        const std::string a = project.stations[i].id, b = project.stations[j].id;
        out[{std::min(a, b), std::max(a, b)}] = o;
      }
    }
  return out;
}

// A pair whose stations share at least this fraction of their points: the pairs a person would list.
constexpr double kStrong = 0.3;

struct Quality {
  int candidates = 0, accepted = 0, true_pairs = 0, found_true = 0, false_links = 0;
  int true_candidates = 0;                 // truly overlapping pairs among the candidates
  int strong_pairs = 0, found_strong = 0;  // pairs with at least kStrong overlap
  int registered = 0, within = 0, stations = 0;
  int second_candidates = 0, second_accepted = 0, second_true = 0;              // the second round (composed poses)
  int rounds_candidates[5] = {}, rounds_accepted[5] = {}, rounds_true[5] = {};  // per round (1-4)
  std::vector<double> rotation_deg, translation_m;  // per registered station, against the ground truth
  std::vector<std::string> false_names, off_names;
};

Quality Evaluate(const Project& project, const ProjectResult& r, const Truth& truth) {
  Quality q;
  q.candidates = r.candidates.empty() ? static_cast<int>(r.pairs.size()) : static_cast<int>(r.candidates.size());
  q.true_pairs = static_cast<int>(truth.size());
  for (const auto& [k, o] : truth) q.strong_pairs += o >= kStrong;
  for (const CandidateResult& c : r.candidates) {
    const int overlapping = static_cast<int>(truth.count(
        {std::min(c.candidate.target, c.candidate.source), std::max(c.candidate.target, c.candidate.source)}));
    q.true_candidates += overlapping;
    if (c.candidate.round >= 1 && c.candidate.round <= 4) {
      ++q.rounds_candidates[c.candidate.round];
      q.rounds_accepted[c.candidate.round] += c.accepted;
      q.rounds_true[c.candidate.round] += overlapping;
    }
    if (c.candidate.round != 2) continue;
    ++q.second_candidates;
    q.second_accepted += c.accepted;
    q.second_true += overlapping;
  }
  for (const PairResult& p : r.pairs) {
    if (!p.ok) continue;
    ++q.accepted;
    const std::pair<std::string, std::string> key{std::min(p.target, p.source), std::max(p.target, p.source)};
    const bool overlapping = truth.count(key) > 0;
    const bool wrong =
        p.evaluation && (p.evaluation->rotation_error_deg > 1.0 || p.evaluation->translation_error_m > 0.05);
    if (overlapping) ++q.found_true;
    if (overlapping && truth.at(key) >= kStrong) ++q.found_strong;
    if (!overlapping || wrong) {
      ++q.false_links;
      q.false_names.push_back(p.target + "-" + p.source);
    }
  }
  const int ref = project.FindStation(r.reference);
  const Mat4 gt_ref = *project.stations[ref].ground_truth_world_from_station;
  for (const Station& st : project.stations) {
    ++q.stations;
    const auto it = r.stations.find(st.id);
    if (it == r.stations.end() || !it->second.world_from_station) continue;
    ++q.registered;
    const PoseError e =
        ComparePoses(*it->second.world_from_station, InverseRigid(gt_ref) * *st.ground_truth_world_from_station);
    q.rotation_deg.push_back(e.rotation_error_deg);
    q.translation_m.push_back(e.translation_error_m);
    if (e.rotation_error_deg <= 0.05 && e.translation_error_m <= 0.01) {
      ++q.within;
    } else {
      char buf[128];
      std::snprintf(buf, sizeof buf, "%s (%.3f deg, %.1f mm)", st.id.c_str(), e.rotation_error_deg,
                    1000 * e.translation_error_m);
      q.off_names.push_back(buf);
    }
  }
  return q;
}

// A result file without its timings (the only figures that may differ between runs).
std::string ResultText(const std::string& path) {
  json j = json::parse(std::ifstream(path));
  for (auto& p : j["pairs"]) p.erase("seconds");
  return j.dump();
}

std::string Join(const std::vector<std::string>& v) {
  std::string s;
  for (const auto& x : v) s += (s.empty() ? "" : ", ") + x;
  return s;
}

void PrintQuality(const char* label, const Quality& q, const RunStats& st) {
  std::printf("  %-22s candidates %4d, links %4d, overlapping pairs %4d, recall %5.1f%%, false links %d%s%s\n", label,
              q.candidates, q.accepted, q.true_pairs, q.true_pairs ? 100.0 * q.found_true / q.true_pairs : 0.0,
              q.false_links, q.false_links ? ": " : "", Join(q.false_names).c_str());
  std::printf("  %-22s pairs overlapping by at least %.0f%%: %d, recall %5.1f%%\n", "", 100 * kStrong, q.strong_pairs,
              q.strong_pairs ? 100.0 * q.found_strong / q.strong_pairs : 0.0);
  if (q.candidates > 0 && q.true_candidates > 0)
    std::printf("  %-22s overlapping pairs among the candidates: %d (candidate recall %5.1f%%)\n", "",
                q.true_candidates, q.true_pairs ? 100.0 * q.true_candidates / q.true_pairs : 0.0);
  if (q.second_candidates > 0)
    std::printf("  %-22s second round from the composed poses: %d candidates (%d truly overlapping), %d accepted\n", "",
                q.second_candidates, q.second_true, q.second_accepted);
  if (q.rounds_candidates[3] > 0)
    std::printf("  %-22s third round between groups: %d candidates (%d truly overlapping), %d accepted\n", "",
                q.rounds_candidates[3], q.rounds_true[3], q.rounds_accepted[3]);
  if (q.rounds_candidates[4] > 0)
    std::printf(
        "  %-22s fourth round from the poses the third composed: %d candidates (%d truly overlapping), %d "
        "accepted\n",
        "", q.rounds_candidates[4], q.rounds_true[4], q.rounds_accepted[4]);
  std::printf("  %-22s stations registered %d of %d, within 0.05 deg and 1 cm: %d%s%s\n", "", q.registered, q.stations,
              q.within, q.off_names.empty() ? "" : "; off: ", Join(q.off_names).c_str());
  auto median_max = [](std::vector<double> v, double* median, double* max) {
    *median = *max = 0;
    if (v.empty()) return;
    std::sort(v.begin(), v.end());
    *median = v[v.size() / 2];
    *max = v.back();
  };
  double rm = 0, rx = 0, tm = 0, tx = 0;
  median_max(q.rotation_deg, &rm, &rx);
  median_max(q.translation_m, &tm, &tx);
  std::printf(
      "  %-22s per station against the ground truth: rotation median %.4f, max %.4f deg (limit 0.05); "
      "translation median %.2f, max %.2f mm (limit 10)\n",
      "", rm, rx, 1000 * tm, 1000 * tx);
  std::printf("  %-22s wall %.1f s (%.2f s a station), CPU %.1f s, peak %.0f MB\n", "", st.wall_s,
              st.wall_s / std::max(1, q.stations), st.cpu_s, st.peak_mb);
}

// Every truly overlapping pair: its overlap, whether a candidate proposed it (and by which cues), and the
// verdict of each run given (`runs`: label and result), the reason cut to its first tests.
void PrintTruePairs(const Truth& truth, const std::vector<std::pair<std::string, const ProjectResult*>>& runs) {
  std::printf("  truly overlapping pairs, one a line (overlap; per run: link, or the test that refused it):\n");
  std::vector<std::pair<double, std::pair<std::string, std::string>>> order;
  for (const auto& [k, o] : truth) order.push_back({-o, k});
  std::sort(order.begin(), order.end());
  for (const auto& [neg, k] : order) {
    std::printf("    %s-%s %5.1f%%", k.first.c_str(), k.second.c_str(), -100 * neg);
    for (const auto& [label, r] : runs) {
      std::string verdict = "not a candidate";
      for (const PairResult& p : r->pairs)
        if (std::min(p.target, p.source) == k.first && std::max(p.target, p.source) == k.second)
          verdict = p.ok ? "link" : "failed: " + p.reason;
      for (const CandidateResult& c : r->candidates)
        if (std::min(c.candidate.target, c.candidate.source) == k.first &&
            std::max(c.candidate.target, c.candidate.source) == k.second) {
          verdict = "[" + Join(c.candidate.cues) + "] " + (c.accepted ? "link" : "refused: " + c.reason);
        }
      if (verdict.size() > 260) verdict = verdict.substr(0, 257) + "...";
      std::printf("\n      %s: %s", label.c_str(), verdict.c_str());
    }
    std::printf("\n");
  }
}

}  // namespace

int main(int argc, char** argv) {
  if (argc == 8 && std::string(argv[1]) == "--child-run")
    return ChildRun(argv[2], argv[3], argv[4], std::atoi(argv[5]), std::string(argv[6]) == "plan", argv[7]);
  std::vector<int> sizes{10, 30, 60};
  long points = 100000;
  int photos = 3, threads = 0;
  uint64_t seed = 11;
  bool naive = true;
  sim::SiteShape shape = sim::SiteShape::kStreet;
  std::string work = (fs::temp_directory_path() / "stationreg-bench-site").string();
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "bench_site: %s needs a value\n", a.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--sizes") {
      sizes.clear();
      std::stringstream ss(next());
      std::string tok;
      while (std::getline(ss, tok, ',')) sizes.push_back(std::atoi(tok.c_str()));
    } else if (a == "--points") {
      points = std::atol(next().c_str());
    } else if (a == "--photos") {
      photos = std::atoi(next().c_str());
    } else if (a == "--threads") {
      threads = std::atoi(next().c_str());
    } else if (a == "--seed") {
      seed = std::strtoull(next().c_str(), nullptr, 10);
    } else if (a == "--work") {
      work = next();
    } else if (a == "--no-naive") {
      naive = false;
    } else if (a == "--site") {
      shape = EnumFromString<sim::SiteShape>(next(), "--site");
    } else if (a == "--set") {
      const std::string set = next();
      PipelineOptions check;
      const size_t eq = set.find('=');
      try {
        if (eq == std::string::npos) throw InputError("--set " + set + ": expected NAME=VALUE");
        SetOption(&check, set.substr(0, eq), set.substr(eq + 1));
      } catch (const std::exception& e) {
        std::fprintf(stderr, "bench_site: %s\n", e.what());
        return 2;
      }
      g_sets += set + "\n";
    } else {
      std::fprintf(stderr,
                   "usage: bench_site [--sizes 10,30,60] [--points N] [--photos N] [--threads N] [--seed S] "
                   "[--work DIR] [--no-naive] [--site street|corner] [--set NAME=VALUE]...\n");
      return 2;
    }
  }
  std::printf(
      "bench_site: %s site, %ld points and %d photos (480x360) a station, seed %llu, threads %d (0 = all), work %s\n",
      ToString(shape), points, photos, static_cast<unsigned long long>(seed), threads, work.c_str());
  std::printf("limits: false links 0; stations within 0.05 deg and 1 cm; time close to linear in the stations\n");
  if (!g_sets.empty()) std::printf("options set: %s", g_sets.c_str());
  const PipelineOptions defaults;
  double first_per_station = 0;
  for (int n : sizes) {
    std::printf("\n%d stations, shuffled, \"pairs\": \"auto\"\n", n);
    const int most = shape == sim::SiteShape::kCorner ? 50 : 300;
    if (n < 2 || n > most) {
      std::printf("  not run: the simulator builds %s sites of 2 to %d stations\n", ToString(shape), most);
      continue;
    }
    try {
      const std::string dir = work + "/" + ToString(shape) + std::to_string(n) + "-p" + std::to_string(points) + "-s" +
                              std::to_string(seed);
      std::string project_path = dir + "/site.stationreg.json";
      if (!fs::exists(project_path)) {
        const auto t0 = std::chrono::steady_clock::now();
        sim::SimulationOptions o;
        o.stations = n;
        o.seed = seed;
        o.points_per_station = points;
        o.photos = photos;
        o.width = 480;
        o.height = 360;
        o.threads = threads;
        o.site_shape = shape;
        sim::WriteSimulatedProject(o, dir);
        std::printf("  simulated in %.1f s\n", Seconds(t0));
      }
      // Shuffled order (a fixed Fisher-Yates from the seed), no pairs.
      Project p = LoadProject(project_path);
      uint64_t state = seed * 0x9e3779b97f4a7c15ull + 1;
      for (int i = n - 1; i > 0; --i) {
        state = state * 6364136223846793005ull + 1442695040888963407ull;
        const int j = static_cast<int>((state >> 33) % uint64_t(i + 1));
        std::swap(p.stations[i], p.stations[j]);
      }
      p.pairs.clear();
      p.auto_pairs = true;
      p.reference.clear();
      const std::string shuffled = dir + "/shuffled.stationreg.json";
      SaveProject(p, shuffled);
      p = LoadProject(shuffled);
      std::string order;
      for (const Station& s : p.stations) order += (order.empty() ? "" : " ") + s.id;
      std::printf("  order: %s\n", order.c_str());
      const auto t_truth = std::chrono::steady_clock::now();
      const auto truth = TrueOverlaps(p, defaults.overlap_distance_m, defaults.min_overlap);
      std::printf("  truly overlapping pairs: %zu of %d (%.1f s to measure)\n", truth.size(), n * (n - 1) / 2,
                  Seconds(t_truth));

      const std::string cache = dir + "/cache-auto";
      fs::remove_all(cache);
      const RunStats first = RunChild(shuffled, cache, dir + "/auto.json", threads);
      if (!first.ok) {
        std::printf("  automatic pairs: failed: %s\n", first.error.c_str());
        continue;
      }
      const ProjectResult auto_result = ReadResultJson(dir + "/auto.json");
      PrintQuality("automatic pairs", Evaluate(p, auto_result, truth), first);
      const bool smallest = n == *std::min_element(sizes.begin(), sizes.end());
      if (!naive || !smallest) PrintTruePairs(truth, {{"automatic", &auto_result}});
      const RunStats second = RunChild(shuffled, cache, dir + "/auto2.json", threads);
      if (second.ok) {
        const bool same = ResultText(dir + "/auto.json") == ResultText(dir + "/auto2.json");
        std::printf(
            "  %-22s wall %.1f s (%.1fx faster), CPU %.1f s (%.1fx faster); %d parts from the cache, %d written; "
            "pairs %d reused, %d registered; peak %.0f MB; result %s the first run's\n",
            "second run, cache", second.wall_s, first.wall_s / std::max(1e-9, second.wall_s), second.cpu_s,
            first.cpu_s / std::max(1e-9, second.cpu_s), second.cache_hits, second.cache_written, second.pairs_reused,
            second.pairs_registered, second.peak_mb, same ? "identical to" : "DIFFERS from");
      } else {
        std::printf("  second run, cache: failed: %s\n", second.error.c_str());
      }
      // Planning alone from a fresh cache: every station prepared and summarised, one at a time per thread.
      const std::string plan_cache = dir + "/cache-plan";
      fs::remove_all(plan_cache);
      const RunStats plan = RunChild(shuffled, plan_cache, dir + "/plan", threads, true);
      if (plan.ok) {
        std::printf("  %-22s wall %.1f s, CPU %.1f s, peak %.0f MB (%.1f MB a station; the run above %.1f)\n",
                    "planning alone", plan.wall_s, plan.cpu_s, plan.peak_mb, plan.peak_mb / n, first.peak_mb / n);
      } else {
        std::printf("  planning alone: failed: %s\n", plan.error.c_str());
      }
      fs::remove_all(plan_cache);
      // CPU time: on a shared machine the wall time mostly measures waiting for a core.
      if (first_per_station == 0) {
        first_per_station = first.cpu_s / n;
      } else {
        std::printf("  %-22s CPU time a station %.2fx the first size's (1.0 = linear, %d = quadratic)\n", "",
                    first.cpu_s / n / first_per_station, n / sizes.front());
      }

      if (naive && smallest) {
        Project all = p;
        all.auto_pairs = false;
        all.pairs.clear();
        for (int i = 0; i < n; ++i)
          for (int j = i + 1; j < n; ++j) all.pairs.push_back({all.stations[i].id, all.stations[j].id});
        const std::string all_path = dir + "/all-pairs.stationreg.json";
        SaveProject(all, all_path);
        const std::string all_cache = dir + "/cache-all";
        fs::remove_all(all_cache);
        const RunStats st = RunChild(all_path, all_cache, dir + "/all.json", threads);
        if (st.ok) {
          const ProjectResult all_result = ReadResultJson(dir + "/all.json");
          PrintQuality("naive all-pairs", Evaluate(p, all_result, truth), st);
          PrintTruePairs(truth, {{"automatic", &auto_result}, {"all-pairs", &all_result}});
          std::printf("  %-22s automatic pairs took %.2fx the naive all-pairs wall time, %.2fx its CPU time\n", "",
                      first.wall_s / st.wall_s, first.cpu_s / st.cpu_s);
        } else {
          std::printf("  naive all-pairs: failed: %s\n", st.error.c_str());
          PrintTruePairs(truth, {{"automatic", &auto_result}});
        }
      }
    } catch (const std::exception& e) {
      std::printf("  failed: %s\n", e.what());
    }
  }
  return 0;
}
