// Coarse registration from photos (our SURF + lifting through the colour maps + RANSAC-Kabsch) on
// the 7-Scenes redkitchen station pairs, side by side with Open3D 0.16's FPFH + RANSAC on the same
// pairs in the same run. Success at (5 deg, 10 cm) and (2 deg, 5 cm) per difficulty bin, median
// errors, time per pair, and how each failure ended: an honest refusal ("failed" with its reason) or
// the bad case, "ok" with a wrong transform.
//
// Run (Release build; the peer needs Debian's python3-open3d and takes ~15 s a pair, one thread):
//   ninja -C build bench_coarse
//   build/bench/bench_coarse [--data DIR] [--limit N_PER_BIN] [--threads N] [--hessian H] [--ratio R]
//                            [--peer-full | --peer-csv FILE | --no-peer] [--csv OUT.csv]
// DIR defaults to ../shared/data/7scenes-redkitchen beside the repository. The peer runs after our
// pairs, on the same pairs: by default only its coarse step (the `coarse` function of
// ../shared/tools/open3d_baseline.py, imported, with that script's settings: 5 cm voxels, FPFH,
// RANSAC 100k iterations / 0.999); --peer-full runs the whole script (all 80 pairs, every method,
// much slower; PEER_RESULTS in a temporary folder) and reads its "ransac" rows; --peer-csv reuses a
// CSV the script wrote earlier.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include <unistd.h>

#include "core/io/project_io.h"
#include "core/registration/coarse.h"
#include "core/station/texture.h"
#include "tests/bench/bench_support.h"

namespace fs = std::filesystem;
using namespace stationreg;

namespace {

struct PairSpec {
  std::string bin, a, b;
};

struct Outcome {
  bool ran = false, ok = false;
  double rot = NAN, trans = NAN, seconds = NAN;
};

struct OurRow {
  PairSpec pair;
  Outcome outcome;
  std::string reason;
  int matches = 0, correspondences = 0, inliers = 0;
  double rmse = 0, colour_s = 0, rot_sigma = 0, trans_sigma = 0;
};

const char* kBins[] = {"easy", "medium", "hard", "veryhard"};

std::string RepoSibling(const std::string& rel) {
  // This file is tests/bench/bench_coarse.cpp; shared/ sits beside the repository.
  return (fs::path(__FILE__).parent_path().parent_path().parent_path().parent_path() / rel).string();
}

Mat4 ReadPose(const std::string& path) {
  std::ifstream in(path);
  std::vector<double> v(16);
  for (double& x : v) in >> x;
  if (!in) throw InputError(path + ": not a 4x4 pose");
  return Mat4FromRowMajor(v);
}

std::vector<PairSpec> ReadPairs(const std::string& path, int limit) {
  std::ifstream in(path);
  if (!in) throw InputError(path + ": cannot open");
  std::vector<PairSpec> out;
  std::map<std::string, int> per_bin;
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') continue;
    std::istringstream ls(line);
    PairSpec p;
    ls >> p.bin >> p.a >> p.b;
    if (p.b.empty()) continue;
    if (limit > 0 && per_bin[p.bin] >= limit) continue;
    ++per_bin[p.bin];
    out.push_back(p);
  }
  return out;
}

Project MakeProject(const std::string& dir, const PairSpec& p) {
  Project project;
  project.path = dir + "/bench.stationreg.json";
  PinholeCamera depth_cam;
  depth_cam.id = "cam";
  depth_cam.width = 640;
  depth_cam.height = 480;
  depth_cam.fx = depth_cam.fy = 585;
  depth_cam.cx = 320;
  depth_cam.cy = 240;
  PinholeCamera colour_cam = depth_cam;
  colour_cam.id = "color";
  colour_cam.fx = colour_cam.fy = 525;
  project.cameras["cam"] = depth_cam;
  project.cameras["color"] = colour_cam;
  for (int k = 0; k < 2; ++k) {
    const std::string frame = dir + "/frames/" + (k == 0 ? p.a : p.b);
    Station s;
    s.id = k == 0 ? "a" : "b";
    s.source.kind = CloudSource::Kind::kDepth;
    s.source.path = frame + ".depth.png";
    s.source.camera = "cam";
    s.source.depth_scale = 1000;
    s.source.max_depth = 5.0;
    StationImage img;
    img.path = frame + ".color.jpg";
    img.camera = "color";
    s.images.push_back(img);
    s.ground_truth_world_from_station = ReadPose(frame + ".pose.txt");
    project.stations.push_back(s);
  }
  project.reference = "a";
  project.pairs = {{"a", "b"}};
  return project;
}

