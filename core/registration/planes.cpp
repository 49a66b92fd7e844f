// RANSAC plane segmentation of a station cloud.
//
// The cloud is subsampled to voxel_m (one centroid per occupied voxel), normals come from PCA over
// a block neighbourhood of about normal_radius_m (moments summed on a hash grid), then planes are found one after the
// other: each round draws hypotheses (a planar seed point and its normal) with a fixed seed, scores
// them on a sample of the points still unassigned (distance within distance_threshold_m and normal
// within normal_angle_deg), takes all inliers of the best, refits, and splits them into connected
// patches (cells of connectivity_m, 26-connected). Each patch large enough becomes a Plane, refit by
// least squares on its own inliers. The assigned points leave the pool and the next round starts;
// rounds go on until no plane is left, and the max_planes patches with most inliers are kept.
//
// Orientation and labels: a plane's normal points towards the scanner origin. "horizontal" means the
// normal is within 10 degrees of the station's z axis (up or down); "vertical" means the normal is
// within 10 degrees of the station's xy plane (a wall). Planes are sorted by inlier count (most
// first), ties by centroid, and numbered 0, 1, ... in that order.
//
// Planes grown from a seed point (GrowPlane) use the same working cloud and normals: the seed's voxel
// (or, when its neighbourhood is not flat or its plane misses the seed, the flattest voxel within the
// normal radius whose plane passes through the seed) gives a first plane, fitted to the inliers of
// its neighbourhood; then, until the patch stops changing (at most 8 rounds), the inliers of the
// current plane over the whole cloud are split into connected patches and the seed's patch is refit.
// The result is built and given full-cloud inliers exactly as an extracted plane.
#include "core/registration/planes.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <random>
#include <sstream>

#include "core/common/error.h"
#include "core/registration/plane_util.h"

