// Session: prepares stations once, registers pairs (coarse by photos, planes or geometry, then fine), and whole
// projects (pairs in parallel, then the poses of ComposeStations).
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <exception>
#include <filesystem>
#include <functional>
#include <mutex>
#include <sstream>
#include <thread>
#include <unordered_map>

#include <Eigen/Eigenvalues>

#include "core/common/error.h"
#include "core/geometry/point_ops.h"
#include "core/io/project_io.h"
#include "core/pipeline/export.h"
#include "core/pipeline/jobs.h"
#include "core/pipeline/pipeline.h"
#include "core/pipeline/station_cache.h"

namespace stationreg {
namespace {

using Clock = std::chrono::steady_clock;

double Since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

std::string Fixed(double v, int prec) {
  std::ostringstream os;
  os.setf(std::ios::fixed);
  os.precision(prec);
  os << v;
  return os.str();
}

int ResolveThreads(int requested) {
  if (requested > 0) return requested;
  const unsigned h = std::thread::hardware_concurrency();
  return h ? static_cast<int>(h) : 1;
}

// Runs task(k) for k in [0, n) on up to `threads` threads; rethrows the exception of the lowest k.
template <class Task>
void ParallelTasks(int n, int threads, const Task& task) {
  if (n <= 0) return;
  const int t = std::max(1, std::min(threads, n));
  std::vector<std::exception_ptr> errors(n);
  std::atomic<int> next{0};
  std::atomic<bool> failed{false};
  auto worker = [&]() {
    for (;;) {
      const int k = next.fetch_add(1);
      if (k >= n) return;
      if (failed) continue;  // do not start new work after a failure
      try {
        task(k);
      } catch (...) {
        errors[k] = std::current_exception();
        failed = true;
      }
    }
  };
  std::vector<std::thread> pool;
  for (int i = 1; i < t; ++i) pool.emplace_back(worker);
  worker();
  for (auto& th : pool) th.join();
  for (auto& e : errors)
    if (e) std::rethrow_exception(e);
}

// Overall progress of parallel tasks: each task reports its own fraction, the parent sees the sum.
class ProgressHub {
 public:
  ProgressHub(JobControl* parent, int tasks, double begin, double end)
      : parent_(parent), fractions_(tasks, 0.0), begin_(begin), end_(end) {}
  std::unique_ptr<JobControl> Child(int task, const std::string& label) {
    if (!parent_) return nullptr;
    return std::make_unique<JobControl>(
        [this, task, label](double f, const std::string& stage) { Update(task, f, label + ": " + stage); });
  }
  void Done(int task, const std::string& label) { Update(task, 1.0, label + ": done"); }

