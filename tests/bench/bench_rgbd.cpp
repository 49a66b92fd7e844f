// Whole-pipeline registration (Session::RegisterProject: depth -> cloud, colour, SURF, planes, coarse
// by photos, else planes, else geometry (FPFH), fine plane-to-plane with the whole-cloud ICP where the
// planes leave a direction free, no-overlap checks) on the real 7-Scenes
// redkitchen station pairs, side by side with Open3D 0.16's standard pipeline (FPFH + RANSAC, then
// point-to-plane ICP, ../shared/tools/open3d_baseline.py's functions and settings) on the same pairs
// in the same run. Per difficulty bin: pairs, success at (2 deg, 5 cm) and (5 deg, 10 cm), median
// rotation and translation errors, median time per pair; and how our failures ended (refused with a
// reason, or "ok" with a wrong transform, the bad case).
//
// Run (Release build; the peer needs Debian's python3-open3d, one thread, a few seconds a pair):
//   ninja -C build bench_rgbd
//   build/bench/bench_rgbd [--data DIR] [--limit N_PER_BIN] [--threads N] [--no-peer] [--csv OUT.csv] [--explain]
// Each pair's line gives the refusal in full, the refused pose's error, the fine method, the ICP's
// conditioning and weakest slide, and the free space beyond the noise; below it, the decisions of every step
// (ExplainPair) for a wrong ok and for a refusal whose pose was within (5 deg, 10 cm), or for every pair
// with --explain.
// DIR defaults to ../shared/data/7scenes-redkitchen beside the repository (found from the current
// folder upwards). Project files are written by ../shared/tools/rgbd_projects.py into a temporary
// folder. Errors of a failed pair are not counted as successes; medians are over every pair, with a
// failed pair of ours counted at its coarse estimate when it had one, else excluded (both listed).
#include <unistd.h>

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

#include "core/io/project_io.h"
#include "core/pipeline/pipeline.h"

namespace fs = std::filesystem;
using namespace stationreg;

