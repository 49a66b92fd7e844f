// Feature benchmark: our SURF next to OpenCV's SIFT, AKAZE and ORB (5000) on the 7-Scenes anchor pairs.
//
// Run (after `ninja -C BUILD bench_features`):
//   BUILD/bench/bench_features [--data DIR] [--pairs FILE] [--hessian H] [--repeats N]
//       [--descriptor-sigma S] [--octaves N] [--intervals N] [--upright 0|1] [--extended 0|1] [--timing 0|1] [--peers
//       0|1] [--per-pair 0|1]
// defaults: --data ../shared/data/7scenes-redkitchen (beside the repo), --pairs ../shared/tools/pairs20.txt,
// --hessian 150, --repeats 3, SURF's default options, timing and peers on (--peers 0 measures SURF
// and SIFT only). A second SURF row with descriptor sigma 4 is added unless that is the one asked for.
//
// Matching protocol for every detector: brute-force 2-NN, ratio 0.8, mutual check (L2 for SURF and SIFT,
// Hamming for ORB and AKAZE; SURF also requires the same Laplacian sign, as the product does). A match
// is correct when the pixel of image a, lifted by its depth and moved by the ground truth into camera b,
// lands within 10 px of the matched pixel: depth looked up with the depth camera (585, 585, 320, 240),
// match pixels treated as colour pixels (525, 525, 320, 240), poses camera-to-world, T_b_a =
// inv(pose_b) pose_a (the check of ../shared/tools/eval_matches.py --color-intrinsics 525 525 320 240).
// Prints per bin the median matches, correct matches and precision; then detection + description time
// per 640x480 photo and per 2560x1920 upscaled photo, one thread and all threads, with keypoint counts
// and the SURF / SIFT time ratio (SURF at the hessian threshold that gives about SIFT's keypoint count); then exact
// against approximate (FLANN) matching of SURF descriptors.
#include <opencv2/core.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/flann.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "core/features/matching.h"
#include "core/features/surf.h"
#include "tests/bench/bench_support.h"

namespace bench = stationreg::bench;

namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

double Ms(Clock::time_point since) { return std::chrono::duration<double, std::milli>(Clock::now() - since).count(); }

struct Pair {
  std::string bin, a, b;
};

struct Frame {
  cv::Mat grey, depth;
  cv::Matx44d pose;
};

Frame LoadFrame(const std::string& frames, const std::string& name) {
  Frame f;
  f.grey = cv::imread(frames + "/" + name + ".color.jpg", cv::IMREAD_GRAYSCALE);
  f.depth = cv::imread(frames + "/" + name + ".depth.png", cv::IMREAD_UNCHANGED);
  std::ifstream in(frames + "/" + name + ".pose.txt");
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) in >> f.pose(r, c);
  if (f.grey.empty() || f.depth.empty() || !in) {
    std::fprintf(stderr, "cannot read frame %s in %s\n", name.c_str(), frames.c_str());
    std::exit(2);
  }
  return f;
}

struct Features {
  std::vector<cv::Point2f> points;
  std::vector<int> laplacian;  // SURF only
  cv::Mat descriptors;
};

struct Detector {
  std::string name;
  bool binary;
  bool surf;
  std::function<Features(const cv::Mat&, int threads)> run;
};

Features RunOpenCv(const cv::Ptr<cv::Feature2D>& det, const cv::Mat& grey) {
  std::vector<cv::KeyPoint> kps;
  Features f;
  det->detectAndCompute(grey, cv::noArray(), kps, f.descriptors);
  for (const auto& k : kps) f.points.push_back(k.pt);
  return f;
}

// Ratio 0.8 + mutual, brute force, for the OpenCV detectors.
std::vector<std::pair<int, int>> MatchOpenCv(const Features& a, const Features& b, bool binary) {
  std::vector<std::pair<int, int>> out;
  if (a.descriptors.rows < 2 || b.descriptors.rows < 2) return out;
  cv::BFMatcher matcher(binary ? cv::NORM_HAMMING : cv::NORM_L2);
  std::vector<std::vector<cv::DMatch>> ab;
  std::vector<cv::DMatch> ba;
  matcher.knnMatch(a.descriptors, b.descriptors, ab, 2);
  matcher.match(b.descriptors, a.descriptors, ba);
  for (const auto& m : ab) {
    if (m.size() < 2 || !(m[0].distance < 0.8f * m[1].distance)) continue;
    if (ba[m[0].trainIdx].trainIdx != m[0].queryIdx) continue;
    out.push_back({m[0].queryIdx, m[0].trainIdx});
  }
  return out;
}