namespace stationreg {

using planes_detail::CellIndex;
using planes_detail::CellMap;
using planes_detail::PackCell;
using planes_detail::ParallelFor;
using planes_detail::PointGrid;

namespace {

constexpr double kDeg = M_PI / 180.0;
constexpr double kLabelAngleDeg = 10.0;

void Require(bool ok, const std::string& what) {
  if (!ok) throw InputError("plane options: " + what);
}

struct Working {
  std::vector<Eigen::Vector3f> pts;      // voxel centroids
  std::vector<Eigen::Vector3f> normals;  // unoriented unit normals (zero where undefined)
  std::vector<float> curvature;          // lambda0 / sum(lambda), 1 where undefined
  std::vector<uint32_t> voxel_of_point;  // full-cloud point -> voxel
};

constexpr uint32_t kNoVoxel = ~0u;
// Neighbourhoods flatter than this (lambda0 / sum) can seed a plane.
constexpr float kPlanarCurvature = 0.05f;

// Voxel centroids; voxels are numbered in key order (x, then y, then z). Non-finite points get no
// voxel.
Working Subsample(const Cloud& cloud, double voxel, int threads) {
  Working w;
  const size_t n = cloud.size();
  std::vector<Eigen::Vector3f> finite;
  bool all_finite = true;
  for (const auto& p : cloud.positions)
    if (!p.allFinite()) {
      all_finite = false;
      break;
    }
  if (!all_finite)
    for (const auto& p : cloud.positions)
      if (p.allFinite()) finite.push_back(p);
  planes_detail::CellKeyer K;
  K.Init(all_finite ? cloud.positions : finite, voxel);
  std::vector<std::pair<uint64_t, uint32_t>> kv(n);
  std::vector<uint8_t> ok(n, 1);
  ParallelFor(n, threads, [&](size_t b, size_t e, int) {
    for (size_t i = b; i < e; ++i) {
      const Eigen::Vector3f& p = cloud.positions[i];
      if (!all_finite && !p.allFinite()) {
        ok[i] = 0;
        kv[i] = {~0ull, static_cast<uint32_t>(i)};
        continue;
      }
      const CellIndex c = K.Cell(p);
      kv[i] = {K.Key(c.x, c.y, c.z), static_cast<uint32_t>(i)};
    }
  });
  planes_detail::RadixSortPairs(&kv);
  w.voxel_of_point.assign(n, kNoVoxel);
  std::vector<size_t> starts;
  for (size_t r = 0; r < n; ++r)
    if ((r == 0 || kv[r].first != kv[r - 1].first) && ok[kv[r].second]) starts.push_back(r);
  size_t finite_end = n;
  while (finite_end > 0 && !ok[kv[finite_end - 1].second]) --finite_end;
  starts.push_back(finite_end);
  const size_t nv = starts.size() - 1;
  w.pts.resize(nv);
  ParallelFor(nv, threads, [&](size_t b, size_t e, int) {
    for (size_t v = b; v < e; ++v) {
      Eigen::Vector3d sum = Eigen::Vector3d::Zero();
      for (size_t q = starts[v]; q < starts[v + 1]; ++q) {
        sum += cloud.positions[kv[q].second].cast<double>();
        w.voxel_of_point[kv[q].second] = static_cast<uint32_t>(v);
      }
      w.pts[v] = (sum / static_cast<double>(starts[v + 1] - starts[v])).cast<float>();
    }
  });
  return w;
}

// Normals from PCA over a block neighbourhood: points are bucketed into cells of half the normal
// radius, each cell keeps its first and second moments, and every occupied cell gets the normal of
// the 3 x 3 x 3 block of cells around it (a cube of 1.5 normal radii a side), shared by its points.
// Cells are visited in key order with one forward-moving cursor per neighbouring column, so the
// search streams through memory.
void EstimateNormals(Working* w, double radius, int threads) {
  const size_t n = w->pts.size();
  w->normals.assign(n, Eigen::Vector3f::Zero());
  w->curvature.assign(n, 1.0f);
  if (n == 0) return;
  const double cell = radius / 2;
  planes_detail::CellKeyer K;
  K.Init(w->pts, cell);
  std::vector<std::pair<uint64_t, uint32_t>> kv(n);
  for (size_t i = 0; i < n; ++i) {
    const CellIndex c = K.Cell(w->pts[i]);
    kv[i] = {K.Key(c.x, c.y, c.z), static_cast<uint32_t>(i)};
  }
  planes_detail::RadixSortPairs(&kv);
  struct Moments {
    double v[10] = {0, 0, 0, 0, 0, 0, 0, 0, 0, 0};  // x y z xx xy xz yy yz zz count
  };
  std::vector<uint64_t> keys;
  std::vector<size_t> starts;
  for (size_t r = 0; r < n; ++r)
    if (r == 0 || kv[r].first != kv[r - 1].first) {
      keys.push_back(kv[r].first);
      starts.push_back(r);
    }
  starts.push_back(n);
  std::vector<CellIndex> cells(keys.size());
  std::vector<Moments> mom(keys.size());
  std::vector<uint32_t> cell_of(n);
  // Raw moments about one reference point (double sums keep the covariance exact enough).
  const Eigen::Vector3d ref = w->pts[0].cast<double>();
  ParallelFor(keys.size(), threads, [&](size_t b, size_t e, int) {
    for (size_t k = b; k < e; ++k) {
      cells[k] = K.Cell(w->pts[kv[starts[k]].second]);
      double* m = mom[k].v;
      for (size_t r = starts[k]; r < starts[k + 1]; ++r) {
        cell_of[kv[r].second] = static_cast<uint32_t>(k);
        const Eigen::Vector3d d = w->pts[kv[r].second].cast<double>() - ref;
        m[0] += d.x();
        m[1] += d.y();
        m[2] += d.z();
        m[3] += d.x() * d.x();
        m[4] += d.x() * d.y();
        m[5] += d.x() * d.z();
        m[6] += d.y() * d.y();
        m[7] += d.y() * d.z();
        m[8] += d.z() * d.z();
        m[9] += 1;
      }
    }
  });
  const size_t nc = keys.size();
  std::vector<Eigen::Vector3f> cell_normal(nc, Eigen::Vector3f::Zero());
  std::vector<float> cell_curv(nc, 1.0f);
  ParallelFor(nc, threads, [&](size_t b, size_t e, int) {
    size_t cursor[9];
    for (int j = 0; j < 9; ++j) {
      const CellIndex& c = cells[b];
      const uint64_t lo = K.Key(c.x + (j % 3) - 1, c.y + (j / 3) - 1, c.z - 1);
      cursor[j] = std::lower_bound(keys.begin(), keys.end(), lo) - keys.begin();
    }
    for (size_t k = b; k < e; ++k) {
      const CellIndex& c = cells[k];
      double a[10] = {0, 0, 0, 0, 0, 0, 0, 0, 0, 0};
      for (int j = 0; j < 9; ++j) {
        const uint64_t lo = K.Key(c.x + (j % 3) - 1, c.y + (j / 3) - 1, c.z - 1);
        size_t& q = cursor[j];
        while (q < nc && keys[q] < lo) ++q;
        for (size_t t = q; t < nc && keys[t] <= lo + 2; ++t) {
          const double* m = mom[t].v;
          for (int u = 0; u < 10; ++u) a[u] += m[u];
        }
      }
      const double cnt = a[9];
      if (cnt < 4) continue;
      const Eigen::Vector3d mean(a[0] / cnt, a[1] / cnt, a[2] / cnt);
      Eigen::Matrix3d cov;
      cov << a[3] / cnt, a[4] / cnt, a[5] / cnt, a[4] / cnt, a[6] / cnt, a[7] / cnt, a[5] / cnt, a[7] / cnt, a[8] / cnt;
      cov -= mean * mean.transpose();
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es;
      es.computeDirect(cov);
      const Eigen::Vector3d ev = es.eigenvalues();
      const double tot = ev.sum();
      if (!(tot > 0)) continue;
      const Eigen::Vector3d nrm = es.eigenvectors().col(0);
      if (!nrm.allFinite()) continue;
      cell_normal[k] = nrm.normalized().cast<float>();
      cell_curv[k] = static_cast<float>(std::max(0.0, ev(0)) / tot);
    }
  });
  for (size_t i = 0; i < n; ++i) {
    w->normals[i] = cell_normal[cell_of[i]];
    w->curvature[i] = cell_curv[cell_of[i]];
  }
}

struct Patch {
  std::vector<uint32_t> voxels;
};

// Splits the voxels into 26-connected groups of cells of size `cell`, in a deterministic order
// (by the first voxel of each group in the input order).
std::vector<Patch> ConnectedPatches(const std::vector<uint32_t>& voxels, const std::vector<Eigen::Vector3f>& pts,
                                    double cell) {
  std::vector<Patch> out;
  if (voxels.empty()) return out;
  const double inv = 1.0 / cell;
  CellMap map;
  map.Reserve(voxels.size());
  std::vector<CellIndex> cells;
  std::vector<uint32_t> cell_of(voxels.size());
  for (size_t k = 0; k < voxels.size(); ++k) {
    const Eigen::Vector3f& p = pts[voxels[k]];
    const CellIndex c{static_cast<int64_t>(std::floor(p.x() * inv)), static_cast<int64_t>(std::floor(p.y() * inv)),
                      static_cast<int64_t>(std::floor(p.z() * inv))};
    bool ins = false;
    const uint32_t id = map.Insert(PackCell(c.x, c.y, c.z), static_cast<uint32_t>(cells.size()), &ins);
    if (ins) cells.push_back(c);
    cell_of[k] = id;
  }
  std::vector<int> comp(cells.size(), -1);
  int ncomp = 0;
  std::vector<uint32_t> stack;
  for (size_t k = 0; k < voxels.size(); ++k) {
    const uint32_t start = cell_of[k];
    if (comp[start] >= 0) continue;
    comp[start] = ncomp;
    stack.assign(1, start);
    while (!stack.empty()) {
      const uint32_t c = stack.back();
      stack.pop_back();
      const CellIndex ci = cells[c];
      for (int64_t dz = -1; dz <= 1; ++dz)
        for (int64_t dy = -1; dy <= 1; ++dy)
          for (int64_t dx = -1; dx <= 1; ++dx) {
            const uint32_t* nb = map.Find(PackCell(ci.x + dx, ci.y + dy, ci.z + dz));
            if (nb && comp[*nb] < 0) {
              comp[*nb] = ncomp;
              stack.push_back(*nb);
            }
          }
    }
    ++ncomp;
  }
  out.resize(ncomp);
  for (size_t k = 0; k < voxels.size(); ++k) out[comp[cell_of[k]]].voxels.push_back(voxels[k]);
  return out;
}

bool FitVoxels(const std::vector<uint32_t>& vox, const std::vector<Eigen::Vector3f>& pts,
               planes_detail::PlaneFit* fit) {
  return planes_detail::FitPlane(vox.size(), [&](size_t i) { return pts[vox[i]].cast<double>(); }, fit);
}

// A found patch as a Plane: the fit oriented towards the origin, the patch's voxel count, rms,
// area (occupied cells of `area_cell` on the plane), convex outline and labels. Inliers and colour
// come from AssignFullCloudInliers.
Plane BuildPlane(const planes_detail::PlaneFit& fit, const std::vector<uint32_t>& voxels,
                 const std::vector<Eigen::Vector3f>& pts, const Eigen::Vector3d& origin, double area_cell, int id) {
  const double cos_label = std::cos(kLabelAngleDeg * kDeg), sin_label = std::sin(kLabelAngleDeg * kDeg);
  Plane pl;
  pl.id = id;
  Eigen::Vector3d n = fit.normal;
  if (n.dot(origin - fit.centroid) < 0) n = -n;
  pl.normal = n;
  pl.centroid = fit.centroid;
  pl.offset = -n.dot(fit.centroid);
  pl.inlier_count = voxels.size();
  double ss = 0;
  Eigen::Vector3d e1, e2;
  planes_detail::PlaneBasis(n, &e1, &e2);
  std::vector<Eigen::Vector2d> uv;
  uv.reserve(voxels.size());
  CellMap cells;
  cells.Reserve(voxels.size());
  const double inv = 1.0 / area_cell;
  for (uint32_t v : voxels) {
    const Eigen::Vector3d p = pts[v].cast<double>();
    const double dist = pl.SignedDistance(p);
    ss += dist * dist;
    const Eigen::Vector3d q = p - pl.centroid;
    uv.emplace_back(q.dot(e1), q.dot(e2));
    cells.Insert(PackCell(static_cast<int64_t>(std::floor(uv.back().x() * inv)),
                          static_cast<int64_t>(std::floor(uv.back().y() * inv)), 0),
                 0);
  }
  pl.rms_m = std::sqrt(ss / voxels.size());
  pl.area_m2 = cells.size() * area_cell * area_cell;
  for (const Eigen::Vector2d& h : planes_detail::ConvexHull2D(std::move(uv)))
    pl.outline.push_back(pl.centroid + h.x() * e1 + h.y() * e2);
  const double az = std::abs(n.z());
  pl.horizontal = az >= cos_label;
  pl.vertical = az <= sin_label;
  return pl;
}

// Full-cloud inliers: points whose voxel is labelled with a plane (an index into *planes, -1 for
// none) and that lie within `thr` of it, in increasing point order; the planes' mean colours.
void AssignFullCloudInliers(const Cloud& cloud, const Working& w, const std::vector<int>& label, double thr,
                            int threads, std::vector<Plane>* planes_out) {
  std::vector<Plane>& planes = *planes_out;
  const size_t n = cloud.size();
  const int chunks = std::max(1, threads);
  std::vector<std::vector<std::pair<uint32_t, uint32_t>>> part(chunks);
  ParallelFor(n, chunks, [&](size_t b, size_t e, int t) {
    auto& out = part[t];
    for (size_t i = b; i < e; ++i) {
      const uint32_t v = w.voxel_of_point[i];
      if (v == kNoVoxel) continue;
      const int l = label[v];
      if (l < 0) continue;
      if (std::abs(planes[l].SignedDistance(cloud.positions[i].cast<double>())) <= thr)
        out.emplace_back(static_cast<uint32_t>(l), static_cast<uint32_t>(i));
    }
  });
  std::vector<size_t> counts(planes.size(), 0);
  for (const auto& p : part)
    for (const auto& li : p) ++counts[li.first];
  for (size_t k = 0; k < planes.size(); ++k) planes[k].inliers.reserve(counts[k]);
  std::vector<Eigen::Vector3d> csum(planes.size(), Eigen::Vector3d::Zero());
  for (const auto& p : part)
    for (const auto& li : p) {
      planes[li.first].inliers.push_back(li.second);
      if (cloud.HasColors()) {
        const Rgb& c = cloud.colors[li.second];
        csum[li.first] += Eigen::Vector3d(c[0], c[1], c[2]);
      }
    }
  if (cloud.HasColors())
    for (size_t k = 0; k < planes.size(); ++k)
      if (!planes[k].inliers.empty()) planes[k].mean_color = (csum[k] / planes[k].inliers.size()).cast<float>();
}

}  // namespace

void PlaneOptions::Check() const {
  Require(std::isfinite(voxel_m) && voxel_m > 0, "voxel_m must be > 0");
  Require(std::isfinite(distance_threshold_m) && distance_threshold_m > 0, "distance_threshold_m must be > 0");
  Require(std::isfinite(normal_angle_deg) && normal_angle_deg > 0 && normal_angle_deg <= 90,
          "normal_angle_deg must be in (0, 90]");
  Require(std::isfinite(normal_radius_m) && normal_radius_m > 0, "normal_radius_m must be > 0");
  Require(std::isfinite(min_area_m2) && min_area_m2 >= 0, "min_area_m2 must be >= 0");
  Require(min_points >= 3, "min_points must be >= 3");
  Require(std::isfinite(connectivity_m) && connectivity_m > 0, "connectivity_m must be > 0");
  Require(max_planes >= 1, "max_planes must be >= 1");
  Require(max_iterations >= 1, "max_iterations must be >= 1");
  Require(threads >= 0, "threads must be >= 0 (0 = all cores)");
}

std::vector<Plane> ExtractPlanes(const Cloud& cloud, const Eigen::Vector3d& origin, const PlaneOptions& options,
                                 JobControl* job) {
  options.Check();
  if (!origin.allFinite()) throw InputError("plane extraction: scanner origin is not finite");
  std::vector<Plane> planes;
  if (cloud.empty()) return planes;
  const int threads = planes_detail::ResolveThreads(options.threads);
  ReportProgress(job, 0.0, "planes: subsampling");
  Working w = Subsample(cloud, options.voxel_m, threads);
  CheckCancel(job);
  ReportProgress(job, 0.1, "planes: normals");
  EstimateNormals(&w, std::max(options.normal_radius_m, options.voxel_m), threads);
  CheckCancel(job);

  const size_t nv = w.pts.size();
  const double thr = options.distance_threshold_m;
  const double area_cell = 2.0 * options.voxel_m;
  const float cos_agree = static_cast<float>(std::cos(options.normal_angle_deg * kDeg));
  // Points without a normal can still be inliers by distance, but never seed a hypothesis.
  std::vector<uint8_t> alive(nv, 1);
  std::vector<int> label(nv, -1);
  std::vector<uint32_t> pool;
  pool.reserve(nv);
  for (uint32_t i = 0; i < nv; ++i) pool.push_back(i);
  std::mt19937 rng(options.seed);

  struct Found {
    planes_detail::PlaneFit fit;
    std::vector<uint32_t> voxels;
  };
  std::vector<Found> found;
  const int max_rounds = options.max_planes * 4 + 20;
  const size_t kSample = 4000;
  const double kConfidence = 0.999;
  int rounds_without_plane = 0;

  auto is_inlier = [&](uint32_t j, const Eigen::Vector3f& n, float d) {
    const float dist = std::abs(n.dot(w.pts[j]) + d);
    if (dist > thr) return false;
    const Eigen::Vector3f& nj = w.normals[j];
    if (nj.squaredNorm() == 0) return true;
    return std::abs(nj.dot(n)) >= cos_agree;
  };

  // Patches are collected beyond max_planes (a sparse far ground breaks into many small islands
  // that must not crowd out the walls); the largest max_planes are kept.
  const size_t max_found = static_cast<size_t>(options.max_planes) * 4;
  std::vector<uint32_t> seeds, sample, inl;
  seeds.reserve(nv);
  std::vector<std::vector<uint32_t>> parts(threads);
  for (int round = 0; round < max_rounds && found.size() < max_found; ++round) {
    CheckCancel(job);
    ReportProgress(job, 0.2 + 0.75 * round / max_rounds, "planes: RANSAC");
    // Compact the pool.
    pool.erase(std::remove_if(pool.begin(), pool.end(), [&](uint32_t i) { return !alive[i]; }), pool.end());
    if (pool.size() < static_cast<size_t>(options.min_points)) break;
    // Seeds: planar points of the pool.
    seeds.clear();
    for (uint32_t i : pool)
      if (w.curvature[i] < kPlanarCurvature) seeds.push_back(i);
    if (seeds.size() < 3) break;
    // Score sample drawn from the pool.
    sample.clear();
    if (pool.size() <= kSample) {
      sample = pool;
    } else {
      sample.reserve(kSample);
      std::uniform_int_distribution<size_t> pick(0, pool.size() - 1);
      for (size_t k = 0; k < kSample; ++k) sample.push_back(pool[pick(rng)]);
    }
    const double scale = static_cast<double>(pool.size()) / sample.size();
    std::uniform_int_distribution<size_t> pick_seed(0, seeds.size() - 1);
    int best_score = -1;
    Eigen::Vector3f best_n = Eigen::Vector3f::UnitZ();
    float best_d = 0;
    int needed = options.max_iterations;
    for (int it = 0; it < needed && it < options.max_iterations; ++it) {
      const uint32_t s = seeds[pick_seed(rng)];
      const Eigen::Vector3f n = w.normals[s];
      const float d = -n.dot(w.pts[s]);
      int score = 0;
      for (uint32_t j : sample) score += is_inlier(j, n, d) ? 1 : 0;
      if (score > best_score) {
        best_score = score;
        best_n = n;
        best_d = d;
        // Adaptive number of hypotheses: a single seed on the plane is a success.
        const double eps = std::max(1e-6, static_cast<double>(score) / sample.size());
        const double seed_eps = std::min(1.0, eps * static_cast<double>(pool.size()) / seeds.size());
        const double denom = std::log(std::max(1e-12, 1.0 - seed_eps));
        const double need = denom < 0 ? std::log(1.0 - kConfidence) / denom : 1.0;
        needed = std::max(30, static_cast<int>(std::ceil(need)));
      }
    }
    if (best_score * scale < options.min_points) break;
    // All inliers of the best hypothesis; refit on them and collect again.
    for (int pass = 0; pass < 2; ++pass) {
      ParallelFor(pool.size(), threads, [&](size_t b, size_t e, int t) {
        parts[t].clear();
        for (size_t q = b; q < e; ++q)
          if (is_inlier(pool[q], best_n, best_d)) parts[t].push_back(pool[q]);
      });
      inl.clear();
      for (auto& part : parts) {
        inl.insert(inl.end(), part.begin(), part.end());
        part.clear();
      }
      planes_detail::PlaneFit fit;
      if (pass == 0 && FitVoxels(inl, w.pts, &fit)) {
        best_n = fit.normal.cast<float>();
        best_d = static_cast<float>(-fit.normal.dot(fit.centroid));
      }
    }
    if (inl.size() < static_cast<size_t>(options.min_points)) {
      // The sample over-estimated the plane; remove its points so the round cannot repeat.
      for (uint32_t j : inl) alive[j] = 0;
      if (inl.empty()) break;
      if (++rounds_without_plane > 10) break;
      continue;
    }
    for (uint32_t j : inl) alive[j] = 0;
    bool any = false;
    for (Patch& patch : ConnectedPatches(inl, w.pts, options.connectivity_m)) {
      if (patch.voxels.size() < static_cast<size_t>(options.min_points)) continue;
      Found f;
      if (!FitVoxels(patch.voxels, w.pts, &f.fit)) continue;
      // Area: occupied cells of twice the voxel size on the plane (voxel centroids are irregular
      // at the voxel scale, so voxel-size cells would leave holes).
      Eigen::Vector3d e1, e2;
      planes_detail::PlaneBasis(f.fit.normal, &e1, &e2);
      CellMap cells;
      cells.Reserve(patch.voxels.size());
      const double inv = 1.0 / area_cell;
      for (uint32_t v : patch.voxels) {
        const Eigen::Vector3d q = w.pts[v].cast<double>() - f.fit.centroid;
        cells.Insert(PackCell(static_cast<int64_t>(std::floor(q.dot(e1) * inv)),
                              static_cast<int64_t>(std::floor(q.dot(e2) * inv)), 0),
                     0);
      }
      const double area = cells.size() * area_cell * area_cell;
      if (area < options.min_area_m2) continue;
      f.voxels = std::move(patch.voxels);
      found.push_back(std::move(f));
      any = true;
      if (found.size() >= max_found) break;
    }
    rounds_without_plane = any ? 0 : rounds_without_plane + 1;
    if (rounds_without_plane > 10) break;
  }
  CheckCancel(job);
  ReportProgress(job, 0.95, "planes: outlines");

  // Order: most inliers first, ties by centroid.
  std::vector<size_t> order(found.size());
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](size_t a, size_t b) {
    if (found[a].voxels.size() != found[b].voxels.size()) return found[a].voxels.size() > found[b].voxels.size();
    const Eigen::Vector3d& ca = found[a].fit.centroid;
    const Eigen::Vector3d& cb = found[b].fit.centroid;
    if (ca.x() != cb.x()) return ca.x() < cb.x();
    if (ca.y() != cb.y()) return ca.y() < cb.y();
    return ca.z() < cb.z();
  });
  if (order.size() > static_cast<size_t>(options.max_planes)) order.resize(options.max_planes);
  planes.resize(order.size());
  for (size_t k = 0; k < order.size(); ++k) {
    const Found& f = found[order[k]];
    planes[k] = BuildPlane(f.fit, f.voxels, w.pts, origin, area_cell, static_cast<int>(k));
    for (uint32_t v : f.voxels) label[v] = static_cast<int>(k);
  }
  AssignFullCloudInliers(cloud, w, label, thr, threads, &planes);
  ReportProgress(job, 1.0, "planes: done");
  return planes;
}