namespace {

std::string FindUp(const std::string& rel) {
  fs::path p = fs::current_path();
  for (int i = 0; i < 6; ++i) {
    if (fs::exists(p / rel)) return (p / rel).string();
    p = p.parent_path();
  }
  if (fs::exists("/work/" + rel)) return "/work/" + rel;
  return "";
}

struct Outcome {
  std::string bin, a, b;
  bool ran = false, ok = false;
  double rot = NAN, trans = NAN;  // of the result (ok) or NAN
  double seconds = 0;             // per pair, clouds built
  double total_seconds = 0;       // including building clouds / preparing stations
  std::string reason, method;
  // For the trade-off of the acceptance limits: whether the pair reached the acceptance tests, its
  // measured values there, and that candidate's errors (accepted or refused).
  bool reached_acceptance = false;
  double excess = NAN, overlap = NAN, cand_rot = NAN, cand_trans = NAN;
};

double Median(std::vector<double> v) {
  v.erase(std::remove_if(v.begin(), v.end(), [](double x) { return !std::isfinite(x); }), v.end());
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

std::vector<std::string> SplitCsv(const std::string& line) {
  std::vector<std::string> out;
  std::string cur;
  for (char c : line) {
    if (c == ',') {
      out.push_back(cur);
      cur.clear();
    } else if (c != '\r') {
      cur += c;
    }
  }
  out.push_back(cur);
  return out;
}

std::map<std::string, Outcome> RunPeer(const std::string& data, const std::vector<Outcome>& pairs,
                                       const fs::path& tmp) {
  const std::string tools = FindUp("shared/tools");
  {
    std::ofstream want(tmp / "pairs.txt");
    for (const Outcome& p : pairs) want << p.a << ' ' << p.b << '\n';
    std::ofstream py(tmp / "peer_full.py");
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
          "w.writerow(['frame_a', 'frame_b', 'rot_err_deg', 'trans_err_m', 't_pair_s', 't_total_s'])\n"
          "for i, key in enumerate(want):\n"
          "    p = pairs[key]\n"
          "    ca, da, pa = b.load_frame(cfg, p['a'])\n"
          "    cb, db, pb = b.load_frame(cfg, p['b'])\n"
          "    tgt, tba = b.build_cloud(ca, da, intr, cfg['depth_trunc'])\n"
          "    src, tbb = b.build_cloud(cb, db, intr, cfg['depth_trunc'])\n"
          "    rc, tc, _, _ = b.coarse(src, tgt, b.VOXEL, 100000, 0.999)\n"
          "    rp, tf = b.fine_p2plane(src, tgt, rc.transformation)\n"
          "    re, te = b.errors(p['T'], np.asarray(rp.transformation))[:2]\n"
          "    w.writerow([p['a'], p['b'], re, te, tc + tf, tc + tf + tba + tbb])\n"
          "    f.flush()\n"
          "    print(f\"  peer [{i + 1}/{len(want)}] {p['bin']} {p['a']} <- {p['b']}  {re:.2f} deg {te * 100:.1f} cm  {tc + tf:.2f} s\", flush=True)\n";
  }
  const std::string cmd = "/usr/bin/python3 '" + (tmp / "peer_full.py").string() + "' '" + tools + "' '" + data +
                          "' '" + (tmp / "pairs.txt").string() + "' '" + (tmp / "peer.csv").string() + "'";
  std::printf("\nrunning the peer (Open3D FPFH + RANSAC + point-to-plane ICP, one thread):\n  %s\n", cmd.c_str());
  std::fflush(stdout);
  const int rc = std::system(cmd.c_str());
  if (rc != 0) std::printf("peer exited with %d\n", rc);
  std::map<std::string, Outcome> out;
  std::ifstream in(tmp / "peer.csv");
  std::string line;
  std::getline(in, line);
  while (std::getline(in, line)) {
    const auto f = SplitCsv(line);
    if (f.size() < 6) continue;
    Outcome o;
    o.ran = o.ok = true;  // Open3D always returns a transform
    o.a = f[0];
    o.b = f[1];
    o.rot = std::atof(f[2].c_str());
    o.trans = std::atof(f[3].c_str());
    o.seconds = std::atof(f[4].c_str());
    o.total_seconds = std::atof(f[5].c_str());
    out[o.a + " " + o.b] = o;
  }
  return out;
}

struct Row {
  int n = 0, a = 0, b = 0, failed = 0, wrong_ok = 0;
  std::vector<double> rot, trans, secs, total;
};

Row Summarise(const std::vector<const Outcome*>& v) {
  Row r;
  for (const Outcome* o : v) {
    if (!o->ran) continue;
    ++r.n;
    if (!o->ok) {
      ++r.failed;
      r.secs.push_back(o->seconds);
      r.total.push_back(o->total_seconds);
      continue;
    }
    const bool sa = o->rot < 2 && o->trans < 0.05, sb = o->rot < 5 && o->trans < 0.10;
    r.a += sa;
    r.b += sb;
    r.wrong_ok += !sb;
    r.rot.push_back(o->rot);
    r.trans.push_back(o->trans);
    r.secs.push_back(o->seconds);
    r.total.push_back(o->total_seconds);
  }
  return r;
}

void PrintRow(const char* who, const std::string& bin, const Row& r) {
  auto pct = [&](int k) { return r.n ? 100.0 * k / r.n : 0.0; };
  std::printf("%-11s %-10s %5d %7.0f%% %7.0f%% %9.2f %9.1f %8.2f %8.2f %6d %6d\n", bin.c_str(), who, r.n, pct(r.a),
              pct(r.b), Median(r.rot), Median(r.trans) * 100, Median(r.secs), Median(r.total), r.failed, r.wrong_ok);
}

}  // namespace

int main(int argc, char** argv) {
  std::string data = FindUp("shared/data/7scenes-redkitchen"), csv_out;
  int limit = 0, threads = 0;
  bool peer = true, explain_all = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "%s needs a value\n", a.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--data") data = next();
    else if (a == "--limit") limit = std::atoi(next().c_str());
    else if (a == "--threads") threads = std::atoi(next().c_str());
    else if (a == "--no-peer") peer = false;
    else if (a == "--csv") csv_out = next();
    else if (a == "--explain") explain_all = true;
    else {
      std::fprintf(
          stderr,
          "usage: bench_rgbd [--data DIR] [--limit N_PER_BIN] [--threads N] [--no-peer] [--csv OUT] [--explain]\n");
      return 2;
    }
  }
  if (data.empty() || !fs::exists(fs::path(data) / "suggested_pairs.txt")) {
    std::fprintf(stderr, "bench_rgbd: 7-Scenes data not found (give --data DIR)\n");
    return 2;
  }
  const fs::path tmp = fs::temp_directory_path() / ("bench_rgbd_" + std::to_string(::getpid()));
  fs::create_directories(tmp);
  const std::string tools = FindUp("shared/tools");
  std::string cmd =
      "/usr/bin/python3 '" + tools + "/rgbd_projects.py' '" + data + "' '" + (tmp / "projects").string() + "'";
  if (limit > 0) cmd += " --limit " + std::to_string(limit);
  cmd += " > /dev/null";
  if (std::system(cmd.c_str()) != 0) {
    std::fprintf(stderr, "bench_rgbd: %s failed\n", cmd.c_str());
    return 1;
  }
  std::vector<Outcome> ours;
  {
    std::ifstream in(tmp / "projects" / "pairs.tsv");
    std::string line;
    while (std::getline(in, line)) {
      const size_t tab = line.find('\t');
      if (tab == std::string::npos) continue;
      Outcome o;
      o.bin = line.substr(0, tab);
      o.reason = line.substr(tab + 1);  // the project path, until it runs
      ours.push_back(o);
    }
  }
  std::printf("StationReg pipeline on %zu 7-Scenes pairs (%s)\n", ours.size(), data.c_str());
  PipelineOptions options;
  options.threads = threads;
  for (size_t i = 0; i < ours.size(); ++i) {
    Outcome& o = ours[i];
    const std::string path = o.reason;
    o.reason.clear();
    Project project = LoadProject(path);
    // Frame names as the peer knows them: from the depth path, ".../frame-000000.depth.png".
    for (int s = 0; s < 2; ++s) {
      std::string name = fs::path(project.stations[s].source.path).filename().string();
      name = name.substr(0, name.find('.'));
      (s == 0 ? o.a : o.b) = name;
    }
    const auto t0 = std::chrono::steady_clock::now();
    Session session(std::move(project));
    ProjectResult r;
    try {
      r = session.RegisterProject(options);
    } catch (const std::exception& e) {
      o.ran = true;
      o.reason = std::string("error: ") + e.what();
      std::printf("  [%zu/%zu] %s %s <- %s: %s\n", i + 1, ours.size(), o.bin.c_str(), o.a.c_str(), o.b.c_str(),
                  o.reason.c_str());
      continue;
    }
    o.total_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const PairResult& p = r.pairs.at(0);
    o.ran = true;
    o.ok = p.ok;
    o.seconds = p.seconds;
    o.method = ToString(p.coarse_method);
    o.reason = p.reason;
    if (p.ok && p.evaluation) {
      o.rot = p.evaluation->rotation_error_deg;
      o.trans = p.evaluation->translation_error_m;
    }
    if (p.free_space) {
      o.reached_acceptance = true;
      o.excess = p.free_space->spread - p.free_space->predicted;
      o.overlap = p.overlap;
      const auto& e = p.ok ? p.evaluation : p.refused_evaluation;
      if (e) {
        o.cand_rot = e->rotation_error_deg;
        o.cand_trans = e->translation_error_m;
      }
    }
    std::printf("  [%zu/%zu] %-9s %s <- %s: %s", i + 1, ours.size(), o.bin.c_str(), o.a.c_str(), o.b.c_str(),
                p.ok ? "ok" : "failed");
    if (p.ok) std::printf(" (%s) %.2f deg %.1f cm", o.method.c_str(), o.rot, o.trans * 100);
    else std::printf(": %s", o.reason.c_str());
    if (!p.ok && p.refused_evaluation)
      std::printf(" [refused pose %.2f deg %.1f cm]", p.refused_evaluation->rotation_error_deg,
                  100 * p.refused_evaluation->translation_error_m);
    if (p.fine_decision) std::printf(" fine %s", ToString(p.fine_decision->method));
    if (p.icp)
      std::printf(", ICP conditioning %.3f, slide along its weakest direction %.1f cm", p.icp->conditioning,
                  100 * p.icp->weakest_slide_m);
    if (p.free_space)
      std::printf(", free space %.2f%% beyond the noise", 100 * (p.free_space->spread - p.free_space->predicted));
    std::printf("  %.2f s (%.2f s with preparation)\n", o.seconds, o.total_seconds);
    // The decisions behind a wrong ok (outside B) and behind a refusal whose pose was within B.
    const bool wrong = p.ok && p.evaluation && (o.rot >= 5 || o.trans >= 0.10);
    const bool true_refused = !p.ok && p.refused_evaluation && p.refused_evaluation->rotation_error_deg < 5 &&
                              p.refused_evaluation->translation_error_m < 0.10;
    if (wrong || true_refused || explain_all) {
      std::printf("      %s:\n", wrong ? "wrong ok" : true_refused ? "refused although within B" : "decisions");
      for (const std::string& line : ExplainPair(p)) std::printf("      %s\n", line.c_str());
    }
    std::fflush(stdout);
  }