std::vector<std::pair<int, int>> MatchSurf(const Features& a, const Features& b, int threads) {
  stationreg::MatchOptions opt;
  opt.threads = threads;
  std::vector<std::pair<int, int>> out;
  for (const auto& m : stationreg::MatchDescriptors(a.descriptors, a.laplacian, b.descriptors, b.laplacian, opt))
    out.push_back({m.a, m.b});
  return out;
}

struct Score {
  int matches = 0, verifiable = 0, correct = 0;
  double precision() const { return verifiable ? double(correct) / verifiable : NAN; }
};

Score Evaluate(const std::vector<std::pair<int, int>>& matches, const Features& fa, const Features& fb, const Frame& a,
               const Frame& b) {
  const double fd = 585.0, cd_x = 320.0, cd_y = 240.0;  // depth camera
  const double fc = 525.0, cc_x = 320.0, cc_y = 240.0;  // colour camera
  const cv::Matx44d b_from_a = b.pose.inv() * a.pose;
  Score s;
  s.matches = static_cast<int>(matches.size());
  for (const auto& [ia, ib] : matches) {
    const cv::Point2f pa = fa.points[ia], pb = fb.points[ib];
    const double rx = (pa.x - cc_x) / fc, ry = (pa.y - cc_y) / fc;
    const long u = std::lrint(fd * rx + cd_x), v = std::lrint(fd * ry + cd_y);
    if (u < 0 || v < 0 || u >= a.depth.cols || v >= a.depth.rows) continue;
    const int d = a.depth.at<uint16_t>(static_cast<int>(v), static_cast<int>(u));
    if (d == 0 || d == 65535) continue;
    ++s.verifiable;
    const double z = d / 1000.0;
    const cv::Vec4d p = b_from_a * cv::Vec4d(rx * z, ry * z, z, 1.0);
    if (p[2] <= 1e-6) continue;
    const double ub = fc * p[0] / p[2] + cc_x, vb = fc * p[1] / p[2] + cc_y;
    if (std::hypot(ub - pb.x, vb - pb.y) <= 10.0) ++s.correct;
  }
  return s;
}

// Median wall time, ms; *cpu (if given) gets the median process CPU time, which on a busy machine is
// the steadier figure for one-thread runs.
double MedianTime(int repeats, const std::function<void()>& f, double* cpu = nullptr) {
  std::vector<double> t, c;
  for (int r = 0; r < repeats; ++r) {
    const auto start = Clock::now();
    const std::clock_t cpu_start = std::clock();
    f();
    c.push_back(1000.0 * static_cast<double>(std::clock() - cpu_start) / CLOCKS_PER_SEC);
    t.push_back(Ms(start));
  }
  if (cpu) *cpu = bench::Median(c);
  return bench::Median(t);
}

}  // namespace