OurRow RunOurs(const std::string& dir, const PairSpec& p, const CoarseOptions& options) {
  OurRow row;
  row.pair = p;
  Project project = MakeProject(dir, p);
  for (Station& s : project.stations) LoadStationData(project, s);
  auto t0 = std::chrono::steady_clock::now();
  TextureMaps maps[2];
  for (int k = 0; k < 2; ++k) maps[k] = ColourStation(project, project.stations[k]);
  row.colour_s = bench::SecondsSince(t0);
  t0 = std::chrono::steady_clock::now();
  StationFeatures features[2];
  for (int k = 0; k < 2; ++k) features[k] = ComputeStationFeatures(project.stations[k], options.surf);
  const CoarseResult r =
      CoarseRegister(project.stations[0], features[0], maps[0], project.stations[1], features[1], maps[1], options);
  row.outcome.seconds = bench::SecondsSince(t0);
  row.outcome.ran = true;
  row.outcome.ok = r.success;
  row.reason = r.reason;
  row.matches = r.matches;
  row.correspondences = r.correspondences;
  row.inliers = r.inliers;
  row.rmse = r.rmse_m;
  row.rot_sigma = r.rotation_sigma_deg;
  row.trans_sigma = r.translation_sigma_m;
  if (r.success) {
    const Mat4 gt = InverseRigid(*project.stations[0].ground_truth_world_from_station) *
                    *project.stations[1].ground_truth_world_from_station;
    const PoseError e = ComparePoses(r.target_from_source, gt);
    row.outcome.rot = e.rotation_error_deg;
    row.outcome.trans = e.translation_error_m;
  }
  return row;
}

// Open3D's per-pair CSV: the "ransac" rows (FPFH + RANSAC alone), keyed by frame_a + frame_b.
std::map<std::string, Outcome> ReadPeerCsv(const std::string& path) {
  std::map<std::string, Outcome> out;
  std::ifstream in(path);
  if (!in) {
    std::cerr << "peer CSV " << path << " not readable\n";
    return out;
  }
  std::string line;
  std::getline(in, line);
  auto split = [](std::string s) {
    if (!s.empty() && s.back() == '\r') s.pop_back();  // Python's csv writes CRLF
    std::vector<std::string> f;
    std::stringstream ss(s);
    std::string x;
    while (std::getline(ss, x, ',')) f.push_back(x);
    return f;
  };
  const std::vector<std::string> header = split(line);
  auto col = [&](const std::string& name) {
    return int(std::find(header.begin(), header.end(), name) - header.begin());
  };
  const int ca = col("frame_a"), cb = col("frame_b"), cm = col("method"), cr = col("rot_err_deg"),
            ct = col("trans_err_m"), cs = col("t_coarse_s");
  if (std::max({ca, cb, cm, cr, ct, cs}) >= int(header.size())) {
    std::cerr << "peer CSV " << path << " lacks a needed column\n";
    return out;
  }
  while (std::getline(in, line)) {
    const std::vector<std::string> f = split(line);
    if (int(f.size()) < int(header.size()) || f[cm] != "ransac") continue;
    Outcome o;
    o.ran = true;
    o.ok = true;  // Open3D's RANSAC always returns a transform
    o.rot = std::atof(f[cr].c_str());
    o.trans = std::atof(f[ct].c_str());
    o.seconds = std::atof(f[cs].c_str());
    out[f[ca] + " " + f[cb]] = o;
  }
  return out;
}

