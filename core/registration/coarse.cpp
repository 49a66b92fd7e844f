// Coarse registration from common image features (the paper's 4.3): SURF on every photo, matches
// between every photo of the target and every photo of the source, each match lifted to a 3D-3D
// correspondence through the colour mapping's pixel -> point maps, then RANSAC-Kabsch.
#include <algorithm>
#include <atomic>
#include <cmath>
#include <exception>
#include <limits>
#include <map>
#include <mutex>
#include <opencv2/imgproc.hpp>
#include <sstream>
#include <thread>
#include <utility>

#include "core/common/error.h"
#include "core/registration/coarse.h"

namespace stationreg {

void CoarseOptions::Check() const {
  auto fail = [](const std::string& what) { throw InputError("coarse registration options: " + what); };
  surf.Check();
  match.Check();
  ransac.Check();
  if (min_matches < 0) fail("min_matches must not be negative");
  if (!(discontinuity_abs_m >= 0) || !std::isfinite(discontinuity_abs_m))
    fail("discontinuity_abs_m must be a non-negative number of metres");
  if (!(discontinuity_rel >= 0) || !std::isfinite(discontinuity_rel))
    fail("discontinuity_rel must be a non-negative fraction");
  if (discontinuity_window_px < 0 || discontinuity_window_px > 50)
    fail("discontinuity_window_px must lie in [0, 50]");
  if (!(lookup_radius_px >= 0) || !std::isfinite(lookup_radius_px) || lookup_radius_px > 50)
    fail("lookup_radius_px must lie in [0, 50]");
  if (!(accept_rotation_deg > 0)) fail("accept_rotation_deg must be positive (infinity accepts any fit)");
  if (!(accept_translation_m > 0)) fail("accept_translation_m must be positive (infinity accepts any fit)");
  if (!(accept_sigmas >= 0) || !std::isfinite(accept_sigmas)) fail("accept_sigmas must be a non-negative number");
}

namespace {

int ResolveThreads(int threads) {
  if (threads > 0) return threads;
  const unsigned hw = std::thread::hardware_concurrency();
  return hw > 0 ? int(hw) : 1;
}

// Runs fn(i) for i in [0, n) on up to `workers` threads. Work is claimed in index order and each
// index writes only its own output, so results do not depend on the thread count. The first
// exception (a cancel, a bad image) stops the remaining work and is rethrown here.
template <typename Fn>
void ParallelFor(int n, int workers, Fn fn) {
  workers = std::max(1, std::min(workers, n));
  if (workers == 1) {
    for (int i = 0; i < n; ++i) fn(i);
    return;
  }
  std::atomic<int> next{0};
  std::atomic<bool> stop{false};
  std::exception_ptr error;
  std::mutex error_mutex;
  auto body = [&]() {
    for (;;) {
      if (stop) return;
      const int i = next++;
      if (i >= n) return;
      try {
        fn(i);
      } catch (...) {
        std::lock_guard<std::mutex> lock(error_mutex);
        if (!error) error = std::current_exception();
        stop = true;
        return;
      }
    }
  };
  std::vector<std::thread> pool;
  for (int w = 1; w < workers; ++w) pool.emplace_back(body);
  body();
  for (auto& t : pool) t.join();
  if (error) std::rethrow_exception(error);
}

std::vector<int> Laplacians(const SurfFeatures& f) {
  std::vector<int> lap;
  lap.reserve(f.keypoints.size());
  for (const SurfKeypoint& k : f.keypoints) lap.push_back(k.laplacian);
  return lap;
}

// True when the surface seen around pixel (x, y) is continuous: enough of the window sees the
// cloud and the depth spread there stays within abs + rel * depth.
bool DepthContinuous(const PixelPointMap& map, double x, double y, const CoarseOptions& o) {
  const std::vector<float>& depth = map.depth();
  if (depth.size() != size_t(map.width()) * size_t(map.height())) return true;  // no depth kept
  const int cx = int(std::lround(x)), cy = int(std::lround(y));
  const int w = o.discontinuity_window_px;
  float lo = std::numeric_limits<float>::infinity(), hi = -lo;
  int seen = 0, total = 0;
  for (int v = cy - w; v <= cy + w; ++v) {
    for (int u = cx - w; u <= cx + w; ++u) {
      ++total;
      if (u < 0 || v < 0 || u >= map.width() || v >= map.height()) continue;
      const float d = depth[size_t(v) * map.width() + u];
      if (!std::isfinite(d)) continue;
      ++seen;
      lo = std::min(lo, d);
      hi = std::max(hi, d);
    }
  }
  if (2 * seen < total) return false;
  return double(hi) - double(lo) <= o.discontinuity_abs_m + o.discontinuity_rel * double(lo);
}

void CheckStationInputs(const Station& station, const StationFeatures& features, const TextureMaps& maps,
                        const char* role) {
  if (features.per_image.size() != station.images.size())
    throw InputError("coarse registration: " + std::string(role) + " station '" + station.id + "' has " +
                     std::to_string(station.images.size()) + " images but features for " +
                     std::to_string(features.per_image.size()));
  if (maps.image_maps.size() != station.images.size())
    throw InputError("coarse registration: " + std::string(role) + " station '" + station.id + "' has " +
                     std::to_string(station.images.size()) + " images but pixel -> point maps for " +
                     std::to_string(maps.image_maps.size()) + " (colour the station first)");
}

std::string TooFewMatches(int n, int m) {
  std::ostringstream os;
  os << "too few matches (" << n << " < " << m << ")";
  return os.str();
}

}  // namespace

StationFeatures ComputeStationFeatures(const Station& station, const SurfOptions& options, JobControl* job) {
  options.Check();
  const int n = int(station.images.size());
  for (int i = 0; i < n; ++i) {
    if (station.images[i].image.empty())
      throw InputError("station '" + station.id + "': image " + std::to_string(i) + " (" +
                       station.images[i].path + ") is not loaded");
  }
  StationFeatures out;
  out.per_image.resize(n);
  if (n == 0) return out;
  // Images are independent: spread them over the cores, and give each image's SURF the cores that
  // are left over (a single photo still uses them all).
  const int threads = ResolveThreads(options.threads);
  const int workers = std::min(threads, n);
  SurfOptions per_image = options;
  per_image.threads = std::max(1, threads / workers);
  std::atomic<int> done{0};
  std::mutex report_mutex;
  ReportProgress(job, 0.0, "image features");
  ParallelFor(n, workers, [&](int i) {
    CheckCancel(job);
    const cv::Mat& img = station.images[i].image;
    cv::Mat grey;
    if (img.channels() == 1) {
      grey = img;
    } else if (img.channels() == 3) {
      cv::cvtColor(img, grey, cv::COLOR_BGR2GRAY);
    } else if (img.channels() == 4) {
      cv::cvtColor(img, grey, cv::COLOR_BGRA2GRAY);
    } else {
      throw InputError("station '" + station.id + "': image " + std::to_string(i) + " (" +
                       station.images[i].path + ") has " + std::to_string(img.channels()) + " channels");
    }
    if (grey.depth() != CV_8U) {
      cv::Mat g8;
      grey.convertTo(g8, CV_8U);
      grey = g8;
    }
    out.per_image[i] = DetectAndDescribeSurf(grey, per_image);
    const int d = ++done;
    if (job) {
      std::lock_guard<std::mutex> lock(report_mutex);
      job->Report(double(d) / n, "image features");
    }
  });
  return out;
}

CoarseResult CoarseRegister(const Station& target, const StationFeatures& target_features,
                            const TextureMaps& target_maps, const Station& source,
                            const StationFeatures& source_features, const TextureMaps& source_maps,
                            const CoarseOptions& options, JobControl* job) {
  options.Check();
  CheckStationInputs(target, target_features, target_maps, "target");
  CheckStationInputs(source, source_features, source_maps, "source");
  CoarseResult result;

  const int nt = int(target.images.size()), ns = int(source.images.size());
  std::vector<std::vector<int>> target_lap(nt), source_lap(ns);
  for (int i = 0; i < nt; ++i) target_lap[i] = Laplacians(target_features.per_image[i]);
  for (int j = 0; j < ns; ++j) source_lap[j] = Laplacians(source_features.per_image[j]);

  // Each distinct pair of cloud points becomes one correspondence, however many photo pairs saw it.
  std::map<std::pair<int32_t, int32_t>, int> correspondence_of;
  ReportProgress(job, 0.0, "matching photos");
  for (int i = 0; i < nt; ++i) {
    const SurfFeatures& ft = target_features.per_image[i];
    const PixelPointMap& mt = target_maps.image_maps[i];
    for (int j = 0; j < ns; ++j) {
      CheckCancel(job);
      const SurfFeatures& fs = source_features.per_image[j];
      const PixelPointMap& ms = source_maps.image_maps[j];
      if (ft.keypoints.empty() || fs.keypoints.empty()) continue;
      const std::vector<DescriptorMatch> matches =
          MatchDescriptors(ft.descriptors, target_lap[i], fs.descriptors, source_lap[j], options.match);
      for (const DescriptorMatch& m : matches) {
        const SurfKeypoint& kt = ft.keypoints[m.a];
        const SurfKeypoint& ks = fs.keypoints[m.b];
        ImageMatch im;
        im.target_image = i;
        im.source_image = j;
        im.target_x = kt.x;
        im.target_y = kt.y;
        im.source_x = ks.x;
        im.source_y = ks.y;
        const int32_t pt = mt.width() > 0 ? mt.PointAt(kt.x, kt.y, options.lookup_radius_px) : -1;
        const int32_t ps = ms.width() > 0 ? ms.PointAt(ks.x, ks.y, options.lookup_radius_px) : -1;
        const bool valid_t = pt >= 0 && size_t(pt) < target.cloud.size();
        const bool valid_s = ps >= 0 && size_t(ps) < source.cloud.size();
        if (!valid_t || !valid_s) {
          ++result.dropped_no_point;
        } else if (!DepthContinuous(mt, kt.x, kt.y, options) || !DepthContinuous(ms, ks.x, ks.y, options)) {
          ++result.dropped_discontinuity;
        } else {
          auto [it, inserted] =
              correspondence_of.emplace(std::make_pair(pt, ps), int(result.target_points.size()));
          if (inserted) {
            result.target_points.push_back(target.cloud.positions[pt].cast<double>());
            result.source_points.push_back(source.cloud.positions[ps].cast<double>());
          }
          im.correspondence = it->second;
        }
        result.image_matches.push_back(im);
      }
      ReportProgress(job, double(i * ns + j + 1) / double(nt * ns), "matching photos");
    }
  }
  result.matches = int(result.image_matches.size());
  result.correspondences = int(result.target_points.size());

  if (result.matches < options.min_matches) {
    result.reason = TooFewMatches(result.matches, options.min_matches);
    return result;
  }
  CheckCancel(job);
  ReportProgress(job, 0.0, "RANSAC-Kabsch");
  const RansacKabschResult r = RansacKabsch(result.source_points, result.target_points, options.ransac);
  ReportProgress(job, 1.0, "RANSAC-Kabsch");
  result.iterations = r.iterations;
  result.inliers = int(r.inliers.size());
  result.rmse_m = r.rmse_m;
  result.rotation_sigma_deg = r.rotation_sigma_deg;
  result.translation_sigma_m = r.translation_sigma_m;
  if (!r.success) {
    // The count says how close it came; nothing is flagged as kept when the fit is refused.
    result.reason = r.reason;
    return result;
  }
  const double rot_bound = options.accept_sigmas * r.rotation_sigma_deg;
  const double trans_bound = options.accept_sigmas * r.translation_sigma_m;
  if (!(rot_bound <= options.accept_rotation_deg) || !(trans_bound <= options.accept_translation_m)) {
    std::ostringstream os;
    os.precision(3);
    os << "uncertain fit: " << r.inliers.size() << " inliers predict up to " << rot_bound << " deg / "
       << trans_bound * 100 << " cm of error (" << options.accept_sigmas << " sigma), over the "
       << options.accept_rotation_deg << " deg / " << options.accept_translation_m * 100
       << " cm accepted (too few or too clustered common features)";
    result.reason = os.str();
    return result;
  }
  result.inlier_indices = r.inliers;
  std::vector<char> is_inlier(result.target_points.size(), 0);
  for (int k : r.inliers) is_inlier[k] = 1;
  for (ImageMatch& im : result.image_matches)
    im.inlier = im.correspondence >= 0 && is_inlier[im.correspondence];
  result.success = true;
  result.target_from_source = r.target_from_source;
  return result;
}

}  // namespace stationreg