namespace {

std::string PointName(size_t index, const Eigen::Vector3f& p) {
  std::ostringstream os;
  os.setf(std::ios::fixed);
  os.precision(3);
  os << "point " << index << " (" << p.x() << ", " << p.y() << ", " << p.z() << ")";
  return os.str();
}

}  // namespace

Plane GrowPlane(const Cloud& cloud, size_t seed_index, const Eigen::Vector3d& origin, int id,
                const PlaneOptions& options, JobControl* job) {
  options.Check();
  if (!origin.allFinite()) throw InputError("plane from a seed point: scanner origin is not finite");
  if (seed_index >= cloud.size())
    throw InputError("point " + std::to_string(seed_index) + " is out of range: the cloud has " +
                     std::to_string(cloud.size()) + " points");
  const Eigen::Vector3f seed = cloud.positions[seed_index];
  const std::string name = PointName(seed_index, seed);
  if (!seed.allFinite()) throw InputError(name + " is not a finite point: no plane can grow from it");
  const int threads = planes_detail::ResolveThreads(options.threads);
  ReportProgress(job, 0.0, "plane from seed: subsampling");
  Working w = Subsample(cloud, options.voxel_m, threads);
  CheckCancel(job);
  ReportProgress(job, 0.2, "plane from seed: normals");
  const double radius = std::max(options.normal_radius_m, options.voxel_m);
  EstimateNormals(&w, radius, threads);
  CheckCancel(job);

  const size_t nv = w.pts.size();
  const double thr = options.distance_threshold_m;
  const float cos_agree = static_cast<float>(std::cos(options.normal_angle_deg * kDeg));
  auto is_inlier = [&](uint32_t j, const Eigen::Vector3f& n, float d) {
    const float dist = std::abs(n.dot(w.pts[j]) + d);
    if (dist > thr) return false;
    const Eigen::Vector3f& nj = w.normals[j];
    if (nj.squaredNorm() == 0) return true;
    return std::abs(nj.dot(n)) >= cos_agree;
  };
  // A voxel can start the plane when its neighbourhood is flat (as a RANSAC seed of ExtractPlanes)
  // and the plane of that neighbourhood passes through the operator's point (so a point near an
  // edge starts on its own side).
  auto can_start = [&](uint32_t v) {
    const Eigen::Vector3f& nv_ = w.normals[v];
    return nv_.squaredNorm() > 0 && w.curvature[v] < kPlanarCurvature &&
           std::abs(nv_.dot(seed - w.pts[v])) <= thr;
  };
  const uint32_t seed_voxel = w.voxel_of_point[seed_index];
  uint32_t start = seed_voxel;
  if (!can_start(start)) {
    start = kNoVoxel;
    const double r2 = radius * radius;
    for (uint32_t v = 0; v < nv; ++v) {
      if ((w.pts[v] - seed).cast<double>().squaredNorm() > r2 || !can_start(v)) continue;
      if (start == kNoVoxel || w.curvature[v] < w.curvature[start]) start = v;
    }
    if (start == kNoVoxel) throw InputError(name + " lies on no plane: its neighbourhood is not flat");
  }

  // First plane: the start voxel's neighbourhood, restricted to the inliers of its own normal.
  Eigen::Vector3f n = w.normals[start];
  float d = -n.dot(w.pts[start]);
  planes_detail::PlaneFit fit;
  {
    std::vector<uint32_t> near;
    const double r2 = radius * radius;
    for (uint32_t v = 0; v < nv; ++v)
      if ((w.pts[v] - w.pts[start]).cast<double>().squaredNorm() <= r2 && is_inlier(v, n, d)) near.push_back(v);
    if (FitVoxels(near, w.pts, &fit)) {
      n = fit.normal.cast<float>();
      d = static_cast<float>(-fit.normal.dot(fit.centroid));
    }
  }

  // Grow: the inliers of the current plane, split into connected patches; the patch of the seed
  // (or of the start voxel, or the nearest one) is refit, until its voxels stop changing.
  constexpr int kMaxRounds = 8;
  std::vector<uint32_t> current, inl;
  std::vector<std::vector<uint32_t>> parts(threads);
  bool have_fit = false;
  for (int round = 0; round < kMaxRounds; ++round) {
    CheckCancel(job);
    ReportProgress(job, 0.4 + 0.5 * round / kMaxRounds, "plane from seed: growing");
    ParallelFor(nv, threads, [&](size_t b, size_t e, int t) {
      parts[t].clear();
      for (size_t q = b; q < e; ++q)
        if (is_inlier(static_cast<uint32_t>(q), n, d)) parts[t].push_back(static_cast<uint32_t>(q));
    });
    inl.clear();
    for (auto& part : parts) {
      inl.insert(inl.end(), part.begin(), part.end());
      part.clear();
    }
    std::vector<Patch> patches = ConnectedPatches(inl, w.pts, options.connectivity_m);
    if (patches.empty()) break;
    size_t pick = patches.size();
    for (uint32_t target : {seed_voxel, start}) {
      for (size_t k = 0; k < patches.size() && pick == patches.size(); ++k)
        if (std::binary_search(patches[k].voxels.begin(), patches[k].voxels.end(), target)) pick = k;
      if (pick < patches.size()) break;
    }
    if (pick == patches.size()) {
      double best = std::numeric_limits<double>::infinity();
      for (size_t k = 0; k < patches.size(); ++k)
        for (uint32_t v : patches[k].voxels) {
          const double d2 = (w.pts[v] - seed).cast<double>().squaredNorm();
          if (d2 < best) {
            best = d2;
            pick = k;
          }
        }
    }
    if (have_fit && patches[pick].voxels == current) break;
    planes_detail::PlaneFit next;
    if (!FitVoxels(patches[pick].voxels, w.pts, &next)) {
      if (!have_fit) current = std::move(patches[pick].voxels);
      break;
    }
    current = std::move(patches[pick].voxels);
    fit = next;
    have_fit = true;
    n = fit.normal.cast<float>();
    d = static_cast<float>(-fit.normal.dot(fit.centroid));
  }
  if (!have_fit || current.size() < static_cast<size_t>(options.min_points)) {
    std::ostringstream os;
    os << name << " lies on no plane large enough: the plane grown there has " << current.size()
       << " points at the working resolution of " << options.voxel_m << " m (at least " << options.min_points
       << " needed)";
    throw InputError(os.str());
  }
  CheckCancel(job);
  ReportProgress(job, 0.9, "plane from seed: outline");
  std::vector<Plane> planes{BuildPlane(fit, current, w.pts, origin, 2.0 * options.voxel_m, id)};
  std::vector<int> label(nv, -1);
  for (uint32_t v : current) label[v] = 0;
  AssignFullCloudInliers(cloud, w, label, thr, threads, &planes);
  ReportProgress(job, 1.0, "plane from seed: done");
  return std::move(planes[0]);
}

}  // namespace stationreg