// Open3D's coarse step alone on our pairs, through the peer script's own functions.
std::map<std::string, Outcome> RunPeerCoarse(const std::string& data_dir, const std::vector<PairSpec>& pairs,
                                             const fs::path& tmp) {
  const std::string tools = RepoSibling("shared/tools");
  {
    std::ofstream want(tmp / "pairs.txt");
    for (const PairSpec& p : pairs) want << p.a << ' ' << p.b << '\n';
    std::ofstream py(tmp / "peer_coarse.py");
    py << "import sys, os, csv\n"
          "sys.path.insert(0, sys.argv[1])\n"
          "import open3d_baseline as b\n"
          "import numpy as np, open3d as o3d\n"
          "o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)\n"
          "data, want_file, out = sys.argv[2], sys.argv[3], sys.argv[4]\n"
          "want = [tuple(l.split()) for l in open(want_file) if l.strip()]\n"
          "cfg = dict(b.DATASETS['7scenes-redkitchen'], root=data)\n"
          "pairs = {(p['a'], p['b']): p for p in b.read_pairs(os.path.join(data, 'suggested_pairs.txt'))}\n"
          "intr = o3d.camera.PinholeCameraIntrinsic(640, 480, cfg['fx'], cfg['fy'], cfg['cx'], cfg['cy'])\n"
          "f = open(out, 'w', newline='')\n"
          "w = csv.writer(f)\n"
          "w.writerow(['frame_a', 'frame_b', 'method', 'rot_err_deg', 'trans_err_m', 't_coarse_s'])\n"
          "for i, key in enumerate(want):\n"
          "    p = pairs[key]\n"
          "    ca, da, pa = b.load_frame(cfg, p['a'])\n"
          "    cb, db, pb = b.load_frame(cfg, p['b'])\n"
          "    tgt, _ = b.build_cloud(ca, da, intr, cfg['depth_trunc'])\n"
          "    src, _ = b.build_cloud(cb, db, intr, cfg['depth_trunc'])\n"
          "    rc, t, _, _ = b.coarse(src, tgt, b.VOXEL, 100000, 0.999)\n"
          "    re, te = b.errors(p['T'], np.asarray(rc.transformation))[:2]\n"
          "    w.writerow([p['a'], p['b'], 'ransac', re, te, t])\n"
          "    f.flush()\n"
          "    print(f\"[{i + 1}/{len(want)}] {p['bin']} {p['a']} <- {p['b']}  {re:.2f} deg {te * 100:.1f} cm  {t:.2f} s\", flush=True)\n";
  }
  const std::string cmd = "/usr/bin/python3 '" + (tmp / "peer_coarse.py").string() + "' '" + tools + "' '" + data_dir +
                          "' '" + (tmp / "pairs.txt").string() + "' '" + (tmp / "peer.csv").string() + "'";
  std::printf("\nrunning the peer (Open3D FPFH + RANSAC, one thread): %s\n", cmd.c_str());
  std::fflush(stdout);
  const int rc = std::system(cmd.c_str());
  if (rc != 0) std::printf("peer failed (exit %d)\n", rc);
  return ReadPeerCsv((tmp / "peer.csv").string());
}

bool Within(const Outcome& o, double deg, double m) { return o.ok && o.rot < deg && o.trans < m; }

struct Summary {
  int pairs = 0, succ_b = 0, succ_a = 0, ok = 0, failed = 0, ok_wrong = 0;
  double med_rot = NAN, med_trans = NAN, med_time = NAN;
};

Summary Summarise(const std::vector<const Outcome*>& v) {
  Summary s;
  std::vector<double> rot, trans, time;
  for (const Outcome* o : v) {
    if (!o->ran) continue;
    ++s.pairs;
    if (Within(*o, 5, 0.10)) ++s.succ_b;
    if (Within(*o, 2, 0.05)) ++s.succ_a;
    if (o->ok) {
      ++s.ok;
      rot.push_back(o->rot);
      trans.push_back(o->trans);
      if (!Within(*o, 5, 0.10)) ++s.ok_wrong;
    } else {
      ++s.failed;
    }
    time.push_back(o->seconds);
  }
  s.med_rot = bench::Median(rot);
  s.med_trans = bench::Median(trans);
  s.med_time = bench::Median(time);
  return s;
}