 private:
  void Update(int task, double f, const std::string& stage) {
    if (!parent_) return;
    std::lock_guard<std::mutex> lock(mutex_);
    fractions_[task] = std::max(fractions_[task], std::clamp(f, 0.0, 1.0));  // never backwards
    double sum = 0;
    for (double x : fractions_) sum += x;
    const double overall = begin_ + (end_ - begin_) * sum / std::max<size_t>(1, fractions_.size());
    parent_->Report(overall, stage);  // throws Cancelled into the task when cancel was asked
  }
  JobControl* parent_;
  std::mutex mutex_;
  std::vector<double> fractions_;
  double begin_, end_;
};

// A step of a longer job: maps the step's own fraction into [lo, hi] of the parent's and prefixes
// its stage text.
std::unique_ptr<JobControl> SubJob(JobControl* parent, double lo, double hi) {
  if (!parent) return nullptr;
  return std::make_unique<JobControl>([parent, lo, hi](double f, const std::string& stage) {
    parent->Report(lo + (hi - lo) * std::clamp(f, 0.0, 1.0), stage);
  });
}

// Up to `n` source points spread evenly over the cloud (a stride, so deterministic).
std::vector<size_t> Sample(size_t size, size_t n) {
  std::vector<size_t> out;
  if (size == 0) return out;
  const size_t step = std::max<size_t>(1, size / n);
  for (size_t i = 0; i < size; i += step) out.push_back(i);
  return out;
}

const Plane* FindPlane(const std::vector<Plane>& planes, int id) {
  for (const Plane& p : planes)
    if (p.id == id) return &p;
  return nullptr;
}

// Source points sampled for the acceptance tests and the whole-cloud fit (a stride, so deterministic).
constexpr size_t kAcceptanceSample = 20000;

// The source's sample points (a stride of at most kAcceptanceSample) under target_from_source, appended to *queries.
void AppendSampleUnder(const Cloud& source, const Mat4& target_from_source, std::vector<Vec3>* queries) {
  const std::vector<size_t> sample = Sample(source.size(), kAcceptanceSample);
  const Mat3 R = target_from_source.topLeftCorner<3, 3>();
  const Vec3 t = target_from_source.topRightCorner<3, 1>();
  queries->reserve(queries->size() + sample.size());
  for (size_t i : sample) queries->push_back(R * source.positions[i].cast<double>() + t);
}

// The share of near[begin, end) that is set (0 for an empty range).
double ShareSet(const std::vector<uint8_t>& near, size_t begin, size_t end) {
  size_t close = 0;
  for (size_t k = begin; k < end; ++k) close += near[k];
  return end > begin ? static_cast<double>(close) / static_cast<double>(end - begin) : 0.0;
}

// For each pose, the fraction of the source's sample points that have a point of the target within `radius` under
// it; all poses' questions are answered by one streaming pass over the target (no index of a whole station is
// built for a few thousand questions).
std::vector<double> NearShares(const Cloud& target, double radius, const Cloud& source, const std::vector<Mat4>& poses,
                               int threads) {
  std::vector<Vec3> queries;
  std::vector<size_t> begin;
  for (const Mat4& pose : poses) {
    begin.push_back(queries.size());
    AppendSampleUnder(source, pose, &queries);
  }
  begin.push_back(queries.size());
  const std::vector<uint8_t> near = NearQueries(target.positions, queries, radius, threads);
  std::vector<double> shares;
  for (size_t k = 0; k + 1 < begin.size(); ++k) shares.push_back(ShareSet(near, begin[k], begin[k + 1]));
  return shares;
}

// The report's point-to-plane distances of the used plane pairs' source inliers that lie in the overlap (within
// the overlap distance of a target point under the result), under the starting estimate and under the result (a
// sample). Its questions (`moved`, the sample under the result) are asked of the target together with the
// overlap share's; `near` holds the answers.
struct PlaneDistanceSample {
  struct Candidate {
    const Plane* target_plane;
    Vec3 p;
  };
  std::vector<Candidate> candidates;
  std::vector<Vec3> moved;
};
PlaneDistanceSample PlaneDistanceQueries(const FineResult& fine, const std::vector<Plane>& target_planes,
                                         const std::vector<Plane>& source_planes, const Cloud& source,
                                         const Mat4& after) {
  const Mat3 R = after.topLeftCorner<3, 3>();
  const Vec3 t = after.topRightCorner<3, 1>();
  PlaneDistanceSample out;
  for (const PlanePair& pp : fine.plane_pairs) {
    if (!pp.used) continue;
    const Plane* tp = FindPlane(target_planes, pp.target_plane);
    const Plane* sp = FindPlane(source_planes, pp.source_plane);
    if (!tp || !sp) continue;
    const size_t step = std::max<size_t>(1, sp->inliers.size() / 2000);
    for (size_t k = 0; k < sp->inliers.size(); k += step) {
      const uint32_t idx = sp->inliers[k];
      if (idx >= source.size()) continue;
      const Vec3 p = source.positions[idx].cast<double>();
      out.candidates.push_back({tp, p});
      out.moved.push_back(R * p + t);
    }
  }
  return out;
}
void PlaneDistances(const PlaneDistanceSample& sample, const uint8_t* near, const Mat4& before,
                    std::vector<float>* d_before, std::vector<float>* d_after) {
  const Mat3 R0 = before.topLeftCorner<3, 3>();
  const Vec3 t0 = before.topRightCorner<3, 1>();
  for (size_t k = 0; k < sample.candidates.size(); ++k) {
    if (!near[k]) continue;
    const PlaneDistanceSample::Candidate& c = sample.candidates[k];
    d_after->push_back(static_cast<float>(c.target_plane->SignedDistance(sample.moved[k])));
    d_before->push_back(static_cast<float>(c.target_plane->SignedDistance(R0 * c.p + t0)));
  }
}

// ---- One pair's registration as a sequence of steps ------------------------------------------------------
// Each step returns its own result; RegisterPair records them and takes the pipeline's decisions. Reasons are
// worded for the window and the command line alike: they name the cause, not a command-line switch.

// The estimate the fine stage starts from (or that stage coarse returns), and how it was obtained.
struct StartingEstimate {
  bool ok = false;
  Mat4 target_from_source = Mat4::Identity();
  CoarseMethod method = CoarseMethod::kNone;
  std::string failure;  // when !ok
  std::string tried;    // what the automatic choice tried before the method that gave it
};

// Photos that see none of their own station's cloud cannot lift a match: they are named, since the cause
// is then the camera's pose or intrinsics, not the scene.
std::string BlindPhotos(const Station& st, const StationData& d) {
  std::string blind;
  for (size_t k = 0; k < d.maps.visible_points.size(); ++k)
    if (d.maps.visible_points[k] == 0) blind += (blind.empty() ? "" : ", ") + st.images[k].path;
  if (blind.empty()) return "";
  return "; station " + st.id + ": its camera sees none of its cloud in " + blind +
         " (check station_from_camera and the camera's intrinsics)";
}

std::string OrDefault(const std::string& s, const char* fallback) { return s.empty() ? std::string(fallback) : s; }

// The stations' given poses (stage fine).
StartingEstimate GivenEstimate(const Station& T, const Station& S) {
  StartingEstimate e;
  for (const Station* st : {&T, &S}) {
    if (!st->world_from_station) {
      e.failure = "no coarse alignment yet: the fine stage starts from the stations' world_from_station, and " +
                  st->id + " has none (give it in the project, align the pair by hand, or run the coarse stage first)";
      return e;
    }
  }
  e.ok = true;
  e.method = CoarseMethod::kGiven;
  // Poses are in the file frames; registration works between the clouds as held (minus their shifts).
  e.target_from_source =
      HeldFromFile(InverseRigid(*T.world_from_station) * *S.world_from_station, T.cloud.shift, S.cloud.shift);
  return e;
}

}  // namespace

Mat4 ManualCoarseEstimate(const ManualCoarse& manual, const FineOptions& fine, double* rmse_m) {
  if (rmse_m) *rmse_m = 0;
  if (manual.target_from_source) {
    if (!IsRigid(*manual.target_from_source, 1e-3))
      throw InputError("the operator's target_from_source is not a rigid transform");
    return MakeRigid(ProjectToRotation(manual.target_from_source->topLeftCorner<3, 3>()),
                     manual.target_from_source->topRightCorner<3, 1>());
  }
  const size_t n = manual.point_pairs.size();
  if (n < 3)
    throw InputError("an alignment by hand needs at least three point pairs (" + std::to_string(n) + " given)");
  std::vector<Vec3> src, dst;
  for (const auto& [t, s] : manual.point_pairs) {
    if (!t.allFinite() || !s.allFinite()) throw InputError("a point pair of the alignment by hand is not finite");
    dst.push_back(t);
    src.push_back(s);
  }
  // Three points nearly in a line leave the rotation about that line to the picks' error: the predicted
  // rotation error (the picks' residual over the points' spread across their main direction) must stay
  // within the fine stage's reach (its plane pairing admits normals within max_normal_angle_deg).
  Vec3 mean = Vec3::Zero();
  for (const Vec3& p : src) mean += p;
  mean /= static_cast<double>(n);
  Mat3 C = Mat3::Zero();
  for (const Vec3& p : src) C += (p - mean) * (p - mean).transpose();
  Eigen::SelfAdjointEigenSolver<Mat3> es(C / static_cast<double>(n));
  const double across = std::sqrt(std::max(0.0, es.eigenvalues()(1))),
               along = std::sqrt(std::max(0.0, es.eigenvalues()(2)));
  if (!(across > 1e-6 * std::max(1.0, along)))
    throw InputError("the point pairs of the alignment by hand lie on one line: pick a third point off it");
  Mat4 T;
  if (!Kabsch(src, dst, &T)) throw InputError("the point pairs of the alignment by hand give no rigid transform");
  double ss = 0;
  for (size_t i = 0; i < n; ++i)
    ss += (T.topLeftCorner<3, 3>() * src[i] + T.topRightCorner<3, 1>() - dst[i]).squaredNorm();
  const double rmse = std::sqrt(ss / n);
  if (rmse_m) *rmse_m = rmse;
  const double predicted_deg = std::atan2(rmse, across) * 180.0 / M_PI;
  if (predicted_deg > fine.max_normal_angle_deg) {
    throw InputError("the point pairs of the alignment by hand disagree by " + Fixed(rmse, 3) + " m over a spread of " +
                     Fixed(across, 3) + " m across their line: about " + Fixed(predicted_deg, 1) +
                     " deg of rotation left, more than the fine step's " + Fixed(fine.max_normal_angle_deg, 1) +
                     " deg reach (pick points farther apart, or check the pairs)");
  }
  return T;
}

namespace {

// The coarse step: photos, planes and the clouds' geometry in the order the mode asks for, each recorded
// in `r` with its own result. `ensure_planes` prepares both stations' planes when the plane step needs them.
StartingEstimate CoarseStep(const Station& T, const StationData& dt, const Station& S, const StationData& ds,
                            const PipelineOptions& options, const std::function<void()>& ensure_planes, JobControl* job,
                            PairResult* r) {
  StartingEstimate e;
  const CoarseMode mode = options.coarse_mode;
  const bool photos_possible = !T.images.empty() && !S.images.empty();
  if (mode == CoarseMode::kPhotos && !photos_possible) {
    e.failure = "coarse registration by photos needs photos on both stations, and " + (T.images.empty() ? T.id : S.id) +
                " has none: register it by planes or geometry, or add its images";
    return e;
  }
  std::string photo_failure, plane_failure, geometry_failure;
  const auto take = [&](const Mat4& m, CoarseMethod method) {
    e.ok = true;
    e.target_from_source = m;
    e.method = method;
  };
  if (mode == CoarseMode::kPhotos || (mode == CoarseMode::kAuto && photos_possible)) {
    r->coarse =
        CoarseRegister(T, dt.features, dt.maps, S, ds.features, ds.maps, options.coarse, SubJob(job, 0.0, 0.3).get());
    const CoarseResult& c = *r->coarse;
    if (c.success) {
      take(c.target_from_source, CoarseMethod::kPhotos);
    } else {
      photo_failure = OrDefault(c.reason, "no consistent matches") + BlindPhotos(T, dt) + BlindPhotos(S, ds);
    }
    r->steps.push_back({"coarse: photos",
                        std::to_string(c.matches) + " matches, " + std::to_string(c.correspondences) +
                            " lifted to 3D, " + std::to_string(c.inliers) + " RANSAC inliers",
                        c.success,
                        c.success ? "consistent matches (RMSE " + Fixed(c.rmse_m, 3) + " m)" : photo_failure});
  }
  if (!e.ok && (mode == CoarseMode::kAuto || mode == CoarseMode::kPlanes)) {
    ensure_planes();
    r->plane_coarse =
        PlaneCoarseRegister(T.cloud, dt.planes, S.cloud, ds.planes, options.plane_coarse, SubJob(job, 0.5, 0.55).get());
    const PlaneCoarseResult& c = *r->plane_coarse;
    if (c.success) take(c.target_from_source, CoarseMethod::kPlanes);
    else plane_failure = OrDefault(c.reason, "no consistent plane triple");
    r->steps.push_back({"coarse: planes",
                        std::to_string(c.hypotheses) + " plane-triple hypotheses, best agreement " +
                            Fixed(c.agreement, 3) + ", runner-up " + Fixed(c.runner_up_agreement, 3),
                        c.success,
                        c.success ? "agreement " + Fixed(c.agreement, 3) + " (at least " +
                                        Fixed(options.plane_coarse.min_agreement, 3) + ")"
                                  : plane_failure});
  }
  if (!e.ok && (mode == CoarseMode::kAuto || mode == CoarseMode::kGeometry)) {
    // The clouds' shape alone: local descriptors matched between the stations, verified by how much of the
    // source they bring onto the target, and refused when the scene allows more than one answer.
    r->geometry_coarse = GeometryCoarseRegister(T.cloud, dt.origin, S.cloud, ds.origin, options.geometry_coarse,
                                                SubJob(job, 0.55, 0.6).get());
    const GeometryCoarseResult& g = *r->geometry_coarse;
    if (g.success) take(g.target_from_source, CoarseMethod::kGeometry);
    else geometry_failure = OrDefault(g.reason, "no consistent descriptor matches");
    r->steps.push_back(
        {"coarse: geometry",
         std::to_string(g.correspondences) + " descriptor matches, " + std::to_string(g.inliers) +
             " inliers, agreement " + Fixed(g.agreement, 3) + ", runner-up " + Fixed(g.runner_up_agreement, 3),
         g.success,
         g.success ? "agreement " + Fixed(g.agreement, 3) + ", clearly ahead of the runner-up" : geometry_failure});
  }
  // What the automatic choice tried before the method that gave the coarse estimate.
  if (mode == CoarseMode::kAuto && r->plane_coarse) {
    e.tried = !photo_failure.empty() ? "photos failed: " + photo_failure
                                     : "no photos on " + std::string(T.images.empty() ? T.id : S.id);
    if (r->geometry_coarse) e.tried += "; planes failed: " + plane_failure;
    if (e.ok) e.tried += std::string("; coarse from ") + ToString(e.method);
  }
  if (!e.ok) {
    std::string why, sep;
    if (!photo_failure.empty()) {
      why += "photos: " + photo_failure;
      sep = "; ";
    }
    if (r->plane_coarse) {
      why += sep + "planes: " + plane_failure;
      sep = "; ";
    }
    if (r->geometry_coarse) why += sep + "geometry: " + geometry_failure;
    e.failure = "coarse step failed: " + why + " (check that the stations see the same part of the site)";
  }
  return e;
}

// A station's range noise: its scanner's specification from the project, else estimated from its planes.
RangeNoise RangeNoiseOf(const Station& st, const StationData& d, const PipelineOptions& options) {
  if (st.range_noise) return *st.range_noise;
  return EstimateRangeNoise(st.cloud, d.origin, d.planes, options.default_range_noise);
}

// The pose's own uncertainty for the free-space test, as a displacement growing with a point's range from its
// scanner (1 sigma; the test takes k_sigma of it). It must never grow with a poor fit, or a wrong pose would
// loosen the test that is to catch it:
// - by the whole-cloud ICP: its standard errors from the measured surface noise over the constraint in each
//   direction (IcpResult::pose_sigma_*); a point at range r from its scanner lies within r + |origin - centre|
//   of the rotation centre, so it moves by at most sigma_t + sigma_rot (|origin - centre| + r);
// - by the planes alone: their residual, but at most the used planes' own scatter about their fits (noise and
//   the surfaces' roughness, not the pose's misfit);
// - a coarse-only result: the accuracy a coarse step promises (5 deg and 0.25 m, as the pose graph takes it
//   for stage coarse), as k-sigma bounds.
RangeNoise PoseUncertainty(const PairResult& r, const StationData& dt, const StationData& ds, const Mat4& pose,
                           const PipelineOptions& options) {
  RangeNoise p;
  p.source = "pose";
  if (r.FineOk()) {
    const bool by_icp = r.fine_decision->method != FineMethod::kPlanes && r.icp;
    if (by_icp) {
      const IcpResult& ic = *r.icp;
      const Vec3 os = pose.topLeftCorner<3, 3>() * ds.origin + pose.topRightCorner<3, 1>();
      const double offset = std::max((dt.origin - ic.rotation_centre).norm(), (os - ic.rotation_centre).norm());
      p.sigma_m = ic.pose_sigma_translation_m + ic.pose_sigma_rotation_rad * offset;
      p.per_m = ic.pose_sigma_rotation_rad;
      return p;
    }
    double scatter2 = 0;
    int used = 0;
    if (r.fine) {
      const auto rms_of = [](const std::vector<Plane>& planes, int id) {
        for (const Plane& pl : planes)
          if (pl.id == id) return pl.rms_m;
        return 0.0;
      };
      for (const PlanePair& pp : r.fine->plane_pairs) {
        if (!pp.used) continue;
        const double a = rms_of(dt.planes, pp.target_plane), b = rms_of(ds.planes, pp.source_plane);
        scatter2 += a * a + b * b;
        ++used;
      }
    }
    const double scatter = used ? std::sqrt(scatter2 / used) : 0.0;
    p.sigma_m = std::min(r.fine ? r.fine->rmse_m : 0.0, scatter);
    return p;
  }
  const double k = options.free_space.k_sigma;
  p.sigma_m = 0.25 / k;
  p.per_m = std::tan(5.0 * M_PI / 180) / k;
  return p;
}

std::string DescribeNoise(const RangeNoise& n) {
  return Fixed(1000 * n.sigma_m, 2) + " mm + " + Fixed(1000 * n.per_m, 3) + " mm/m + " + Fixed(1000 * n.per_m2, 3) +
         " mm/m2, footprint " + Fixed(1000 * n.footprint_rad, 2) + " mrad (" + n.source + ")";
}

std::string DescribeIcp(const IcpResult& ic) {
  std::ostringstream os;
  os.precision(3);
  os << "conditioning " << ic.conditioning << " (weakest: " << ic.weakest_direction << "), residual " << ic.rmse_m
     << " m, overlap " << ic.fitness << ", " << ic.iterations << " iterations, pose standard error "
     << ic.pose_sigma_translation_m << " m and " << ic.pose_sigma_rotation_rad * 180 / M_PI
     << " deg, slide along the weakest direction " << ic.weakest_slide_m << " m";
  if (ic.slow_convergence)
    os << " (its last steps no longer shrink fast: at most " << ic.remaining_m
       << " m more to come or wandered over the last ten, below the noise)";
  return os.str();
}

// What the fine stage needs besides the two stations: the whole-cloud ICP and a whole-cloud fit measure
// (fraction of the source's sample within the ICP's final distance of the target under a pose).
struct FineTools {
  std::function<IcpResult(const Mat4& start, JobControl* job)> icp;
  std::function<IcpResult(const Mat4& start, JobControl* job)> refine;  // the refinement's ICP
  // The whole-cloud fit measure under each pose (one pass over the target for all of them).
  std::function<std::vector<double>(const std::vector<Mat4>&)> fit;
  size_t fit_points = 0;  // source points the fit measure counts
};

// The scan's angular step (radians): the solid angle its points cover seen from the scanner (equal-area
// direction cells of about 1.4 x 1.4 deg that hold a point, over a strided sample of at most 200000 points)
// over the number of points. 0 for an empty cloud.
double AngularStep(const Cloud& cloud, const Vec3& origin) {
  const size_t n = cloud.size();
  if (n == 0) return 0;
  constexpr int kAz = 256, kZ = 128;  // azimuth cells x cells of equal height in sin(elevation)
  std::vector<uint8_t> hit(kAz * kZ, 0);
  const size_t stride = std::max<size_t>(1, n / 200000);
  for (size_t i = 0; i < n; i += stride) {
    const Vec3 d = cloud.positions[i].cast<double>() - origin;
    const double r = d.norm();
    if (!(r > 0)) continue;
    const int a = std::clamp(static_cast<int>((std::atan2(d.y(), d.x()) + M_PI) / (2 * M_PI) * kAz), 0, kAz - 1);
    const int z = std::clamp(static_cast<int>((d.z() / r + 1) / 2 * kZ), 0, kZ - 1);
    hit[z * kAz + a] = 1;
  }
  const double cells = static_cast<double>(std::count(hit.begin(), hit.end(), 1));
  const double solid_angle = cells * 4 * M_PI / (kAz * kZ);
  return std::sqrt(solid_angle / static_cast<double>(n));
}

// The whole-cloud ICP at the resolution the scans have where the stations overlap: the shared surfaces lie
// at about the stations' distance from the target's scanner, where its points are spacing = distance x
// angular step apart. Normals need several neighbours (radius 1.5 spacings) and a source point's nearest
// target point on the same surface may be half a spacing away, so the voxel and the final correspondence
// distance are at least half a spacing and the first one 1.4 spacings. A dense scan (spacing under the
// options' own scales) keeps the options as they are.
IcpOptions IcpAtScanSpacing(const IcpOptions& o, double spacing) {
  IcpOptions io = o;
  if (!(spacing > 0)) return io;
  io.voxel_m = std::max(o.voxel_m, 0.5 * spacing);
  io.normal_radius_m = std::max(o.normal_radius_m, 1.5 * spacing);
  io.max_distance_end_m = std::max(o.max_distance_end_m, 0.5 * spacing);
  io.max_distance_start_m = std::max(o.max_distance_start_m, 1.4 * spacing);
  return io;
}

// Every stride-th point (scan order: an even angular subsample), at most max_points; positions only.
Cloud Thinned(const Cloud& cloud, size_t max_points) {
  Cloud out;
  out.shift = cloud.shift;
  const size_t n = cloud.size(), stride = std::max<size_t>(1, (n + max_points - 1) / max_points);
  out.positions.reserve(n / stride + 1);
  for (size_t i = 0; i < n; i += stride) out.positions.push_back(cloud.positions[i]);
  return out;
}

// Whether an ICP's pose fits the whole clouds at least as well as the planes' solve it started from: its share
// of the source's sample within the ICP's final distance of the target is no more than two binomial standard
// errors (of the planes' share, over the sample's points) below the planes' share.
struct FitComparison {
  double icp = 0, planes = 0, standard_error = 0;
  bool at_least_as_well = true;
  std::string said;  // "3.4% against 4.2% of S22 within 0.020 m of S21"
};

FitComparison CompareFits(const FineTools& tools, const Mat4& icp_pose, const Mat4& planes_pose, const PairResult& pr,
                          const PipelineOptions& options) {
  FitComparison c;
  const std::vector<double> shares = tools.fit({icp_pose, planes_pose});
  c.icp = shares[0];
  c.planes = shares[1];
  const double n = static_cast<double>(std::max<size_t>(1, tools.fit_points));
  c.standard_error = std::sqrt(std::max(c.planes * (1 - c.planes), 1.0 / n) / n);
  c.at_least_as_well = c.icp + 2 * c.standard_error >= c.planes;
  c.said = Fixed(100 * c.icp, 1) + "% against " + Fixed(100 * c.planes, 1) + "% of " + pr.source + " within " +
           Fixed(options.icp.max_distance_end_m, 3) + " m of " + pr.target;
  return c;
}

// The fine stage's decision from the planes' own result: where the planes leave a direction free (or give
// no solve), the whole-cloud ICP may fix it, and only when its own tests say it does; a direction still free
// is taken from the starting estimate only when that estimate is good along it on its own terms.
FineDecision DecideFine(const FineResult& planes, const StartingEstimate& start, const PairResult& pr,
                        const PipelineOptions& options, const FineTools& tools, JobControl* job,
                        std::optional<IcpResult>* icp, std::vector<PairStep>* steps) {
  FineDecision d;
  d.success = planes.success;
  d.reason = planes.reason;
  d.target_from_source = planes.success ? planes.target_from_source : start.target_from_source;
  d.direction_from_start = planes.success && planes.coarse_fallback_axis;
  steps->push_back({"fine: planes",
                    std::to_string(planes.plane_pairs.size()) + " candidate plane pairs, " +
                        std::to_string(planes.used_plane_pairs) + " used",
                    planes.success,
                    planes.success ? (planes.coarse_fallback_axis ? "solved, with a direction the planes leave free "
                                                                    "kept from the starting estimate"
                                                                  : "every direction fixed by the planes (RMSE " +
                                                                        Fixed(planes.rmse_m, 4) + " m)")
                                   : OrDefault(planes.reason, "no consistent plane pairs")});

  // 1. The whole clouds where the planes leave something free.
  if (options.fine_icp && (!planes.success || planes.coarse_fallback_axis)) {
    const std::string planes_said =
        planes.success ? "planes left a direction free (kept from the coarse estimate)"
                       : "planes failed (" + OrDefault(planes.reason, "no consistent plane pairs") + ")";
    *icp = tools.icp(d.target_from_source, SubJob(job, 0.0, 0.5).get());
    const IcpResult& ic = **icp;
    // From the planes' solve, the ICP is to fix what the planes leave free, not to undo what they fix: the
    // directions they fix fit the whole clouds, so a pose that fits them worse than the planes' solve (beyond two
    // standard errors of the share) moved a fixed direction, whatever its own tests say (a weakly conditioned
    // ICP over a small overlap can settle in a wrong minimum and still converge).
    bool fits = true;
    std::string fit_said;
    if (ic.success && planes.success && tools.fit) {
      const FitComparison c = CompareFits(tools, ic.target_from_source, planes.target_from_source, pr, options);
      fits = c.at_least_as_well;
      fit_said = c.said;
    }
    steps->push_back(
        {"fine: whole-cloud ICP",
         "from the " + std::string(planes.success ? "planes' solve" : "starting estimate") + ": " + DescribeIcp(ic),
         ic.success && fits,
         !ic.success ? ic.reason
         : fits      ? "converged, every direction fixed" + (fit_said.empty() ? std::string() : " (" + fit_said + ")")
                     : "it fits the whole clouds worse than the planes' solve it started from (" + fit_said +
                      "): it moved a direction the planes fix"});
    if (ic.success && !fits) {
      d.notes.push_back(planes_said +
                        "; point-to-plane ICP on the full clouds converged but fits them worse than the "
                        "planes' solve (" +
                        fit_said + "), so it is not taken; " + DescribeIcp(ic));
      icp->reset();
    } else if (ic.success) {
      d.notes.push_back(planes_said + "; point-to-plane ICP on the full clouds fixed it, " + DescribeIcp(ic));
      d.method = planes.success ? FineMethod::kPlanesIcp : FineMethod::kIcp;
      d.success = true;
      d.reason.clear();
      d.direction_from_start = false;
      d.target_from_source = ic.target_from_source;
    } else {
      d.notes.push_back(planes_said + "; point-to-plane ICP on the full clouds did not fix it: " + ic.reason + "; " +
                        DescribeIcp(ic));
      if (!planes.success)
        d.reason = OrDefault(planes.reason, "no consistent plane pairs") +
                   "; point-to-plane ICP on the full clouds did not fix it: " + ic.reason;
    }
  }
  // 1b. The planes fixed every direction: the whole-cloud ICP refines their solve.
  if (options.fine_icp && options.icp_refine && planes.success && !planes.coarse_fallback_axis && tools.refine) {
    IcpResult ic = tools.refine(planes.target_from_source, SubJob(job, 0.0, 1.0).get());
    std::string why = ic.reason;
    bool take = ic.success;
    if (take) {
      const FitComparison c = CompareFits(tools, ic.target_from_source, planes.target_from_source, pr, options);
      take = c.at_least_as_well;
      why = (take ? "converged, every direction fixed, and it fits the whole clouds at least as well as the planes' "
                    "solve ("
                  : "it fits the whole clouds worse than the planes' solve (") +
            c.said + ")";
    }
    steps->push_back({"fine: whole-cloud ICP refinement", "from the planes' solve: " + DescribeIcp(ic), take, why});
    if (take) {
      d.notes.push_back("point-to-plane ICP on the whole clouds refined the planes' solve, " + DescribeIcp(ic));
      d.method = FineMethod::kPlanesIcp;
      d.target_from_source = ic.target_from_source;
      *icp = std::move(ic);
    } else {
      d.notes.push_back("the whole-cloud ICP refinement was not kept (" + why + "); the planes' solve stands");
    }
    return d;
  }
  if (!d.success || !d.direction_from_start) return d;

  // 2. A direction nothing fixed comes from the starting estimate. That stands only when the estimate is
  // good along it on its own terms and the planes' solve does not pull the clouds apart: a coarse estimate
  // from photos carries its predicted error (it was accepted on it), a given or manual one is the operator's,
  // a geometric one is good to about its voxel only; and the planes' solve must fit the whole clouds at least
  // as well as the estimate it started from.
  std::string doubt;
  if (start.method == CoarseMethod::kGeometry) {
    doubt = "a direction the planes leave free is not taken from a geometric coarse estimate (good to about its " +
            Fixed(pr.geometry_coarse ? pr.geometry_coarse->voxel_m : 0.0, 3) + " m voxel only)";
  } else {
    const std::vector<double> fits = tools.fit({planes.target_from_source, start.target_from_source});
    const double fit_fine = fits[0], fit_start = fits[1];
    if (fit_fine < fit_start) {
      doubt = "the planes' solve fits the whole clouds worse than the coarse estimate it started from (" +
              Fixed(100 * fit_fine, 1) + "% against " + Fixed(100 * fit_start, 1) + "% of " + pr.source + " within " +
              Fixed(options.icp.max_distance_end_m, 3) + " m of " + pr.target + ")";
    }
  }
  steps->push_back(
      {"fine: free direction",
       std::string("the planes' solve with a direction kept from the ") + ToString(start.method) + " estimate",
       doubt.empty(),
       doubt.empty() ? "the starting estimate is trusted along it and the planes' solve "
                       "fits the whole clouds at least as well"
                     : doubt});
  if (doubt.empty()) return d;
  // Last chance: the whole clouds from the starting estimate itself.
  std::optional<IcpResult> again;
  if (options.fine_icp) again = tools.icp(start.target_from_source, SubJob(job, 0.5, 1.0).get());
  if (again) {
    steps->push_back({"fine: whole-cloud ICP", "from the starting estimate: " + DescribeIcp(*again), again->success,
                      again->success ? "converged, every direction fixed" : again->reason});
  }
  if (again && again->success) {
    d.notes.push_back(doubt + "; point-to-plane ICP on the full clouds from the coarse estimate fixed it");
    *icp = *again;
    d.method = FineMethod::kIcp;
    d.direction_from_start = false;
    d.target_from_source = again->target_from_source;
  } else {
    d.success = false;
    d.reason = "the planes leave a direction free and nothing else fixes it: " + doubt;
    if (again) d.reason += "; point-to-plane ICP on the full clouds from the coarse estimate: " + again->reason;
  }
  return d;
}

}  // namespace

struct Session::Impl {
  Project project;
  std::shared_ptr<StationCache> cache;
  std::vector<StationData> data;
  std::vector<std::unique_ptr<std::mutex>> locks;
  std::mutex grid_lock;
  std::map<int, std::shared_ptr<const StationView>> views;
  bool reuse_pairs = true;
  bool release_stations = true;