  std::map<std::string, Outcome> theirs;
  if (peer) theirs = RunPeer(data, ours, tmp);

  const std::vector<std::string> bins{"easy", "medium", "hard", "veryhard", "all"};
  std::printf("\n%-11s %-10s %5s %8s %8s %9s %9s %8s %8s %6s %6s\n", "bin", "method", "pairs", "A(2/5)", "B(5/10)",
              "med.deg", "med.cm", "pair s", "total s", "failed", "wrong");
  for (const std::string& bin : bins) {
    std::vector<const Outcome*> mine, peer_rows;
    for (const Outcome& o : ours) {
      if (bin != "all" && o.bin != bin) continue;
      mine.push_back(&o);
      auto it = theirs.find(o.a + " " + o.b);
      if (it != theirs.end()) peer_rows.push_back(&it->second);
    }
    if (mine.empty()) continue;
    const Row rm = Summarise(mine);
    PrintRow("stationreg", bin, rm);
    if (!peer_rows.empty()) {
      const Row rp = Summarise(peer_rows);
      PrintRow("open3d", bin, rp);
      std::printf("%-11s %-10s %5s %7.2fx %7.2fx %9s %9s %7.2fx %7.2fx\n", "", "ratio", "",
                  rp.a ? double(rm.a) / rp.a : NAN, rp.b ? double(rm.b) / rp.b : NAN, "", "",
                  Median(rm.secs) / Median(rp.secs), Median(rm.total) / Median(rp.total));
    }
  }
  std::printf(
      "\nA = rotation < 2 deg and translation < 5 cm; B = 5 deg and 10 cm. 'failed': refused with a reason "
      "(ours only; Open3D always returns a transform); 'wrong': returned ok but outside B. Medians of the "
      "errors over the pairs that returned a transform; ratio of successes ours/peer and of times ours/peer. "
      "'pair s': registration with clouds built; 'total s' adds building the clouds (ours: also colouring, SURF, "
      "planes).\n");
  // The trade-off of the acceptance limits (the last tests, so exact for the pairs that reached them): the
  // free-space limit and the overlap limit each scaled around its default, the other at its default.
  {
    const PipelineOptions def;
    std::printf(
        "\nacceptance limits around the defaults (free space: spread beyond the noise's prediction at most "
        "L; overlap: at least O within %.3f m):\n",
        def.overlap_distance_m);
    std::printf("%-28s %8s %8s %10s %10s\n", "limits", "ok", "B(5/10)", "ok > 10deg", "ok outside B");
    auto row = [&](const std::string& label, double fs_limit, double ov_limit) {
      int ok = 0, good = 0, wrong10 = 0, outside = 0;
      for (const Outcome& o : ours) {
        if (!o.reached_acceptance || !std::isfinite(o.cand_rot)) continue;
        if (!(o.excess <= fs_limit && o.overlap >= ov_limit)) continue;
        ++ok;
        const bool b = o.cand_rot < 5 && o.cand_trans < 0.10;
        good += b;
        outside += !b;
        wrong10 += o.cand_rot > 10;
      }
      std::printf("%-28s %8d %8d %10d %10d\n", label.c_str(), ok, good, wrong10, outside);
    };
    for (double m : {0.25, 0.5, 1.0, 2.0, 4.0}) {
      char label[64];
      std::snprintf(label, sizeof label, "L = %.2f%% (x%.2g)", 100 * def.max_free_space_conflict * m, m);
      row(label, def.max_free_space_conflict * m, def.min_overlap);
    }
    for (double m : {0.25, 0.5, 2.0, 4.0}) {
      char label[64];
      std::snprintf(label, sizeof label, "O = %.1f%% (x%.2g)", 100 * def.min_overlap * m, m);
      row(label, def.max_free_space_conflict, std::min(1.0, def.min_overlap * m));
    }
    std::printf("(pairs refused before the acceptance tests stay refused at every limit)\n");
  }
  if (!csv_out.empty()) {
    std::ofstream f(csv_out);
    f << "bin,frame_a,frame_b,who,status,method,rot_err_deg,trans_err_m,pair_s,total_s,reason\n";
    for (const Outcome& o : ours) {
      std::string reason = o.reason;
      std::replace(reason.begin(), reason.end(), ',', ';');
      f << o.bin << ',' << o.a << ',' << o.b << ",stationreg," << (o.ok ? "ok" : "failed") << ',' << o.method << ','
        << o.rot << ',' << o.trans << ',' << o.seconds << ',' << o.total_seconds << ',' << reason << '\n';
      auto it = theirs.find(o.a + " " + o.b);
      if (it != theirs.end())
        f << o.bin << ',' << o.a << ',' << o.b << ",open3d,ok,ransac+p2plane," << it->second.rot << ','
          << it->second.trans << ',' << it->second.seconds << ',' << it->second.total_seconds << ",\n";
    }
  }
  std::error_code ec;
  fs::remove_all(tmp, ec);
  return 0;
}