std::string Pct(int k, int n) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%3.0f%%", n ? 100.0 * k / n : 0.0);
  return buf;
}

}  // namespace

int main(int argc, char** argv) {
  std::string dir = RepoSibling("shared/data/7scenes-redkitchen");
  std::string peer_csv, out_csv;
  bool run_peer = true, peer_full = false;
  int limit = 0, threads = 0;
  double hessian = 0, ratio = 0;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::cerr << a << " needs a value\n";
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--data") dir = next();
    else if (a == "--limit") limit = std::atoi(next().c_str());
    else if (a == "--threads") threads = std::atoi(next().c_str());
    else if (a == "--peer-csv") peer_csv = next();
    else if (a == "--no-peer") run_peer = false;
    else if (a == "--peer-full") peer_full = true;
    else if (a == "--hessian") hessian = std::atof(next().c_str());
    else if (a == "--ratio") ratio = std::atof(next().c_str());
    else if (a == "--csv") out_csv = next();
    else {
      std::cerr << "usage: bench_coarse [--data DIR] [--limit N] [--threads N] [--hessian H] [--ratio R] "
                   "[--peer-full | --peer-csv FILE | --no-peer] "
                   "[--csv OUT]\n";
      return 2;
    }
  }
  try {
    const std::vector<PairSpec> pairs = ReadPairs(dir + "/suggested_pairs.txt", limit);
    CoarseOptions options;
    options.surf.threads = threads;
    options.match.threads = threads;
    if (hessian > 0) options.surf.hessian_threshold = hessian;
    if (ratio > 0) options.match.ratio = ratio;
    std::printf(
        "bench_coarse: %zu pairs from %s; ours: SURF hessian %.0f, ratio %.2f, RANSAC %.0f cm, min inliers %d\n",
        pairs.size(), dir.c_str(), options.surf.hessian_threshold, options.match.ratio,
        options.ransac.inlier_threshold_m * 100, options.ransac.min_inliers);
    std::vector<OurRow> ours;
    for (size_t i = 0; i < pairs.size(); ++i) {
      ours.push_back(RunOurs(dir, pairs[i], options));
      const OurRow& r = ours.back();
      std::printf(
          "[%2zu/%zu] %-9s %s <- %s  %-6s m %4d c %4d in %4d rmse %4.1f cm sd %4.2f deg %4.1f cm  err %6.2f deg %6.1f cm  %.2f s%s%s\n",
          i + 1, pairs.size(), r.pair.bin.c_str(), r.pair.a.c_str(), r.pair.b.c_str(), r.outcome.ok ? "ok" : "failed",
          r.matches, r.correspondences, r.inliers, r.rmse * 100, r.rot_sigma, r.trans_sigma * 100, r.outcome.rot,
          r.outcome.trans * 100, r.outcome.seconds, r.reason.empty() ? "" : "  ", r.reason.c_str());
      std::fflush(stdout);
    }
    if (!out_csv.empty()) {
      std::ofstream o(out_csv);
      o << "bin,frame_a,frame_b,status,reason,matches,correspondences,inliers,rmse_m,rot_err_deg,trans_err_m,"
           "t_coarse_s,t_colour_s\n";
      for (const OurRow& r : ours)
        o << r.pair.bin << ',' << r.pair.a << ',' << r.pair.b << ',' << (r.outcome.ok ? "ok" : "failed") << ",\""
          << r.reason << "\"," << r.matches << ',' << r.correspondences << ',' << r.inliers << ',' << r.rmse << ','
          << r.outcome.rot << ',' << r.outcome.trans << ',' << r.outcome.seconds << ',' << r.colour_s << '\n';
    }

    std::map<std::string, Outcome> peer;
    if (!peer_csv.empty()) {
      peer = ReadPeerCsv(peer_csv);
    } else if (run_peer && !peer_full) {
      const fs::path tmp = fs::temp_directory_path() / ("bench_coarse_peer_" + std::to_string(::getpid()));
      fs::create_directories(tmp);
      peer = RunPeerCoarse(dir, pairs, tmp);
    } else if (run_peer) {
      const fs::path tmp = fs::temp_directory_path() / ("bench_coarse_peer_" + std::to_string(::getpid()));
      fs::create_directories(tmp);
      const std::string script = RepoSibling("shared/tools/open3d_baseline.py");
      const std::string cmd = "PEER_RESULTS='" + tmp.string() + "' /usr/bin/python3 '" + script +
                              "' --datasets 7scenes > '" + (tmp / "log.txt").string() + "' 2>&1";
      std::printf("\nrunning the peer: %s\n", cmd.c_str());
      std::fflush(stdout);
      const int rc = std::system(cmd.c_str());
      if (rc != 0) std::printf("peer failed (exit %d), see %s\n", rc, (tmp / "log.txt").c_str());
      peer = ReadPeerCsv((tmp / "7scenes-redkitchen_open3d.csv").string());
    }

    std::printf(
        "\n=== coarse registration, 7-Scenes redkitchen: ours (photos: SURF + lifting + RANSAC-Kabsch) "
        "vs Open3D FPFH + RANSAC ===\n");
    std::printf(
        "B = rot < 5 deg and trans < 10 cm; A = 2 deg and 5 cm. failed = refused with a reason; "
        "ok-wrong = reported ok but outside B (the bad case). medians over pairs reported ok.\n");
    std::printf("%-10s %5s | %-6s %-6s %6s %8s %7s %8s %7s | %-6s %-6s %8s %7s %7s %7s | %s\n", "bin", "pairs",
                "ours B", "A", "failed", "ok-wrong", "medRot", "medTr_cm", "t_s", "O3D B", "A", "ok-wrong", "medRot",
                "medTr_cm", "t_s", "B ratio ours/O3D");
    std::vector<std::string> bins(std::begin(kBins), std::end(kBins));
    bins.push_back("all");
    for (const std::string& bin : bins) {
      std::vector<const Outcome*> o, q;
      for (const OurRow& r : ours) {
        if (bin != "all" && r.pair.bin != bin) continue;
        o.push_back(&r.outcome);
        auto it = peer.find(r.pair.a + " " + r.pair.b);
        if (it != peer.end()) q.push_back(&it->second);
      }
      if (o.empty()) continue;
      const Summary s = Summarise(o), t = Summarise(q);
      char ratio[32] = "-";
      if (t.pairs && t.succ_b) std::snprintf(ratio, sizeof ratio, "%.2f", double(s.succ_b) / t.succ_b);
      std::printf("%-10s %5d | %-6s %-6s %6d %8d %7.2f %8.1f %7.2f | %-6s %-6s %8d %7.2f %7.1f %7.2f | %s\n",
                  bin.c_str(), s.pairs, Pct(s.succ_b, s.pairs).c_str(), Pct(s.succ_a, s.pairs).c_str(), s.failed,
                  s.ok_wrong, s.med_rot, s.med_trans * 100, s.med_time, t.pairs ? Pct(t.succ_b, t.pairs).c_str() : "-",
                  t.pairs ? Pct(t.succ_a, t.pairs).c_str() : "-", t.ok_wrong, t.med_rot, t.med_trans * 100, t.med_time,
                  ratio);
    }
    std::printf(
        "(ours t_s = SURF on both photos + matching + lifting + RANSAC, clouds and colour maps built; "
        "O3D t_s = its t_coarse_s: downsampling + normals + FPFH + RANSAC, one thread; Open3D always returns a "
        "transform, so each of its misses is ok-wrong)\n");
  } catch (const std::exception& e) {
    std::cerr << "bench_coarse: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