  // The station's view for the free-space test, with its range noise (data[index].range_noise, set by the
  // caller).
  std::shared_ptr<const StationView> View(int index) {
    {
      std::lock_guard<std::mutex> lock(grid_lock);
      auto it = views.find(index);
      if (it != views.end()) return it->second;
    }
    // A raw hybrid scan's rays start on the line scanners, off the body's axis, at their heights: the view
    // is centred on them and allows for their spread.
    const Station& st = project.stations[index];
    Vec3 origin = data[index].origin;
    double spread = 0;
    if (st.source.kind == CloudSource::Kind::kRaw) {
      auto it = project.scanners.find(st.source.scanner);
      if (it != project.scanners.end() && !it->second.lines.empty()) {
        double z = 0;
        for (const LineScannerMount& m : it->second.lines) z += m.d1;
        origin = origin + Vec3(0, 0, z / static_cast<double>(it->second.lines.size()));
        for (const LineScannerMount& m : it->second.lines)
          spread = std::max(spread, std::hypot(std::hypot(m.r2, m.d3), m.d1 - origin.z()));
      }
    }
    auto v = std::make_shared<const StationView>(st.cloud, origin, *data[index].range_noise, spread);
    std::lock_guard<std::mutex> lock(grid_lock);
    return views.emplace(index, v).first->second;
  }
};

void PipelineOptions::Check() const {
  texture.Check();
  coarse.Check();
  planes.Check();
  fine.Check();
  icp.Check();
  plane_coarse.Check();
  geometry_coarse.Check();
  pose_graph.Check();
  auto_pairs.Check();
  if (!(overlap_distance_m > 0)) throw InputError("pipeline: overlap_distance_m must be > 0");
  if (!(min_overlap >= 0 && min_overlap <= 1)) throw InputError("pipeline: min_overlap must be in [0, 1]");
  if (!(max_free_space_conflict >= 0 && max_free_space_conflict <= 1))
    throw InputError("pipeline: max_free_space_conflict must be in [0, 1]");
  free_space.Check();
  if (!default_range_noise.Valid())
    throw InputError("pipeline: default_range_noise must have sigma_m, per_m, per_m2 >= 0, not all 0");
  if (threads < 0) throw InputError("pipeline: threads must be >= 0 (0 = all cores)");
  if (!(icp_refine_voxel_m > 0) || !std::isfinite(icp_refine_voxel_m))
    throw InputError("pipeline: fine.icp.refine_voxel_m must be > 0");
  if (!(icp_refine_normal_radius_m > icp_refine_voxel_m) || !std::isfinite(icp_refine_normal_radius_m))
    throw InputError("pipeline: fine.icp.refine_normal_radius_m must exceed fine.icp.refine_voxel_m");
  if (icp_refine_source_points < 100) throw InputError("pipeline: fine.icp.refine_source_points must be >= 100");
  if (icp_refine_max_points < 1000) throw InputError("pipeline: fine.icp.refine_max_points must be >= 1000");
}

Session::Session(Project project) : impl_(std::make_unique<Impl>()) {
  impl_->project = std::move(project);
  impl_->data.resize(impl_->project.stations.size());
  for (size_t i = 0; i < impl_->project.stations.size(); ++i) impl_->locks.push_back(std::make_unique<std::mutex>());
}

Session::~Session() = default;

Project& Session::project() { return impl_->project; }
const Project& Session::project() const { return impl_->project; }

const StationData& Session::Data(int index) const {
  if (index < 0 || index >= static_cast<int>(impl_->data.size()))
    throw InputError("no station with index " + std::to_string(index));
  return impl_->data[index];
}

void Session::UseCache(std::shared_ptr<StationCache> cache) { impl_->cache = std::move(cache); }
StationCache* Session::cache() const { return impl_->cache.get(); }

void Session::PrepareStation(int index, const PipelineOptions& options, JobControl* job) {
  PrepareStationFor(index, options, true, true, job);
}

void Session::PrepareStationFor(int index, const PipelineOptions& options, bool features, bool planes,
                                JobControl* job) {
  if (index < 0 || index >= static_cast<int>(impl_->data.size()))
    throw InputError("no station with index " + std::to_string(index));
  std::lock_guard<std::mutex> lock(*impl_->locks[index]);
  Station& st = impl_->project.stations[index];
  StationData& d = impl_->data[index];
  const auto t0 = Clock::now();
  StationCache* cache = impl_->cache.get();
  if (!d.prepared) {
    if (cache && !st.loaded) d.cache_key = StationCache::BaseKey(impl_->project, index, options.texture);
    if (cache && !st.loaded && cache->Load(StationCache::Part::kBase, d.cache_key, st, d)) {
      LoadStationImages(impl_->project, st, SubJob(job, 0.0, 0.4).get());
      st.loaded = true;
    } else {
      const bool fresh = !st.loaded;
      if (!st.loaded) LoadStationData(impl_->project, st, SubJob(job, 0.0, 0.2).get());
      d.origin = StationOrigin(st);
      if (!st.images.empty()) d.maps = ColourStation(impl_->project, st, options.texture, SubJob(job, 0.2, 0.4).get());
      // Only what came from the files themselves is cached (not a cloud the caller changed).
      if (cache && fresh) {
        if (!cache->Store(StationCache::Part::kBase, d.cache_key, st, d)) d.cache_key.clear();
      } else {
        d.cache_key.clear();
      }
    }
    d.prepared = true;
  }
  const bool cached = cache && !d.cache_key.empty();
  if (features && !d.has_features && !st.images.empty()) {
    const std::string key = cached ? StationCache::FeaturesKey(d.cache_key, options.coarse.surf) : std::string();
    if (!cached || !cache->Load(StationCache::Part::kFeatures, key, st, d)) {
      d.features = ComputeStationFeatures(st, options.coarse.surf, SubJob(job, 0.4, 0.6).get());
      if (cached) cache->Store(StationCache::Part::kFeatures, key, st, d);
    }
    d.has_features = true;
  }
  if (planes && !d.has_planes) {
    const std::string key = cached ? StationCache::PlanesKey(d.cache_key, options.planes) : std::string();
    if (!cached || !cache->Load(StationCache::Part::kPlanes, key, st, d)) {
      d.planes = ExtractPlanes(st.cloud, d.origin, options.planes, SubJob(job, 0.6, 1.0).get());
      if (cached) cache->Store(StationCache::Part::kPlanes, key, st, d);
    }
    d.has_planes = true;
  }
  d.prepare_seconds += Since(t0);
  ReportProgress(job, 1.0, "ready");
}

Plane Session::SeedPlane(int index, size_t point_index, const PipelineOptions& options, bool* added, JobControl* job) {
  if (added) *added = false;
  if (index < 0 || index >= static_cast<int>(impl_->data.size()))
    throw InputError("no station with index " + std::to_string(index));
  options.Check();
  PrepareStationFor(index, options, false, true, SubJob(job, 0.0, 0.6).get());
  std::lock_guard<std::mutex> lock(*impl_->locks[index]);
  const Station& st = impl_->project.stations[index];
  StationData& d = impl_->data[index];
  int next_id = 0;
  for (const Plane& p : d.planes) next_id = std::max(next_id, p.id + 1);
  Plane grown;
  try {
    grown = GrowPlane(st.cloud, point_index, d.origin, next_id, options.planes, SubJob(job, 0.6, 0.95).get());
  } catch (const InputError& e) {
    throw InputError("station " + st.id + ": " + e.what());
  }
  // A plane the station already has: most of the grown plane's points are its inliers.
  std::vector<uint32_t> mine = grown.inliers;
  std::sort(mine.begin(), mine.end());
  const Plane* best = nullptr;
  size_t best_shared = 0;
  for (const Plane& p : d.planes) {
    size_t shared = 0;
    for (uint32_t i : p.inliers) shared += std::binary_search(mine.begin(), mine.end(), i) ? 1 : 0;
    if (shared > best_shared) {
      best_shared = shared;
      best = &p;
    }
  }
  if (best && 2 * best_shared > mine.size()) {
    ReportProgress(job, 1.0, "plane already known");
    return *best;
  }
  d.planes.push_back(grown);
  if (added) *added = true;
  ReportProgress(job, 1.0, "plane added");
  return grown;
}

PairResult Session::RegisterPair(const std::string& target, const std::string& source, const PipelineOptions& options,
                                 const PlaneChoices& choices, JobControl* job) {
  // A listed pair with a start (the project's pair entry) starts from it, as the second round's pairs do.
  const std::optional<Mat4> start = impl_->project.PairStart(target, source);
  return RegisterPairImpl(target, source, options, choices, nullptr, start ? &*start : nullptr, job);
}

PairResult Session::RegisterPairFrom(const std::string& target, const std::string& source, const ManualCoarse& manual,
                                     const PipelineOptions& options, const PlaneChoices& choices, JobControl* job) {
  return RegisterPairImpl(target, source, options, choices, &manual, nullptr, job);
}

PairResult Session::RegisterPairFromComposed(const std::string& target, const std::string& source,
                                             const Mat4& target_from_source, const PipelineOptions& options,
                                             JobControl* job) {
  return RegisterPairImpl(target, source, options, {}, nullptr, &target_from_source, job);
}

PairResult Session::RegisterPairImpl(const std::string& target, const std::string& source,
                                     const PipelineOptions& options, const PlaneChoices& choices,
                                     const ManualCoarse* manual, const Mat4* composed, JobControl* job) {
  options.Check();
  const Project& project = impl_->project;
  const int ti = project.FindStation(target), si = project.FindStation(source);
  if (ti < 0) throw InputError(project.path + ": pair names station '" + target + "', which is not in the project");
  if (si < 0) throw InputError(project.path + ": pair names station '" + source + "', which is not in the project");
  if (ti == si) throw InputError(project.path + ": pair " + target + "-" + source + " registers a station to itself");

  PairResult r;
  r.target = target;
  r.source = source;
  const auto t0 = Clock::now();
  const Station& T = project.stations[ti];
  const Station& S = project.stations[si];
  const bool from_coarse_step = !manual && !composed && options.stage != Stage::kFine;
  const bool photos_possible = !T.images.empty() && !S.images.empty();
  const bool want_photos = from_coarse_step && (options.coarse_mode == CoarseMode::kPhotos ||
                                                (options.coarse_mode == CoarseMode::kAuto && photos_possible));
  const bool want_planes = options.stage != Stage::kCoarse ||
                           (from_coarse_step && (options.coarse_mode == CoarseMode::kPlanes ||
                                                 (options.coarse_mode == CoarseMode::kAuto && !photos_possible)));
  PrepareStationFor(ti, options, want_photos, want_planes, nullptr);
  PrepareStationFor(si, options, want_photos, want_planes, nullptr);
  const StationData& dt = impl_->data[ti];
  const StationData& ds = impl_->data[si];

  const auto refuse = [&](const std::string& why) {
    r.ok = false;
    r.reason = why;
    r.target_from_source = Mat4::Identity();
    r.seconds = Since(t0);
    return r;
  };

  // Registration works between the clouds as held (file frame minus the cloud's shift); poses from
  // the project are in the file frames.
  r.target_shift = T.cloud.shift;
  r.source_shift = S.cloud.shift;
  std::optional<Mat4> T_gt;
  if (T.ground_truth_world_from_station && S.ground_truth_world_from_station)
    T_gt = HeldFromFile(InverseRigid(*T.ground_truth_world_from_station) * *S.ground_truth_world_from_station,
                        r.target_shift, r.source_shift);

  // 1. The starting estimate: the operator's, the stations' given poses (stage fine), or the coarse step.
  StartingEstimate start;
  if (manual) {
    double rmse = 0;
    start.target_from_source = ManualCoarseEstimate(*manual, options.fine, &rmse);
    start.ok = true;
    start.method = CoarseMethod::kManual;
    r.notes.push_back(manual->target_from_source
                          ? std::string("coarse estimate given by the operator")
                          : "coarse estimate from " + std::to_string(manual->point_pairs.size()) +
                                " point pairs picked by the operator (residual " + Fixed(rmse, 3) + " m)");
    r.steps.push_back({"coarse: manual", r.notes.back(), true, "the operator's estimate"});
  } else if (composed) {
    start.target_from_source = HeldFromFile(*composed, r.target_shift, r.source_shift);
    start.ok = true;
    start.method = CoarseMethod::kComposed;
    r.steps.push_back({"coarse: composed", "the poses the accepted pairs composed", true, "composed"});
  } else if (options.stage == Stage::kFine) {
    start = GivenEstimate(T, S);
    if (start.ok) start.target_from_source = HeldFromFile(start.target_from_source, r.target_shift, r.source_shift);
    r.steps.push_back(
        {"coarse: given", "the stations' world_from_station", start.ok, start.ok ? "given" : start.failure});
  } else {
    start = CoarseStep(
        T, dt, S, ds, options,
        [&] {
          PrepareStationFor(ti, options, false, true, SubJob(job, 0.3, 0.4).get());
          PrepareStationFor(si, options, false, true, SubJob(job, 0.4, 0.5).get());
        },
        job, &r);
    if (!start.tried.empty()) r.notes.push_back(start.tried);
  }
  r.coarse_method = start.method;
  if (!start.ok) return refuse(start.failure);
  if (T_gt && start.method != CoarseMethod::kGiven) r.coarse_evaluation = ComparePoses(start.target_from_source, *T_gt);

  // 2. The fine stage: the planes' step, then the pipeline's decision over it and the whole-cloud ICP.
  Mat4 result_T = start.target_from_source;
  if (options.stage != Stage::kCoarse) {
    r.fine = FineRegister(T.cloud, dt.planes, S.cloud, ds.planes, start.target_from_source, options.fine, choices,
                          SubJob(job, 0.6, 0.8).get());
    FineTools tools;
    const double target_step = AngularStep(T.cloud, dt.origin);
    bool resolution_noted = false;
    tools.icp = [&](const Mat4& from, JobControl* j) {
      const Vec3 source_origin = from.topLeftCorner<3, 3>() * ds.origin + from.topRightCorner<3, 1>();
      const double spacing = (source_origin - dt.origin).norm() * target_step;
      const IcpOptions io = IcpAtScanSpacing(options.icp, spacing);
      if (!resolution_noted && io.voxel_m != options.icp.voxel_m) {
        resolution_noted = true;
        r.notes.push_back("fine: whole-cloud ICP at the scans' resolution where they overlap (" + T.id + "'s points " +
                          Fixed(spacing, 3) + " m apart at " + Fixed((source_origin - dt.origin).norm(), 1) +
                          " m): voxel " + Fixed(io.voxel_m, 3) + " m, normals over " + Fixed(io.normal_radius_m, 3) +
                          " m, final distance " + Fixed(io.max_distance_end_m, 3) + " m");
      }
      return PointToPlaneIcp(T.cloud, S.cloud, from, io, j);
    };
    tools.fit = [&](const std::vector<Mat4>& poses) {
      return NearShares(T.cloud, options.icp.max_distance_end_m, S.cloud, poses, options.threads);
    };
    tools.fit_points = Sample(S.cloud.size(), kAcceptanceSample).size();
    tools.refine = [&](const Mat4& from, JobControl* j) {
      IcpOptions io = options.icp;
      io.voxel_m = options.icp_refine_voxel_m;
      io.normal_radius_m = options.icp_refine_normal_radius_m;
      io.max_source_points = options.icp_refine_source_points;
      // It would replace a solve that already fixes every direction, so it needs the ICP's own overlap evidence
      // (its default floor), not the pair's minimum overlap that lets an ICP fix a direction the planes left free.
      io.min_fitness = std::max(io.min_fitness, IcpOptions{}.min_fitness);
      const size_t cap = static_cast<size_t>(options.icp_refine_max_points);
      if (T.cloud.size() <= cap && S.cloud.size() <= cap) return PointToPlaneIcp(T.cloud, S.cloud, from, io, j);
      return PointToPlaneIcp(Thinned(T.cloud, cap), Thinned(S.cloud, cap), from, io, j);
    };
    r.fine_decision = DecideFine(*r.fine, start, r, options, tools, SubJob(job, 0.8, 0.95).get(), &r.icp, &r.steps);
    for (const std::string& n : r.fine->notes) r.notes.push_back("fine: " + n);
    for (const std::string& n : r.fine_decision->notes) r.notes.push_back("fine: " + n);
    if (!r.fine_decision->success) {
      return refuse("fine step failed: " + OrDefault(r.fine_decision->reason, "no consistent plane pairs") +
                    "; the coarse estimate is not taken as a result on its own (only the coarse stage returns it)");
    }
    result_T = r.fine_decision->target_from_source;
  }

  // 3. Acceptance under the result: the stations must see the same surfaces, and neither may stand where the
  // other's scanner saw through.
  ReportProgress(job, 0.95, "overlap check");
  const std::string under = std::string("under the ") + (r.fine ? "fine" : "coarse") + " result ";
  // The overlap share and the report's plane distances ask the target at the same distance under the result:
  // one pass over it answers both.
  PlaneDistanceSample distance_sample;
  if (r.fine) distance_sample = PlaneDistanceQueries(*r.fine, dt.planes, ds.planes, S.cloud, result_T);
  std::vector<uint8_t> overlap_near;
  size_t overlap_queries = 0;
  {
    std::vector<Vec3> queries;
    AppendSampleUnder(S.cloud, result_T, &queries);
    overlap_queries = queries.size();
    queries.insert(queries.end(), distance_sample.moved.begin(), distance_sample.moved.end());
    overlap_near = NearQueries(T.cloud.positions, queries, options.overlap_distance_m, options.threads);
  }
  r.overlap = ShareSet(overlap_near, 0, overlap_queries);
  {
    for (int i : {ti, si}) {
      if (!impl_->data[i].range_noise) {
        PrepareStationFor(i, options, false, true, nullptr);
        impl_->data[i].range_noise = RangeNoiseOf(project.stations[i], impl_->data[i], options);
      }
    }
    r.free_space = FreeSpaceTest(*impl_->View(ti), T.cloud, target, *impl_->View(si), S.cloud, source, result_T,
                                 PoseUncertainty(r, dt, ds, result_T, options), options.free_space);
    r.free_space_conflict = r.free_space->conflict;
  }
  const FreeSpaceResult& fs = *r.free_space;
  const double excess = fs.spread - fs.predicted;
  const bool free_ok = excess <= options.max_free_space_conflict;
  std::string changes_said;
  if (!fs.changes.empty()) {
    int pts = 0;
    for (const ChangeCluster& c : fs.changes) pts += c.points;
    changes_said = "; " + std::to_string(fs.changes.size()) + " compact object" + (fs.changes.size() == 1 ? "" : "s") +
                   " (" + std::to_string(pts) + " points) in the other's free space taken as change of the site";
  }
  r.steps.push_back(
      {"acceptance: free space",
       "range noise " + target + " " + DescribeNoise(fs.target_noise) + ", " + source + " " +
           DescribeNoise(fs.source_noise) + "; " + Fixed(100 * fs.spread, 2) + "% of " + std::to_string(fs.tested) +
           " tested points spread in the other station's free space (noise predicts " + Fixed(100 * fs.predicted, 2) +
           "%, median tolerance " + Fixed(fs.median_tolerance_m, 4) + " m)" + changes_said,
       free_ok,
       "spread beyond the noise's prediction at most " + Fixed(100 * options.max_free_space_conflict, 1) +
           "% (measured " + Fixed(100 * excess, 2) + "%)"});
  if (T_gt) r.refused_evaluation = ComparePoses(result_T, *T_gt);  // cleared below when accepted
  if (!free_ok) {
    return refuse("no overlap: " + under + Fixed(100 * fs.spread, 1) + "% of the points of " + target + " and " +
                  source + " would stand, spread over the scene, in space that the other's scanner saw through (" +
                  Fixed(100 * fs.predicted, 2) + "% expected from the range noise, at most " +
                  Fixed(100 * options.max_free_space_conflict, 1) + "% more allowed)" + changes_said +
                  ": the stations do not see the same scene, or the alignment is wrong");
  }
  const bool overlap_ok = r.overlap >= options.min_overlap;
  r.steps.push_back({"acceptance: overlap",
                     Fixed(100 * r.overlap, 1) + "% of " + source + " within " + Fixed(options.overlap_distance_m, 3) +
                         " m of " + target,
                     overlap_ok, "at least " + Fixed(100 * options.min_overlap, 1) + "% needed"});
  if (!overlap_ok) {
    return refuse("no overlap: " + under + "only " + Fixed(100 * r.overlap, 1) + "% of " + source + " lies within " +
                  Fixed(options.overlap_distance_m, 3) + " m of " + target + " (at least " +
                  Fixed(100 * options.min_overlap, 1) +
                  "% needed): the stations may not see the same part of the site");
  }

  // 4. For the report: point-to-plane distances of the used planes' source inliers in the overlap.
  if (r.fine) {
    PlaneDistances(distance_sample, overlap_near.data() + overlap_queries, start.target_from_source,
                   &r.distances_before, &r.distances_after);
  }

  r.ok = true;
  r.refused_evaluation.reset();
  r.target_from_source = result_T;
  if (T_gt) r.evaluation = ComparePoses(result_T, *T_gt);
  r.seconds = Since(t0);
  ReportProgress(job, 1.0, "done");
  return r;
}

std::vector<std::string> ExplainPair(const PairResult& p) {
  std::vector<std::string> out;
  out.push_back(p.target + " <- " + p.source + ": " + (p.ok ? "ok" : "failed: " + p.reason));
  for (const PairStep& st : p.steps)
    out.push_back("  " + st.step + ": " + st.candidate + " -> " + (st.kept ? "kept" : "dropped") + ": " + st.why);
  if (p.refused_evaluation) {
    out.push_back("  the refused pose against the ground truth: " + Fixed(p.refused_evaluation->rotation_error_deg, 3) +
                  " deg, " + Fixed(1000 * p.refused_evaluation->translation_error_m, 1) + " mm");
  }
  if (p.free_space) {
    for (size_t k = 0; k < p.free_space->changes.size(); ++k) {
      const ChangeCluster& c = p.free_space->changes[k];
      const Vec3 size = c.box_max - c.box_min;
      out.push_back("  change " + std::to_string(k + 1) + ": " + std::to_string(c.points) + " points of " + c.station +
                    " at (" + Fixed(c.centroid.x(), 2) + ", " + Fixed(c.centroid.y(), 2) + ", " +
                    Fixed(c.centroid.z(), 2) + ") in " + p.target + "'s frame, " + Fixed(size.x(), 2) + " x " +
                    Fixed(size.y(), 2) + " x " + Fixed(size.z(), 2) + " m, " + Fixed(c.depth_m, 2) +
                    " m in front of the other's surface");
    }
  }
  return out;
}

namespace {

// An order of the stations in which the pairs' stations lie close together (reverse Cuthill-McKee over the
// pairs' graph: breadth first from a station of fewest pairs, neighbours by fewest pairs, then index), so that
// running the pairs in it holds few stations at a time. Deterministic.
std::vector<int> LocalOrder(int n, const std::vector<std::pair<int, int>>& edges) {
  std::vector<std::vector<int>> adj(n);
  for (const auto& [a, b] : edges) {
    adj[a].push_back(b);
    adj[b].push_back(a);
  }
  auto fewer = [&](int a, int b) { return adj[a].size() != adj[b].size() ? adj[a].size() < adj[b].size() : a < b; };
  for (auto& v : adj) {
    std::sort(v.begin(), v.end());
    v.erase(std::unique(v.begin(), v.end()), v.end());
    std::sort(v.begin(), v.end(), fewer);
  }
  std::vector<int> by_degree(n);
  for (int i = 0; i < n; ++i) by_degree[i] = i;
  std::sort(by_degree.begin(), by_degree.end(), fewer);
  std::vector<int> order;
  std::vector<bool> seen(n, false);
  for (int start : by_degree) {
    if (seen[start]) continue;
    const size_t first = order.size();
    seen[start] = true;
    order.push_back(start);
    for (size_t q = first; q < order.size(); ++q)
      for (int j : adj[order[q]])
        if (!seen[j]) {
          seen[j] = true;
          order.push_back(j);
        }
  }
  std::reverse(order.begin(), order.end());
  std::vector<int> position(n);
  for (int k = 0; k < n; ++k) position[order[k]] = k;
  return position;
}

}  // namespace

void Session::ReusePairResults(bool on) { impl_->reuse_pairs = on; }
void Session::ReleaseStations(bool on) { impl_->release_stations = on; }

bool Session::ReleaseStation(int index) {
  if (index < 0 || index >= static_cast<int>(impl_->data.size()))
    throw InputError("no station with index " + std::to_string(index));
  std::lock_guard<std::mutex> lock(*impl_->locks[index]);
  StationData& d = impl_->data[index];
  if (!impl_->cache || !d.prepared || d.cache_key.empty()) return false;
  Station& st = impl_->project.stations[index];
  st.cloud = Cloud{};
  st.grid = ScanGrid{};
  for (StationImage& im : st.images) im.image.release();
  st.loaded = false;
  d = StationData{};
  std::lock_guard<std::mutex> grids(impl_->grid_lock);
  impl_->views.erase(index);
  return true;
}

std::vector<PairResult> Session::RegisterPlanPairs(const JobPlan& plan, const PipelineOptions& options,
                                                   JobControl* job) {
  options.Check();
  Project& project = impl_->project;
  const int threads = ResolveThreads(options.threads);
  StationCache* cache = impl_->cache.get();
  const bool release = cache && impl_->release_stations;
  const bool reuse = cache && impl_->reuse_pairs;
  const int m = static_cast<int>(plan.pairs.size());
  std::vector<PairResult> results(m);
  std::vector<int> todo;
  std::vector<std::string> digests, files(m);
  if (reuse) digests = PlanInputsDigests(project, plan, options);
  for (int k = 0; k < m; ++k) {
    if (reuse) {
      files[k] = PairFilePath(cache->dir(), plan.pairs[k].target, plan.pairs[k].source);
      std::error_code ec;
      if (std::filesystem::exists(files[k], ec)) {
        try {
          std::string digest;
          PairResult r = ReadPairFile(files[k], plan.pairs[k].target, plan.pairs[k].source, &digest);
          if (digest == digests[k]) {
            results[k] = std::move(r);
            ++cache->stats().pairs_reused;
            continue;
          }
        } catch (const InputError&) {
          // An unreadable pair file is registered again and rewritten.
        }
      }
    }
    todo.push_back(k);
  }
  const int n = static_cast<int>(project.stations.size());
  std::vector<int> uses(n, 0);
  std::vector<std::pair<int, int>> edges;
  for (int k : todo) {
    const int t = project.FindStation(plan.pairs[k].target), s = project.FindStation(plan.pairs[k].source);
    if (t < 0 || s < 0)
      throw InputError(project.path + ": pair " + plan.pairs[k].target + "-" + plan.pairs[k].source +
                       " names a station that is not in the project");
    edges.push_back({t, s});
    ++uses[t];
    ++uses[s];
  }
  if (!release) {
    // Every station the pairs need, prepared side by side first.
    std::vector<int> involved;
    for (int i = 0; i < n; ++i)
      if (uses[i] > 0) involved.push_back(i);
    const PipelineOptions o = InnerThreadOptions(options, static_cast<int>(involved.size()));
    ProgressHub hub(job, static_cast<int>(involved.size()), 0.0, 1.0 / 3);
    ParallelTasks(static_cast<int>(involved.size()), threads, [&](int k) {
      const int i = involved[k];
      const std::string label = "station " + project.stations[i].id;
      auto child = hub.Child(k, label);
      PrepareForProject(*this, i, o, child.get());
      hub.Done(k, label);
    });
  } else {
    // The pairs in an order that keeps their stations close together; a station is prepared (from the
    // cache) by its first pair and released after its last one.
    const std::vector<int> position = LocalOrder(n, edges);
    std::vector<std::pair<std::pair<int, int>, int>> keyed;
    for (size_t e = 0; e < todo.size(); ++e) {
      const int a = position[edges[e].first], b = position[edges[e].second];
      keyed.push_back({{std::max(a, b), std::min(a, b)}, todo[e]});
    }
    std::sort(keyed.begin(), keyed.end());
    for (size_t e = 0; e < keyed.size(); ++e) todo[e] = keyed[e].second;
  }
  {
    const PipelineOptions o = InnerThreadOptions(options, static_cast<int>(todo.size()));
    ProgressHub hub(job, static_cast<int>(todo.size()), release ? 0.0 : 1.0 / 3, 1.0);
    std::mutex uses_lock;
    ParallelTasks(static_cast<int>(todo.size()), threads, [&](int e) {
      const int k = todo[e];
      const PairCandidate& c = plan.pairs[k];
      const std::string label = "pair " + c.target + "-" + c.source;
      auto child = hub.Child(e, label);
      results[k] = c.start ? RegisterPairFromComposed(c.target, c.source, *c.start, o, child.get())
                           : RegisterPair(c.target, c.source, o, {}, child.get());
      if (reuse) {
        try {
          WritePairFile(files[k], results[k], digests[k]);
        } catch (const InputError&) {
          // A cache folder that cannot be written costs the reuse, never the run.
        }
      }
      if (cache) ++cache->stats().pairs_registered;
      if (release) {
        for (const std::string& id : {c.target, c.source}) {
          const int i = project.FindStation(id);
          bool last = false;
          {
            std::lock_guard<std::mutex> lock(uses_lock);
            last = --uses[i] == 0;
          }
          if (last) ReleaseStation(i);
        }
      }
      hub.Done(e, label + (results[k].ok ? " ok" : " failed"));
    });
  }
  return results;
}

ProjectResult Session::RegisterProject(const PipelineOptions& options, JobControl* job) {
  options.Check();
  // Listed pairs as they are; automatic pairs from every station's summary (stations side by side; with a
  // cache each is released once summarised), then the second round from the poses the first one composed, the
  // third between the groups the links leave apart and, when that joined some, the composed poses again.
  const JobPlan plan = PlanProject(*this, options, SubJob(job, 0.0, 0.4).get());
  std::vector<PairResult> results = RegisterPlanPairs(plan, options, SubJob(job, 0.4, 0.9).get());
  ProjectResult result = AssembleRounds(
      impl_->project, options, plan, std::move(results),
      [&](const JobPlan& round) {
        const int r = round.pairs.empty() ? 2 : round.pairs.front().round;
        ReportProgress(job, 0.9,
                       std::to_string(round.pairs.size()) + " candidate pairs " +
                           (r == 3 ? "between groups of linked stations" : "from the composed poses"));
        return RegisterPlanPairs(round, options, SubJob(job, 0.9, 1.0).get());
      },
      [&]() { return PlanCues(*this, options); });
  ReportProgress(job, 1.0, "registration done");
  return result;
}

}  // namespace stationreg