int main(int argc, char** argv) {
  const fs::path repo = fs::path(__FILE__).parent_path().parent_path().parent_path();
  std::string data = (repo.parent_path() / "shared/data/7scenes-redkitchen").string();
  std::string pairs_file = (repo.parent_path() / "shared/tools/pairs20.txt").string();
  double hessian = 150.0, descriptor_sigma = stationreg::SurfOptions().descriptor_sigma;
  int repeats = 3, intervals = stationreg::SurfOptions().intervals, octaves = stationreg::SurfOptions().octaves;
  bool timing = true, peers = true, upright = false, extended = false, per_pair = false;
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string k = argv[i];
    if (k == "--data") data = argv[i + 1];
    else if (k == "--pairs") pairs_file = argv[i + 1];
    else if (k == "--hessian") hessian = std::atof(argv[i + 1]);
    else if (k == "--repeats") repeats = std::max(1, std::atoi(argv[i + 1]));
    else if (k == "--intervals") intervals = std::atoi(argv[i + 1]);
    else if (k == "--descriptor-sigma") descriptor_sigma = std::atof(argv[i + 1]);
    else if (k == "--octaves") octaves = std::atoi(argv[i + 1]);
    else if (k == "--timing") timing = std::atoi(argv[i + 1]) != 0;
    else if (k == "--per-pair") per_pair = std::atoi(argv[i + 1]) != 0;
    else if (k == "--peers") peers = std::atoi(argv[i + 1]) != 0;
    else if (k == "--upright") upright = std::atoi(argv[i + 1]) != 0;
    else if (k == "--extended") extended = std::atoi(argv[i + 1]) != 0;
    else {
      std::fprintf(stderr, "unknown option %s\n", k.c_str());
      return 2;
    }
  }
  const std::string frames = data + "/frames";
  if (!fs::is_directory(frames)) {
    std::printf("7-Scenes data folder %s not present; nothing to measure.\n", frames.c_str());
    return 0;
  }
  std::vector<Pair> pairs;
  {
    std::ifstream in(pairs_file);
    std::string line;
    while (std::getline(in, line)) {
      line = line.substr(0, line.find('#'));
      std::istringstream ss(line);
      Pair p;
      if (ss >> p.bin >> p.a >> p.b) pairs.push_back(p);
    }
  }
  if (pairs.empty()) {
    std::printf("no pairs in %s; nothing to measure.\n", pairs_file.c_str());
    return 0;
  }

  auto sift = cv::SIFT::create();
  auto akaze = cv::AKAZE::create();
  auto orb = cv::ORB::create(5000);
  auto make_surf = [&](double sigma) {
    return [&, sigma](const cv::Mat& g, int threads) {
      stationreg::SurfOptions opt;
      opt.hessian_threshold = hessian;
      opt.threads = threads;
      opt.intervals = intervals;
      opt.octaves = octaves;
      opt.upright = upright;
      opt.extended = extended;
      opt.descriptor_sigma = sigma;
      const auto s = stationreg::DetectAndDescribeSurf(g, opt);
      Features f;
      for (const auto& k : s.keypoints) {
        f.points.emplace_back(k.x, k.y);
        f.laplacian.push_back(k.laplacian);
      }
      f.descriptors = s.descriptors;
      return f;
    };
  };
  char surf_name[64];
  std::snprintf(surf_name, sizeof surf_name, "SURF s%.1f", descriptor_sigma);
  std::vector<Detector> detectors = {
      {surf_name, false, true, make_surf(descriptor_sigma)},
      {"SIFT", false, false, [&](const cv::Mat& g, int) { return RunOpenCv(sift, g); }},
      {"AKAZE", true, false, [&](const cv::Mat& g, int) { return RunOpenCv(akaze, g); }},
      {"ORB 5000", true, false, [&](const cv::Mat& g, int) { return RunOpenCv(orb, g); }},
  };
  if (!peers) detectors.resize(2);
  if (descriptor_sigma != 4.0) detectors.push_back({"SURF s4.0", false, true, make_surf(4.0)});

  std::printf("SURF hessian threshold %.0f; %zu pairs from %s\n\n", hessian, pairs.size(), pairs_file.c_str());
  std::map<std::string, Frame> cache;
  auto frame = [&](const std::string& name) -> const Frame& {
    auto it = cache.find(name);
    if (it == cache.end()) it = cache.emplace(name, LoadFrame(frames, name)).first;
    return it->second;
  };
  std::vector<std::string> bins;
  for (const auto& p : pairs)
    if (std::find(bins.begin(), bins.end(), p.bin) == bins.end()) bins.push_back(p.bin);

  // scores[detector][bin] = per-pair scores
  std::vector<std::map<std::string, std::vector<Score>>> scores(detectors.size());
  std::map<std::string, Features> surf_cache;
  for (size_t d = 0; d < detectors.size(); ++d) {
    std::map<std::string, Features> feats;
    auto get = [&](const std::string& name) -> const Features& {
      auto it = feats.find(name);
      if (it == feats.end()) it = feats.emplace(name, detectors[d].run(frame(name).grey, 0)).first;
      return it->second;
    };
    for (const auto& p : pairs) {
      const Features& fa = get(p.a);
      const Features& fb = get(p.b);
      const auto m = detectors[d].surf ? MatchSurf(fa, fb, 0) : MatchOpenCv(fa, fb, detectors[d].binary);
      scores[d][p.bin].push_back(Evaluate(m, fa, fb, frame(p.a), frame(p.b)));
      if (per_pair) {
        const Score& s = scores[d][p.bin].back();
        std::printf("%-12s %-9s %s %s  keypoints %5zu %5zu  matches %4d  verifiable %4d  correct %4d  precision %.2f\n",
                    detectors[d].name.c_str(), p.bin.c_str(), p.a.c_str(), p.b.c_str(), fa.points.size(),
                    fb.points.size(), s.matches, s.verifiable, s.correct, s.precision());
      }
    }
    if (d == 0) surf_cache = feats;
  }

  std::printf("Matches after ratio 0.8 + mutual; medians per bin: matches / correct (10 px) / precision\n");
  std::printf("%-12s", "detector");
  for (const auto& b : bins) std::printf(" | %-22s", b.c_str());
  std::printf("\n");
  for (size_t d = 0; d < detectors.size(); ++d) {
    std::printf("%-12s", detectors[d].name.c_str());
    for (const auto& b : bins) {
      std::vector<double> m, c, p;
      for (const auto& s : scores[d][b]) {
        m.push_back(s.matches);
        c.push_back(s.correct);
        p.push_back(s.precision());
      }
      std::printf(" | %6.0f / %5.0f / %5.2f  ", bench::Median(m), bench::Median(c), bench::Median(p));
    }
    std::printf("\n");
  }
  for (size_t d = 0; d < detectors.size(); ++d) {
    if (!detectors[d].surf) continue;
    std::printf("%-12s", (detectors[d].name + "/SIFT").c_str());
    for (const auto& b : bins) {
      std::vector<double> c0, c1, p0, p1;
      for (const auto& s : scores[d][b]) c0.push_back(s.correct), p0.push_back(s.precision());
      for (const auto& s : scores[1][b]) c1.push_back(s.correct), p1.push_back(s.precision());
      std::printf(" | correct %4.2fx prec %4.2fx", bench::Median(c0) / bench::Median(c1),
                  bench::Median(p0) / bench::Median(p1));
    }
    std::printf("\n");
  }
  std::printf("\n");

  if (!timing) return 0;
  // Timing: detection + description of one photo, medians over repeats.
  std::vector<cv::Mat> small;
  for (size_t k = 0; k < pairs.size() && small.size() < 4; k += std::max<size_t>(1, pairs.size() / 4))
    small.push_back(frame(pairs[k].a).grey);
  cv::Mat big;
  cv::resize(small[0], big, cv::Size(2560, 1920), 0, 0, cv::INTER_LINEAR);
  const int default_threads = cv::getNumThreads();
  std::printf("Detection + description, ms (median of %d runs; 640x480 over %zu photos)\n", repeats, small.size());
  std::printf("%-12s %11s %11s %11s %9s | %11s %11s %11s %9s\n", "detector", "640 1 thr", "(cpu)", "640 all",
              "keypoints", "2560 1 thr", "(cpu)", "2560 all", "keypoints");
  std::vector<double> t_small_1(detectors.size()), t_big_1(detectors.size()), t_small_n(detectors.size()),
      t_big_n(detectors.size()), c_small_1(detectors.size()), c_big_1(detectors.size());
  // SURF is timed at the hessian threshold that gives about SIFT's keypoint count on the same photo.
  const double match_hessian = hessian;
  auto calibrate = [&](const cv::Mat& img) {
    const double target = static_cast<double>(detectors[1].run(img, 0).points.size());
    double lo = std::log(1.0), hi = std::log(20000.0);
    for (int it = 0; it < 14; ++it) {
      hessian = std::exp(0.5 * (lo + hi));
      stationreg::SurfOptions opt;
      opt.hessian_threshold = hessian;
      opt.intervals = intervals;
      opt.octaves = octaves;
      opt.upright = true;  // the count does not depend on the descriptor
      const double n = static_cast<double>(stationreg::DetectAndDescribeSurf(img, opt).keypoints.size());
      (n > target ? lo : hi) = std::log(hessian);
    }
    return std::exp(0.5 * (lo + hi));
  };
  const double hessian_small = calibrate(small[0]), hessian_big = calibrate(big);
  std::printf("SURF timed at hessian %.0f (640x480) and %.0f (2560x1920): about SIFT's keypoint count\n", hessian_small,
              hessian_big);
  for (size_t d = 0; d < detectors.size(); ++d) {
    double kp_small = 0;
    size_t kp_big = 0;
    std::vector<double> s1, sn, c1;
    hessian = hessian_small;
    for (const auto& img : small) {
      cv::setNumThreads(1);
      double cpu = 0;
      s1.push_back(MedianTime(
          repeats, [&] { kp_small += detectors[d].run(img, 1).points.size(); }, &cpu));
      c1.push_back(cpu);
      cv::setNumThreads(default_threads);
      sn.push_back(MedianTime(repeats, [&] { detectors[d].run(img, 0); }));
    }
    kp_small /= repeats * small.size();
    t_small_1[d] = bench::Median(s1);
    c_small_1[d] = bench::Median(c1);
    t_small_n[d] = bench::Median(sn);
    hessian = hessian_big;
    cv::setNumThreads(1);
    t_big_1[d] = MedianTime(
        repeats, [&] { kp_big = detectors[d].run(big, 1).points.size(); }, &c_big_1[d]);
    cv::setNumThreads(default_threads);
    t_big_n[d] = MedianTime(repeats, [&] { detectors[d].run(big, 0); });
    std::printf("%-12s %11.1f %11.1f %11.1f %9.0f | %11.1f %11.1f %11.1f %9zu\n", detectors[d].name.c_str(),
                t_small_1[d], c_small_1[d], t_small_n[d], kp_small, t_big_1[d], c_big_1[d], t_big_n[d], kp_big);
  }
  std::printf("SURF/SIFT CPU time, one thread: 640x480 %.2fx (target <= 0.8), 2560x1920 %.2fx (target <= 0.35)\n",
              c_small_1[0] / c_small_1[1], c_big_1[0] / c_big_1[1]);
  std::printf("SURF/SIFT wall time, one thread: 640x480 %.2fx (target <= 0.8), 2560x1920 %.2fx (target <= 0.35)\n",
              t_small_1[0] / t_small_1[1], t_big_1[0] / t_big_1[1]);
  std::printf("SURF/SIFT wall time, all threads: 640x480 %.2fx, 2560x1920 %.2fx\n\n", t_small_n[0] / t_small_n[1],
              t_big_n[0] / t_big_n[1]);

  hessian = match_hessian;
  // Exact brute force against FLANN (4 kd-trees, 32 checks) on the SURF descriptors of the first pair.
  {
    const Features& fa = surf_cache.at(pairs[0].a);
    const Features& fb = surf_cache.at(pairs[0].b);
    std::vector<std::pair<int, int>> exact, approx;
    cv::setNumThreads(1);
    const double t_exact = MedianTime(repeats, [&] { exact = MatchSurf(fa, fb, 1); });
    const double t_flann = MedianTime(repeats, [&] {
      approx.clear();
      cv::FlannBasedMatcher flann(cv::makePtr<cv::flann::KDTreeIndexParams>(4),
                                  cv::makePtr<cv::flann::SearchParams>(32));
      // Same Laplacian split as the exact matcher: search each sign separately.
      for (int sign : {1, -1}) {
        std::vector<int> ia, ib;
        for (int i = 0; i < fa.descriptors.rows; ++i)
          if (fa.laplacian[i] == sign) ia.push_back(i);
        for (int i = 0; i < fb.descriptors.rows; ++i)
          if (fb.laplacian[i] == sign) ib.push_back(i);
        if (ia.size() < 2 || ib.size() < 2) continue;
        cv::Mat da(static_cast<int>(ia.size()), fa.descriptors.cols, CV_32F),
            db(static_cast<int>(ib.size()), fb.descriptors.cols, CV_32F);
        for (size_t i = 0; i < ia.size(); ++i) fa.descriptors.row(ia[i]).copyTo(da.row(static_cast<int>(i)));
        for (size_t i = 0; i < ib.size(); ++i) fb.descriptors.row(ib[i]).copyTo(db.row(static_cast<int>(i)));
        std::vector<std::vector<cv::DMatch>> ab;
        std::vector<cv::DMatch> ba;
        flann.knnMatch(da, db, ab, 2);
        cv::FlannBasedMatcher back(cv::makePtr<cv::flann::KDTreeIndexParams>(4),
                                   cv::makePtr<cv::flann::SearchParams>(32));
        back.match(db, da, ba);
        for (const auto& m : ab) {
          if (m.size() < 2 || !(m[0].distance < 0.8f * m[1].distance)) continue;
          if (ba[m[0].trainIdx].trainIdx != m[0].queryIdx) continue;
          approx.push_back({ia[m[0].queryIdx], ib[m[0].trainIdx]});
        }
      }
    });
    cv::setNumThreads(default_threads);
    std::sort(approx.begin(), approx.end());
    size_t common = 0;
    for (const auto& m : exact) common += std::binary_search(approx.begin(), approx.end(), m);
    std::printf(
        "SURF matching %s-%s (%d x %d descriptors), one thread: exact %.1f ms, %zu matches; "
        "FLANN %.1f ms, %zu matches, %zu of the exact ones\n",
        pairs[0].a.c_str(), pairs[0].b.c_str(), fa.descriptors.rows, fb.descriptors.rows, t_exact, exact.size(),
        t_flann, approx.size(), common);
  }
  return 0;
}
