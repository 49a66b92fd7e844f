// RANSAC plane segmentation of a station cloud.
//
// The cloud is subsampled to voxel_m (one centroid per occupied voxel), normals come from PCA over
// a block neighbourhood of about normal_radius_m (moments summed over sorted grid cells), then
// planes are found one after the other: each round draws hypotheses (a planar seed point and its
// normal) with a fixed seed, scores them on a sample of the points still unassigned (distance within
// distance_threshold_m and normal within normal_angle_deg), takes all inliers of the best, refits,
// and splits them into connected patches (cells of connectivity_m, 26-connected). Each patch large
// enough becomes a Plane, refit by least squares on its own inliers. The assigned points leave the
// pool and the next round starts; rounds go on until no plane is left, and the max_planes patches
// with most inliers are kept.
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
#include <atomic>
#include <cmath>
#include <limits>
#include <numeric>
#include <random>
#include <sstream>
#include <thread>

#include "core/common/error.h"
#include "core/registration/plane_util.h"

namespace stationreg {

using planes_detail::CellIndex;
using planes_detail::CellMap;
using planes_detail::PackCell;
using planes_detail::ParallelFor;
using planes_detail::PointGrid;

namespace {

// Adds one point's raw moments (x y z xx xy xz yy yz zz count) to m[0..9].
inline void AddPointMoments(double* m, const Eigen::Vector3d& d) {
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

constexpr double kDeg = M_PI / 180.0;
constexpr double kLabelAngleDeg = 10.0;

void Require(bool ok, const std::string& what) {
  if (!ok) throw InputError("plane options: " + what);
}

// static_cast<int64_t>(std::floor(v)) for the finite v of a cloud's cells (magnitude under 2^62), without a
// call to floor.
inline int64_t FloorToInt(double v) {
  const int64_t i = static_cast<int64_t>(v);
  return i - (v < static_cast<double>(i) ? 1 : 0);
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

// Items ordered by an integer key, ties in item order. Keys and item numbers are packed into one
// 64-bit word (key above, item below) when both fit, which halves the memory of (key, item) pairs;
// the sort is a stable LSD radix sort on the key bits only, so the order is the same either way.
class KeyOrder {
 public:
  // Works in *words and *tmp (their storage is kept by the caller and reused across sorts).
  KeyOrder(std::vector<uint64_t>* words, std::vector<uint64_t>* tmp) : words_(*words), tmp_(*tmp) {}
  // On entry words[i] is item i's key, at most max_key.
  void Sort(uint64_t max_key, int threads) {
    const size_t n = words_.size();
    int key_bits = 0;
    while (key_bits < 64 && (max_key >> key_bits) != 0) ++key_bits;
    shift_ = 1;
    while (shift_ < 64 && ((n > 0 ? n - 1 : 0) >> shift_) != 0) ++shift_;
    packed_ = key_bits + shift_ <= 64;
    if (!packed_) {
      pairs_.resize(n);
      for (size_t i = 0; i < n; ++i) pairs_[i] = {words_[i], static_cast<uint32_t>(i)};
      planes_detail::RadixSortPairs(&pairs_);
      return;
    }
    ParallelFor(n, threads, [&](size_t b, size_t e, int) {
      for (size_t i = b; i < e; ++i) words_[i] = (words_[i] << shift_) | i;
    });
    if (n < 2 || key_bits == 0) return;
    tmp_.resize(n);
    constexpr int kDigit = 11;
    constexpr uint64_t kMask = (1u << kDigit) - 1;
    std::vector<size_t> count(size_t{1} << kDigit);
    for (int s = 0; s < key_bits; s += kDigit) {
      const int at = shift_ + s;
      std::fill(count.begin(), count.end(), 0);
      for (const uint64_t v : words_) ++count[(v >> at) & kMask];
      size_t sum = 0;
      for (auto& c : count) {
        const size_t t = c;
        c = sum;
        sum += t;
      }
      for (const uint64_t v : words_) tmp_[count[(v >> at) & kMask]++] = v;
      words_.swap(tmp_);
    }
  }
  uint64_t Key(size_t r) const { return packed_ ? words_[r] >> shift_ : pairs_[r].first; }
  uint32_t Item(size_t r) const {
    return packed_ ? static_cast<uint32_t>(words_[r] & ((uint64_t{1} << shift_) - 1)) : pairs_[r].second;
  }

 private:
  std::vector<uint64_t>& words_;
  std::vector<uint64_t>& tmp_;
  bool packed_ = true;
  int shift_ = 1;
  std::vector<std::pair<uint64_t, uint32_t>> pairs_;
};

// Sort buffers shared by the subsampling and the normals (one allocation for both).
struct SortBuffers {
  std::vector<uint64_t> words, tmp;
};

// Voxel centroids; voxels are numbered in key order (x, then y, then z). Non-finite points get no
// voxel. The full cloud is read in file order, a block at a time: the block's voxel keys in parallel, then
// each point added to its voxel's sum (a hash of the voxels met so far, numbered as first met), so every
// voxel's sum runs over its points in increasing order whatever the thread count, and no per-point sort buffer
// is held; the voxels alone are then sorted by key and renumbered.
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
  const int chunks = std::max(1, threads);
  // The keyer's grid from the points' coordinate bounds: x -> floor(x / voxel) does not decrease with x, so
  // the floor of the extreme coordinates bounds every point's cell (the same grid as CellKeyer::Init over every
  // point, for one floor per axis instead of one per point).
  planes_detail::CellKeyer K;
  {
    const std::vector<Eigen::Vector3f>& pts = all_finite ? cloud.positions : finite;
    std::vector<Eigen::Vector3f> lo(chunks, Eigen::Vector3f::Constant(std::numeric_limits<float>::infinity())),
        hi(chunks, Eigen::Vector3f::Constant(-std::numeric_limits<float>::infinity()));
    ParallelFor(pts.size(), chunks, [&](size_t b, size_t e, int t) {
      Eigen::Vector3f l = lo[t], h = hi[t];
      for (size_t i = b; i < e; ++i) {
        l = l.cwiseMin(pts[i]);
        h = h.cwiseMax(pts[i]);
      }
      lo[t] = l;
      hi[t] = h;
    });
    std::vector<Eigen::Vector3f> corners;
    if (!pts.empty()) {
      Eigen::Vector3f l = lo[0], h = hi[0];
      for (int t = 1; t < chunks; ++t) {
        l = l.cwiseMin(lo[t]);
        h = h.cwiseMax(hi[t]);
      }
      corners = {l, h};
    }
    K.Init(corners, voxel);
  }
  std::vector<Eigen::Vector3f>().swap(finite);
  w.voxel_of_point.assign(n, kNoVoxel);
  constexpr size_t kKeyBlock = size_t{1} << 18;
  std::vector<uint64_t> keys(std::min(n, kKeyBlock));
  CellMap first_met;
  first_met.Reserve(std::min<size_t>(n, size_t{1} << 16));
  std::vector<uint64_t> voxel_key;
  std::vector<Eigen::Vector3d> sum;
  std::vector<uint32_t> count;
  uint64_t last_key = 0;
  uint32_t last_id = kNoVoxel;
  struct Recent {
    uint64_t key = 0;
    uint32_t id = kNoVoxel;
  };
  constexpr size_t kRecent = size_t{1} << 14;
  std::vector<Recent> recent(kRecent);
  for (size_t b0 = 0; b0 < n; b0 += kKeyBlock) {
    const size_t b1 = std::min(n, b0 + kKeyBlock);
    ParallelFor(b1 - b0, chunks, [&](size_t b, size_t e, int) {
      for (size_t j = b; j < e; ++j) {
        const Eigen::Vector3f& p = cloud.positions[b0 + j];
        if (!all_finite && !p.allFinite()) continue;
        keys[j] =
            K.Key(FloorToInt(p.x() * K.inv) - K.x0, FloorToInt(p.y() * K.inv) - K.y0, FloorToInt(p.z() * K.inv) - K.z0);
      }
    });
    // The voxels of the keys a little ahead are asked into cache (the tables are far larger than it).
    constexpr size_t kAhead = 24;
    for (size_t i = b0; i < b1; ++i) {
      if (i + kAhead < b1) {
        const uint64_t ahead = keys[i + kAhead - b0];
        if (ahead != keys[i + kAhead - 1 - b0]) {
          __builtin_prefetch(&recent[planes_detail::MixHash(ahead) & (kRecent - 1)]);
          first_met.Prefetch(ahead);
        }
      }
      const Eigen::Vector3f& p = cloud.positions[i];
      if (!all_finite && !p.allFinite()) continue;
      const uint64_t key = keys[i - b0];
      if (last_id == kNoVoxel || key != last_key) {
        // The voxels met lately (a scan comes back to them with its next line) answer from a small table
        // that stays in cache; the others from the map of every voxel met so far.
        Recent& r = recent[planes_detail::MixHash(key) & (kRecent - 1)];
        if (r.id != kNoVoxel && r.key == key) {
          last_id = r.id;
        } else {
          bool inserted = false;
          const uint32_t id = first_met.Insert(key, static_cast<uint32_t>(voxel_key.size()), &inserted);
          if (inserted) {
            voxel_key.push_back(key);
            sum.emplace_back(Eigen::Vector3d::Zero());
            count.push_back(0);
          }
          r.key = key;
          r.id = id;
          last_id = id;
        }
        last_key = key;
      }
      sum[last_id] += p.cast<double>();
      ++count[last_id];
      w.voxel_of_point[i] = last_id;
    }
  }
  const size_t nv = voxel_key.size();
  std::vector<std::pair<uint64_t, uint32_t>> by_key(nv);
  for (size_t v = 0; v < nv; ++v) by_key[v] = {voxel_key[v], static_cast<uint32_t>(v)};
  planes_detail::RadixSortPairs(&by_key);
  std::vector<uint32_t> rank(nv);
  w.pts.resize(nv);
  for (size_t r = 0; r < nv; ++r) {
    const uint32_t v = by_key[r].second;
    rank[v] = static_cast<uint32_t>(r);
    w.pts[r] = (sum[v] / static_cast<double>(count[v])).cast<float>();
  }
  ParallelFor(n, chunks, [&](size_t b, size_t e, int) {
    for (size_t i = b; i < e; ++i)
      if (w.voxel_of_point[i] != kNoVoxel) w.voxel_of_point[i] = rank[w.voxel_of_point[i]];
  });
  return w;
}

// Normals from PCA over a block neighbourhood: points are bucketed into cells of half the normal
// radius, each cell keeps its first and second moments, and every occupied cell gets the normal of
// the 3 x 3 x 3 block of cells around it (a cube of 1.5 normal radii a side), shared by its points.
// Cells are visited in key order with one forward-moving cursor per neighbouring column, so the
// search streams through memory; a cell's moments are computed when a cursor first reaches it and
// kept in a ring buffer for as long as the cursors can come back to it (the cells of three
// consecutive x slabs), so memory stays small.
void EstimateNormals(Working* w, double radius, int threads, SortBuffers* buf) {
  const size_t n = w->pts.size();
  w->normals.assign(n, Eigen::Vector3f::Zero());
  w->curvature.assign(n, 1.0f);
  if (n == 0) return;
  const double cell = radius / 2;
  planes_detail::CellKeyer K;
  K.Init(w->pts, cell);
  std::vector<uint64_t>& point_keys = buf->words;
  point_keys.resize(n);
  uint64_t max_key = 0;
  for (size_t i = 0; i < n; ++i) {
    const CellIndex c = K.Cell(w->pts[i]);
    point_keys[i] = K.Key(c.x, c.y, c.z);
    max_key = std::max(max_key, point_keys[i]);
  }
  KeyOrder order(&buf->words, &buf->tmp);
  order.Sort(max_key, threads);
  struct Moments {
    double v[10] = {0, 0, 0, 0, 0, 0, 0, 0, 0, 0};  // x y z xx xy xz yy yz zz count
  };
  size_t nc = 0;
  for (size_t r = 0; r < n; ++r) nc += (r == 0 || order.Key(r) != order.Key(r - 1)) ? 1 : 0;
  // The cells' keys go into the sort's spare buffer (its memory is already in use).
  std::vector<uint64_t> keys;
  keys.swap(buf->tmp);
  keys.clear();
  std::vector<uint32_t> starts;
  keys.reserve(nc);
  starts.reserve(nc + 1);
  for (size_t r = 0; r < n; ++r)
    if (r == 0 || order.Key(r) != order.Key(r - 1)) {
      keys.push_back(order.Key(r));
      starts.push_back(static_cast<uint32_t>(r));
    }
  starts.push_back(static_cast<uint32_t>(n));
  // Keys are linear in the cell index (key = (x * ny + y) * nz + z, with a spare cell on each side),
  // so a neighbour's key is the cell's key plus a fixed offset.
  const uint64_t slab = K.ny * K.nz;
  // Ring size: more than the cells of any three consecutive occupied x slabs.
  size_t window = 0;
  {
    std::vector<size_t> slab_begin;
    for (size_t k = 0; k < nc;
         k = std::lower_bound(keys.begin() + k, keys.end(), (keys[k] / slab + 1) * slab) - keys.begin())
      slab_begin.push_back(k);
    slab_begin.push_back(nc);
    const size_t ns = slab_begin.size() - 1;
    for (size_t s = 0; s < ns; ++s)
      window = std::max(window, slab_begin[std::min(ns, s + 2)] - slab_begin[s > 0 ? s - 1 : 0]);
  }
  size_t ring_size = 1;
  while (ring_size <= window) ring_size <<= 1;
  const size_t ring_mask = ring_size - 1;
  // The lowest key of neighbouring column j (dx = j % 3 - 1, dy = j / 3 - 1) at z - 1.
  uint64_t column_offset[9];
  for (int j = 0; j < 9; ++j)
    column_offset[j] = static_cast<uint64_t>((j % 3) - 1) * slab + static_cast<uint64_t>((j / 3) - 1) * K.nz - 1;
  // Raw moments about one reference point (double sums keep the covariance exact enough).
  const Eigen::Vector3d ref = w->pts[0].cast<double>();
  ParallelFor(nc, threads, [&](size_t b, size_t e, int) {
    std::vector<Moments> ring(std::min(ring_size, nc));
    size_t done = 0;  // moments computed for cells [first, done)
    auto moments = [&](size_t t) -> const double* {
      for (; done <= t; ++done) {
        Moments& mo = ring[done & ring_mask];
        double* m = mo.v;
        for (int u = 0; u < 10; ++u) m[u] = 0;
        for (size_t r = starts[done]; r < starts[done + 1]; ++r) {
          AddPointMoments(m, w->pts[order.Item(r)].cast<double>() - ref);
        }
      }
      return ring[t & ring_mask].v;
    };
    size_t cursor[9];
    for (int j = 0; j < 9; ++j)
      cursor[j] = std::lower_bound(keys.begin(), keys.end(), keys[b] + column_offset[j]) - keys.begin();
    done = cursor[0];
    for (size_t k = b; k < e; ++k) {
      double a[10] = {0, 0, 0, 0, 0, 0, 0, 0, 0, 0};
      for (int j = 0; j < 9; ++j) {
        const uint64_t lo = keys[k] + column_offset[j];
        size_t& q = cursor[j];
        while (q < nc && keys[q] < lo) ++q;
        for (size_t t = q; t < nc && keys[t] <= lo + 2; ++t) {
          const double* m = moments(t);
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
      const Eigen::Vector3f normal = nrm.normalized().cast<float>();
      const float curv = static_cast<float>(std::max(0.0, ev(0)) / tot);
      for (size_t r = starts[k]; r < starts[k + 1]; ++r) {
        const uint32_t i = order.Item(r);
        w->normals[i] = normal;
        w->curvature[i] = curv;
      }
    }
  });
  buf->tmp.swap(keys);
}

struct Patch {
  std::vector<uint32_t> voxels;
};

// Splits the voxels into 26-connected groups of cells of size `cell`, in a deterministic order
// (by the first voxel of each group in the input order; each group's voxels in input order). The
// occupied cells are sorted by key (x, then y, then z) and joined to their earlier neighbours with
// one forward-moving cursor per neighbouring column (union-find), so the work streams through
// memory; the buffers are kept in the object (the sort buffers are the caller's) and reused from
// call to call.
class PatchSplitter {
 public:
  explicit PatchSplitter(SortBuffers* buffers) : words_(buffers->words), tmp_(buffers->tmp) {}
  std::vector<Patch> Split(const std::vector<uint32_t>& voxels, const std::vector<Eigen::Vector3f>& pts, double cell) {
    std::vector<Patch> out;
    const size_t n = voxels.size();
    if (n == 0) return out;
    const double inv = 1.0 / cell;
    auto cell_index = [&](size_t k) {
      const Eigen::Vector3f& p = pts[voxels[k]];
      return CellIndex{static_cast<int64_t>(std::floor(p.x() * inv)), static_cast<int64_t>(std::floor(p.y() * inv)),
                       static_cast<int64_t>(std::floor(p.z() * inv))};
    };
    CellIndex lo = cell_index(0), hi = lo;
    for (size_t k = 1; k < n; ++k) {
      const CellIndex c = cell_index(k);
      lo = {std::min(lo.x, c.x), std::min(lo.y, c.y), std::min(lo.z, c.z)};
      hi = {std::max(hi.x, c.x), std::max(hi.y, c.y), std::max(hi.z, c.z)};
    }
    // One spare cell on each side, so that a neighbour's key never wraps into another column.
    const int64_t ny = hi.y - lo.y + 3, nz = hi.z - lo.z + 3;
    auto key = [&](const CellIndex& c) {
      return static_cast<uint64_t>(((c.x - lo.x + 1) * ny + (c.y - lo.y + 1)) * nz + (c.z - lo.z + 1));
    };
    words_.resize(n);
    uint64_t max_key = 0;
    for (size_t k = 0; k < n; ++k) {
      words_[k] = key(cell_index(k));
      max_key = std::max(max_key, words_[k]);
    }
    KeyOrder order(&words_, &tmp_);
    order.Sort(max_key, 1);
    // Cells in key order; cell_of_[k]: the cell of voxels[k].
    cell_key_.clear();
    cell_key_.reserve(n);
    cell_of_.resize(n);
    for (size_t r = 0; r < n; ++r) {
      const uint64_t kr = order.Key(r);
      if (r == 0 || kr != order.Key(r - 1)) cell_key_.push_back(kr);
      cell_of_[order.Item(r)] = static_cast<uint32_t>(cell_key_.size() - 1);
    }
    const size_t nc = cell_key_.size();
    parent_.resize(nc);
    for (size_t c = 0; c < nc; ++c) parent_[c] = static_cast<uint32_t>(c);
    auto find = [&](uint32_t c) {
      while (parent_[c] != c) {
        parent_[c] = parent_[parent_[c]];
        c = parent_[c];
      }
      return c;
    };
    auto join = [&](uint32_t a, uint32_t b) {
      a = find(a);
      b = find(b);
      if (a != b) parent_[std::max(a, b)] = std::min(a, b);
    };
    // Earlier neighbours of a cell: the columns (x-1, y-1..y+1) and (x, y-1) at z-1..z+1, and (x, y, z-1).
    const int64_t col[4] = {-ny * nz - nz, -ny * nz, -ny * nz + nz, -nz};
    size_t cursor[4] = {0, 0, 0, 0};
    for (size_t c = 0; c < nc; ++c) {
      const uint64_t kc = cell_key_[c];
      if (c > 0 && cell_key_[c - 1] + 1 == kc) join(static_cast<uint32_t>(c), static_cast<uint32_t>(c - 1));
      for (int j = 0; j < 4; ++j) {
        const uint64_t first = static_cast<uint64_t>(static_cast<int64_t>(kc) + col[j] - 1);
        size_t& q = cursor[j];
        while (q < c && cell_key_[q] < first) ++q;
        for (size_t t = q; t < c && cell_key_[t] <= first + 2; ++t)
          join(static_cast<uint32_t>(c), static_cast<uint32_t>(t));
      }
    }
    // Groups numbered by their first voxel in input order.
    group_.assign(nc, -1);
    sizes_.clear();
    for (size_t k = 0; k < n; ++k) {
      const uint32_t root = find(cell_of_[k]);
      if (group_[root] < 0) {
        group_[root] = static_cast<int>(sizes_.size());
        sizes_.push_back(0);
      }
      cell_of_[k] = static_cast<uint32_t>(group_[root]);
      ++sizes_[group_[root]];
    }
    out.resize(sizes_.size());
    for (size_t g = 0; g < sizes_.size(); ++g) out[g].voxels.reserve(sizes_[g]);
    for (size_t k = 0; k < n; ++k) out[cell_of_[k]].voxels.push_back(voxels[k]);
    return out;
  }

 private:
  std::vector<uint64_t>& words_;
  std::vector<uint64_t>& tmp_;
  std::vector<uint64_t> cell_key_;
  std::vector<uint32_t> cell_of_, parent_, sizes_;
  std::vector<int> group_;
};

bool FitVoxels(const std::vector<uint32_t>& vox, const std::vector<Eigen::Vector3f>& pts,
               planes_detail::PlaneFit* fit) {
  return planes_detail::FitPlane(
      vox.size(), [&](size_t i) { return pts[vox[i]].cast<double>(); }, fit);
}

// Number of distinct integer cells (u, v) among n: a bitmap over their bounding box when that is
// small (it stays in cache), else a hash set of PackCell(u, v, 0). Both count the same: the packing
// is one to one over a box under 2^21 cells a side, and larger boxes use the hash set. The memory
// is kept in the object and reused from call to call.
class CellCounter {
 public:
  template <typename CellOf>
  size_t Count(size_t n, CellOf&& cell_of) {
    if (n == 0) return 0;
    auto [u0, v0] = cell_of(0);
    int64_t u1 = u0, v1 = v0;
    for (size_t i = 1; i < n; ++i) {
      const auto [u, v] = cell_of(i);
      u0 = std::min(u0, u);
      u1 = std::max(u1, u);
      v0 = std::min(v0, v);
      v1 = std::max(v1, v);
    }
    const uint64_t du = static_cast<uint64_t>(u1 - u0) + 1, dv = static_cast<uint64_t>(v1 - v0) + 1;
    constexpr uint64_t kMaxSide = uint64_t{1} << 21;
    if (du < kMaxSide && dv < kMaxSide && du * dv <= std::max<uint64_t>(uint64_t{1} << 16, 16 * n)) {
      bits_.assign((du * dv + 63) / 64, 0);
      size_t count = 0;
      for (size_t i = 0; i < n; ++i) {
        const auto [u, v] = cell_of(i);
        const uint64_t at = static_cast<uint64_t>(u - u0) * dv + static_cast<uint64_t>(v - v0);
        const uint64_t bit = uint64_t{1} << (at & 63);
        count += (bits_[at >> 6] & bit) ? 0 : 1;
        bits_[at >> 6] |= bit;
      }
      return count;
    }
    map_.Reserve(n / 4 + 16);
    for (size_t i = 0; i < n; ++i) {
      const auto [u, v] = cell_of(i);
      map_.Insert(PackCell(u, v, 0), 0);
    }
    return map_.size();
  }

 private:
  std::vector<uint64_t> bits_;
  CellMap map_;
};

// planes_detail::ConvexHull2D (the same vertices in the same order) with its lexicographic sort
// done in buckets of x: a counting sort on a bucket index that never decreases with x, then each
// small bucket sorted by the same comparison, which gives the same sequence as one sort of the
// whole set (points that compare equal are the same point). Only +0 and -0 compare equal without
// being the same, so point sets with a zero coordinate go to ConvexHull2D itself. `scratch` is
// working memory kept by the caller.
std::vector<Eigen::Vector2d> Hull2D(std::vector<Eigen::Vector2d> p, std::vector<Eigen::Vector2d>* scratch) {
  const size_t n = p.size();
  double xmin = 0, xmax = 0;
  for (size_t i = 0; i < n; ++i) {
    if (p[i].x() == 0 || p[i].y() == 0) return planes_detail::ConvexHull2D(std::move(p));
    xmin = i == 0 ? p[i].x() : std::min(xmin, p[i].x());
    xmax = i == 0 ? p[i].x() : std::max(xmax, p[i].x());
  }
  auto less = [](const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
    return a.x() < b.x() || (a.x() == b.x() && a.y() < b.y());
  };
  const size_t nb = std::max<size_t>(1, n / 8);
  if (n >= 64 && xmax > xmin) {
    const double scale = static_cast<double>(nb) / (xmax - xmin);
    auto bucket = [&](const Eigen::Vector2d& q) {
      return std::min(nb - 1, static_cast<size_t>((q.x() - xmin) * scale));
    };
    std::vector<uint32_t> start(nb + 1, 0);
    for (const Eigen::Vector2d& q : p) ++start[bucket(q) + 1];
    for (size_t b = 0; b < nb; ++b) start[b + 1] += start[b];
    std::vector<Eigen::Vector2d>& out = *scratch;
    out.resize(n);
    std::vector<uint32_t> fill(start.begin(), start.end() - 1);
    for (const Eigen::Vector2d& q : p) out[fill[bucket(q)]++] = q;
    for (size_t b = 0; b < nb; ++b) std::sort(out.begin() + start[b], out.begin() + start[b + 1], less);
    std::copy(out.begin(), out.end(), p.begin());
  } else {
    std::sort(p.begin(), p.end(), less);
  }
  return planes_detail::MonotoneChainHull(std::move(p));
}

// A found patch as a Plane: the fit oriented towards the origin, the patch's voxel count, rms,
// area (occupied cells of `area_cell` on the plane), convex outline and labels. Inliers and colour
// come from AssignFullCloudInliers.
Plane BuildPlane(const planes_detail::PlaneFit& fit, const std::vector<uint32_t>& voxels,
                 const std::vector<Eigen::Vector3f>& pts, const Eigen::Vector3d& origin, double area_cell, int id,
                 CellCounter* cell_counter, std::vector<Eigen::Vector2d>* hull_scratch) {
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
  for (uint32_t v : voxels) {
    const Eigen::Vector3d p = pts[v].cast<double>();
    const double dist = pl.SignedDistance(p);
    ss += dist * dist;
    const Eigen::Vector3d q = p - pl.centroid;
    uv.emplace_back(q.dot(e1), q.dot(e2));
  }
  pl.rms_m = std::sqrt(ss / voxels.size());
  const double inv = 1.0 / area_cell;
  const size_t cells = cell_counter->Count(uv.size(), [&](size_t i) {
    return std::pair<int64_t, int64_t>(static_cast<int64_t>(std::floor(uv[i].x() * inv)),
                                       static_cast<int64_t>(std::floor(uv[i].y() * inv)));
  });
  pl.area_m2 = cells * area_cell * area_cell;
  for (const Eigen::Vector2d& h : Hull2D(std::move(uv), hull_scratch))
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
  const size_t n = cloud.size(), np = planes.size();
  if (np == 0) return;  // no plane found: nothing to assign (and no per-plane tables to index)
  const int chunks = std::max(1, threads);
  auto inlier_of = [&](size_t i) {
    const uint32_t v = w.voxel_of_point[i];
    if (v == kNoVoxel) return -1;
    const int l = label[v];
    if (l < 0) return -1;
    return std::abs(planes[l].SignedDistance(cloud.positions[i].cast<double>())) <= thr ? l : -1;
  };
  // Two passes over the cloud (count per chunk and plane, then write in place), so no list of
  // (plane, point) pairs is held. Colour sums are of integers, exact in any order.
  std::vector<size_t> counts(static_cast<size_t>(chunks) * np, 0);
  ParallelFor(n, chunks, [&](size_t b, size_t e, int t) {
    size_t* c = &counts[static_cast<size_t>(t) * np];
    for (size_t i = b; i < e; ++i) {
      const int l = inlier_of(i);
      if (l >= 0) ++c[l];
    }
  });
  std::vector<size_t> offset(counts.size(), 0);
  for (size_t k = 0; k < np; ++k) {
    size_t sum = 0;
    for (int t = 0; t < chunks; ++t) {
      offset[static_cast<size_t>(t) * np + k] = sum;
      sum += counts[static_cast<size_t>(t) * np + k];
    }
    planes[k].inliers.resize(sum);
  }
  const bool colors = cloud.HasColors();
  std::vector<Eigen::Vector3d> csum(static_cast<size_t>(chunks) * np, Eigen::Vector3d::Zero());
  ParallelFor(n, chunks, [&](size_t b, size_t e, int t) {
    size_t* at = &offset[static_cast<size_t>(t) * np];
    Eigen::Vector3d* cs = &csum[static_cast<size_t>(t) * np];
    for (size_t i = b; i < e; ++i) {
      const int l = inlier_of(i);
      if (l < 0) continue;
      planes[l].inliers[at[l]++] = static_cast<uint32_t>(i);
      if (colors) {
        const Rgb& c = cloud.colors[i];
        cs[l] += Eigen::Vector3d(c[0], c[1], c[2]);
      }
    }
  });
  if (colors)
    for (size_t k = 0; k < np; ++k) {
      if (planes[k].inliers.empty()) continue;
      Eigen::Vector3d sum = Eigen::Vector3d::Zero();
      for (int t = 0; t < chunks; ++t) sum += csum[static_cast<size_t>(t) * np + k];
      planes[k].mean_color = (sum / planes[k].inliers.size()).cast<float>();
    }
}

// Plane parameters from the full points: the working resolution finds the planes, but its voxel centroids
// average each voxel's points with equal weight whatever their number and blend a voxel's surfaces where
// a plane meets another or a parallel surface lies close in front of it; a plane is a measurement of its
// surface's points. Each plane is refit by least squares on the full-cloud points of its voxels that lie
// within a band about the current plane; the band starts at the inlier distance and then follows the
// points' own spread (three robust standard deviations, from the median absolute distance), so that a
// parallel surface a few centimetres off (a skin box on a facade, a slab on the floor) no longer pulls the
// plane. Three rounds (the first two on an even share of a large cloud). Sums run over fixed blocks of points, added in
// block order, so the result does not depend on the thread count. Returns planes with new normal, offset, centroid and
// rms (of the band's points); the outline is moved onto the refit plane. Inliers are assigned afterwards.
void RefitOnFullPoints(const Cloud& cloud, const Working& w, const std::vector<int>& label, double thr, int threads,
                       std::vector<Plane>* planes_io) {
  std::vector<Plane>& planes = *planes_io;
  const size_t n = cloud.size(), np = planes.size();
  if (np == 0 || n == 0) return;
  constexpr size_t kBlock = size_t{1} << 16;
  constexpr int kBins = 512;
  constexpr int kRounds = 3;
  const size_t blocks = (n + kBlock - 1) / kBlock;
  struct Moments {
    double v[10];
  };
  // Single-precision storage resolves positions to about this (relative); the band never goes below it.
  float max_abs = 0;
  for (const Plane& p : planes) max_abs = std::max(max_abs, static_cast<float>(p.centroid.cwiseAbs().maxCoeff()));
  const double float_floor = 16.0 * std::numeric_limits<float>::epsilon() * std::max(1.0f, max_abs);
  std::vector<double> band(np, thr);
  std::vector<Moments> sums(blocks * np);
  const int chunks = std::max(1, threads);
  std::vector<uint32_t> hist(static_cast<size_t>(chunks) * np * kBins);
  // The rounds that only find the band work on every step-th point when the cloud is larger than kBandPoints
  // (their median and plane are statistics, settled long before that); the last round takes every point.
  constexpr size_t kBandPoints = size_t{4} << 20;
  const size_t band_step = std::max<size_t>(1, n / kBandPoints);
  for (int round = 0; round < kRounds; ++round) {
    std::fill(hist.begin(), hist.end(), 0u);
    const size_t step = round + 1 < kRounds ? band_step : 1;
    // Blocks handed out to a fixed number of chunks; every block's sums are its own.
    ParallelFor(blocks, chunks, [&](size_t b0, size_t b1, int t) {
      uint32_t* h = &hist[static_cast<size_t>(t) * np * kBins];
      for (size_t b = b0; b < b1; ++b) {
        Moments* m = &sums[b * np];
        for (size_t k = 0; k < np; ++k)
          for (double& x : m[k].v) x = 0;
        const size_t e = std::min(n, (b + 1) * kBlock);
        for (size_t i = (b * kBlock + step - 1) / step * step; i < e; i += step) {
          const uint32_t v = w.voxel_of_point[i];
          if (v == kNoVoxel) continue;
          const int l = label[v];
          if (l < 0) continue;
          const Plane& pl = planes[l];
          const Eigen::Vector3d q = cloud.positions[i].cast<double>() - pl.centroid;
          const double d = std::abs(pl.normal.dot(q));
          if (d > band[l]) continue;
          AddPointMoments(m[l].v, q);
          ++h[static_cast<size_t>(l) * kBins + std::min(kBins - 1, static_cast<int>(d / band[l] * kBins))];
        }
      }
    });
    for (size_t k = 0; k < np; ++k) {
      double a[10] = {0, 0, 0, 0, 0, 0, 0, 0, 0, 0};
      for (size_t b = 0; b < blocks; ++b)
        for (int u = 0; u < 10; ++u) a[u] += sums[b * np + k].v[u];
      const double cnt = a[9];
      if (cnt < 3) continue;
      Plane& pl = planes[k];
      const Eigen::Vector3d mean(a[0] / cnt, a[1] / cnt, a[2] / cnt);
      Eigen::Matrix3d cov;
      cov << a[3] / cnt, a[4] / cnt, a[5] / cnt, a[4] / cnt, a[6] / cnt, a[7] / cnt, a[5] / cnt, a[7] / cnt, a[8] / cnt;
      cov -= mean * mean.transpose();
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es;
      es.computeDirect(cov);
      Eigen::Vector3d nrm = es.eigenvectors().col(0);
      if (!nrm.allFinite() || nrm.norm() < 0.5) continue;
      nrm.normalize();
      if (nrm.dot(pl.normal) < 0) nrm = -nrm;
      pl.centroid += mean;
      pl.normal = nrm;
      pl.offset = -nrm.dot(pl.centroid);
      pl.rms_m = std::sqrt(std::max(0.0, es.eigenvalues()(0)));
      // Median absolute distance (about the plane of this round's start) from the histogram.
      uint64_t total = 0;
      std::vector<uint64_t> counts(kBins, 0);
      for (int t = 0; t < chunks; ++t)
        for (int j = 0; j < kBins; ++j) counts[j] += hist[(static_cast<size_t>(t) * np + k) * kBins + j];
      for (uint64_t c : counts) total += c;
      uint64_t run = 0;
      double median = band[k];
      for (int j = 0; j < kBins; ++j) {
        if (2 * (run + counts[j]) >= total) {
          const double within = counts[j] ? (0.5 * total - run) / counts[j] : 0.0;
          median = (j + std::clamp(within, 0.0, 1.0)) * band[k] / kBins;
          break;
        }
        run += counts[j];
      }
      band[k] = std::clamp(3.0 * 1.4826 * median, float_floor, thr);
    }
  }
  for (Plane& pl : planes) {
    for (Eigen::Vector3d& o : pl.outline) o -= pl.normal * pl.SignedDistance(o);
    const double cos_label = std::cos(kLabelAngleDeg * kDeg), sin_label = std::sin(kLabelAngleDeg * kDeg);
    const double az = std::abs(pl.normal.z());
    pl.horizontal = az >= cos_label;
    pl.vertical = az <= sin_label;
  }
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
  SortBuffers sort_buffers;
  Working w = Subsample(cloud, options.voxel_m, threads);
  CheckCancel(job);
  ReportProgress(job, 0.1, "planes: normals");
  EstimateNormals(&w, std::max(options.normal_radius_m, options.voxel_m), threads, &sort_buffers);
  CheckCancel(job);

  const size_t nv = w.pts.size();
  const double thr = options.distance_threshold_m;
  const double area_cell = 2.0 * options.voxel_m;
  const float cos_agree = static_cast<float>(std::cos(options.normal_angle_deg * kDeg));
  // The largest float not above thr: for a float distance, dist > thr exactly when dist > thr_f.
  float thr_f = static_cast<float>(thr);
  if (static_cast<double>(thr_f) > thr) thr_f = std::nextafter(thr_f, 0.0f);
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
  std::vector<float> sx, sy, sz, snx, sny, snz, sfree;
  PatchSplitter splitter(&sort_buffers);
  CellCounter area_cells;
  std::vector<std::vector<uint32_t>> parts(threads);
  for (int round = 0; round < max_rounds && found.size() < max_found; ++round) {
    CheckCancel(job);
    ReportProgress(job, 0.2 + 0.75 * round / max_rounds, "planes: RANSAC");
    // Compact the pool; seeds: its planar points.
    seeds.clear();
    size_t kept = 0;
    for (const uint32_t i : pool) {
      if (!alive[i]) continue;
      pool[kept++] = i;
      if (w.curvature[i] < kPlanarCurvature) seeds.push_back(i);
    }
    pool.resize(kept);
    if (pool.size() < static_cast<size_t>(options.min_points)) break;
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
    // The sample's points and normals side by side, so scoring a hypothesis streams through them.
    const size_t ns = sample.size();
    for (auto* a : {&sx, &sy, &sz, &snx, &sny, &snz, &sfree}) a->resize(ns);
    for (size_t k = 0; k < ns; ++k) {
      const Eigen::Vector3f& p = w.pts[sample[k]];
      const Eigen::Vector3f& q = w.normals[sample[k]];
      sx[k] = p.x();
      sy[k] = p.y();
      sz[k] = p.z();
      snx[k] = q.x();
      sny[k] = q.y();
      snz[k] = q.z();
      sfree[k] = q.squaredNorm() == 0 ? 1.0f : 0.0f;
    }
    // is_inlier over the sample, without branches.
    auto score_sample = [&](const Eigen::Vector3f& n, float d) {
      int score = 0;
      for (size_t k = 0; k < ns; ++k) {
        const float dist = std::abs(n.dot(Eigen::Vector3f(sx[k], sy[k], sz[k])) + d);
        const float agree = std::abs(Eigen::Vector3f(snx[k], sny[k], snz[k]).dot(n));
        score += static_cast<int>((!(dist > thr_f)) & ((sfree[k] > 0.5f) | (agree >= cos_agree)));
      }
      return score;
    };
    std::uniform_int_distribution<size_t> pick_seed(0, seeds.size() - 1);
    int best_score = -1;
    Eigen::Vector3f best_n = Eigen::Vector3f::UnitZ();
    float best_d = 0;
    int needed = options.max_iterations;
    for (int it = 0; it < needed && it < options.max_iterations; ++it) {
      const uint32_t s = seeds[pick_seed(rng)];
      const Eigen::Vector3f n = w.normals[s];
      const float d = -n.dot(w.pts[s]);
      const int score = score_sample(n, d);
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
        parts[t].reserve(e - b);
        for (size_t q = b; q < e; ++q)
          if (is_inlier(pool[q], best_n, best_d)) parts[t].push_back(pool[q]);
      });
      inl.clear();
      inl.reserve(pool.size());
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
    for (Patch& patch : splitter.Split(inl, w.pts, options.connectivity_m)) {
      if (patch.voxels.size() < static_cast<size_t>(options.min_points)) continue;
      Found f;
      if (!FitVoxels(patch.voxels, w.pts, &f.fit)) continue;
      // Area: occupied cells of twice the voxel size on the plane (voxel centroids are irregular
      // at the voxel scale, so voxel-size cells would leave holes).
      Eigen::Vector3d e1, e2;
      planes_detail::PlaneBasis(f.fit.normal, &e1, &e2);
      const double inv = 1.0 / area_cell;
      const size_t cells = area_cells.Count(patch.voxels.size(), [&](size_t i) {
        const Eigen::Vector3d q = w.pts[patch.voxels[i]].cast<double>() - f.fit.centroid;
        return std::pair<int64_t, int64_t>(static_cast<int64_t>(std::floor(q.dot(e1) * inv)),
                                           static_cast<int64_t>(std::floor(q.dot(e2) * inv)));
      });
      const double area = cells * area_cell * area_cell;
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
  {
    // Planes are built independently, largest first, each thread with its own working memory.
    const int workers = std::max(1, std::min<int>(threads, static_cast<int>(order.size())));
    std::vector<CellCounter> counters(workers);
    std::vector<std::vector<Eigen::Vector2d>> hulls(workers);
    std::atomic<size_t> next{0};
    auto work = [&](int t) {
      for (size_t k = next++; k < order.size(); k = next++) {
        const Found& f = found[order[k]];
        planes[k] = BuildPlane(f.fit, f.voxels, w.pts, origin, area_cell, static_cast<int>(k), &counters[t], &hulls[t]);
      }
    };
    std::vector<std::thread> pool_threads;
    for (int t = 1; t < workers; ++t) pool_threads.emplace_back(work, t);
    work(0);
    for (auto& th : pool_threads) th.join();
  }
  for (size_t k = 0; k < order.size(); ++k)
    for (uint32_t v : found[order[k]].voxels) label[v] = static_cast<int>(k);
  ReportProgress(job, 0.97, "planes: refit on the full points");
  RefitOnFullPoints(cloud, w, label, thr, threads, &planes);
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
  SortBuffers sort_buffers;
  Working w = Subsample(cloud, options.voxel_m, threads);
  CheckCancel(job);
  ReportProgress(job, 0.2, "plane from seed: normals");
  const double radius = std::max(options.normal_radius_m, options.voxel_m);
  EstimateNormals(&w, radius, threads, &sort_buffers);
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
    return nv_.squaredNorm() > 0 && w.curvature[v] < kPlanarCurvature && std::abs(nv_.dot(seed - w.pts[v])) <= thr;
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
  PatchSplitter splitter(&sort_buffers);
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
    std::vector<Patch> patches = splitter.Split(inl, w.pts, options.connectivity_m);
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
  CellCounter area_cells;
  std::vector<Eigen::Vector2d> hull_scratch;
  std::vector<Plane> planes{
      BuildPlane(fit, current, w.pts, origin, 2.0 * options.voxel_m, id, &area_cells, &hull_scratch)};
  std::vector<int> label(nv, -1);
  for (uint32_t v : current) label[v] = 0;
  RefitOnFullPoints(cloud, w, label, thr, threads, &planes);
  AssignFullCloudInliers(cloud, w, label, thr, threads, &planes);
  ReportProgress(job, 1.0, "plane from seed: done");
  return std::move(planes[0]);
}

}  // namespace stationreg
