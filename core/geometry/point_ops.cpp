#include "core/geometry/point_ops.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>

#include "core/common/parallel_for.h"

namespace stationreg {

std::vector<Eigen::Vector3f> VoxelAverage(const std::vector<Eigen::Vector3f>& points, double voxel_m) {
  const double inv = 1.0 / voxel_m;
  struct Item {
    int64_t x, y, z;
    uint32_t i;
  };
  std::vector<Item> items;
  items.reserve(points.size());
  int64_t lo[3] = {0, 0, 0}, hi[3] = {0, 0, 0};
  for (size_t i = 0; i < points.size(); ++i) {
    const Eigen::Vector3f& p = points[i];
    if (!p.allFinite()) continue;
    const Item it{static_cast<int64_t>(std::floor(p.x() * inv)), static_cast<int64_t>(std::floor(p.y() * inv)),
                  static_cast<int64_t>(std::floor(p.z() * inv)), static_cast<uint32_t>(i)};
    const int64_t c[3] = {it.x, it.y, it.z};
    for (int k = 0; k < 3; ++k) {
      if (items.empty() || c[k] < lo[k]) lo[k] = c[k];
      if (items.empty() || c[k] > hi[k]) hi[k] = c[k];
    }
    items.push_back(it);
  }
  // Lexicographic (x, y, z, index) order: a stable radix sort of the cells' row-major keys when the grid's
  // cell count fits a 64-bit key, a comparison sort otherwise (the same order either way).
  const double cells = double(hi[0] - lo[0] + 1) * double(hi[1] - lo[1] + 1) * double(hi[2] - lo[2] + 1);
  if (!items.empty() && cells < 1.8e19) {
    const uint64_t ny = static_cast<uint64_t>(hi[1] - lo[1] + 1), nz = static_cast<uint64_t>(hi[2] - lo[2] + 1);
    std::vector<std::pair<uint64_t, uint32_t>> keyed(items.size());
    for (size_t k = 0; k < items.size(); ++k) {
      const Item& it = items[k];
      keyed[k] = {(static_cast<uint64_t>(it.x - lo[0]) * ny + static_cast<uint64_t>(it.y - lo[1])) * nz +
                      static_cast<uint64_t>(it.z - lo[2]),
                  static_cast<uint32_t>(k)};
    }
    geom::RadixSortPairs(&keyed);  // stable: equal keys keep the point order
    std::vector<Item> sorted(items.size());
    for (size_t k = 0; k < keyed.size(); ++k) sorted[k] = items[keyed[k].second];
    items.swap(sorted);
  } else {
    std::sort(items.begin(), items.end(), [](const Item& a, const Item& b) {
      if (a.x != b.x) return a.x < b.x;
      if (a.y != b.y) return a.y < b.y;
      if (a.z != b.z) return a.z < b.z;
      return a.i < b.i;
    });
  }
  std::vector<Eigen::Vector3f> out;
  for (size_t k = 0; k < items.size();) {
    size_t e = k;
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    while (e < items.size() && items[e].x == items[k].x && items[e].y == items[k].y && items[e].z == items[k].z) {
      sum += points[items[e].i].cast<double>();
      ++e;
    }
    out.push_back((sum / static_cast<double>(e - k)).cast<float>());
    k = e;
  }
  return out;
}

double ShareWithin(const std::vector<Eigen::Vector3f>& target, const geom::PointGrid& grid,
                   const std::vector<Eigen::Vector3f>& source, const Mat4& target_from_source, double d) {
  if (source.empty()) return 0;
  const Mat3 R = target_from_source.topLeftCorner<3, 3>();
  const Vec3 t = target_from_source.topRightCorner<3, 1>();
  const double d2 = d * d;
  size_t hit = 0;
  for (const Eigen::Vector3f& p : source) hit += grid.Nearest(target, R * p.cast<double>() + t, d2) >= 0 ? 1 : 0;
  return static_cast<double>(hit) / static_cast<double>(source.size());
}

std::vector<uint8_t> NearQueries(const std::vector<Eigen::Vector3f>& cloud, const std::vector<Vec3>& queries,
                                 double radius, int threads) {
  std::vector<uint8_t> near(queries.size(), 0);
  if (queries.empty() || cloud.empty() || !(radius > 0) || !std::isfinite(radius)) return near;
  const double inv = 1.0 / radius, r2 = radius * radius;
  // Cells of the radius; the 21 low bits of each index packed (a wrap-around only adds candidates, whose
  // distances are checked).
  auto pack = [](int64_t x, int64_t y, int64_t z) {
    const uint64_t m = (uint64_t(1) << 21) - 1;
    return ((uint64_t(x) & m) << 42) | ((uint64_t(y) & m) << 21) | (uint64_t(z) & m);
  };
  // A coordinate's cell: floor(v) as an integer (the same as std::floor below 2^62 in magnitude, clamped beyond,
  // where only the packed low bits matter and a wrap-around only adds candidates, whose distances are checked).
  auto cell = [](double v) {
    constexpr double kMax = 4.611686018427387904e18;  // 2^62
    if (!(v < kMax && v > -kMax)) return v > 0 ? int64_t(1) << 62 : -(int64_t(1) << 62);
    const int64_t i = static_cast<int64_t>(v);
    return i - (v < static_cast<double>(i) ? 1 : 0);
  };
  // Every cell within one of a query's cell, with that query: a cloud point within the radius of a query lies
  // in one of them. Sorted by (cell, query) into groups of queries per cell.
  std::vector<std::pair<uint64_t, uint32_t>> entries;
  entries.reserve(queries.size() * 27);
  for (size_t k = 0; k < queries.size(); ++k) {
    const Vec3& q = queries[k];
    if (!q.allFinite()) continue;
    const int64_t cx = cell(q.x() * inv), cy = cell(q.y() * inv), cz = cell(q.z() * inv);
    for (int dx = -1; dx <= 1; ++dx)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dz = -1; dz <= 1; ++dz)
          entries.emplace_back(pack(cx + dx, cy + dy, cz + dz), static_cast<uint32_t>(k));
  }
  if (entries.empty()) return near;
  std::sort(entries.begin(), entries.end());
  std::vector<uint32_t> members(entries.size());
  std::vector<uint32_t> start;  // group g's members: [start[g], start[g + 1])
  std::vector<uint64_t> group_key;
  for (size_t e = 0; e < entries.size(); ++e) {
    if (e == 0 || entries[e].first != entries[e - 1].first) {
      start.push_back(static_cast<uint32_t>(e));
      group_key.push_back(entries[e].first);
    }
    members[e] = entries[e].second;
  }
  start.push_back(static_cast<uint32_t>(entries.size()));
  std::vector<std::pair<uint64_t, uint32_t>>().swap(entries);
  // Open addressing over the groups' cells (an empty slot holds a key no cell packs to).
  constexpr uint64_t kEmpty = ~uint64_t(0);
  size_t slots = 16;
  while (slots < 2 * group_key.size()) slots <<= 1;
  const uint64_t mask = slots - 1;
  std::vector<uint64_t> slot_key(slots, kEmpty);
  std::vector<uint32_t> slot_group(slots, 0);
  auto mix = [](uint64_t key) { return key * 0x9E3779B97F4A7C15ull; };
  // A bitmap of the cells (by the top bits of the same mix) that stays in cache: most of a large cloud's points
  // lie in no query's cell and stop at one bit, and the table is probed only for the rest.
  int filter_bits = 16;
  while (filter_bits < 23 && (size_t(1) << filter_bits) < 16 * group_key.size()) ++filter_bits;
  std::vector<uint64_t> filter((size_t(1) << filter_bits) / 64, 0);
  const int filter_shift = 64 - filter_bits;
  for (size_t g = 0; g < group_key.size(); ++g) {
    const uint64_t mixed = mix(group_key[g]);
    uint64_t h = (mixed >> 17) & mask;
    while (slot_key[h] != kEmpty) h = (h + 1) & mask;
    slot_key[h] = group_key[g];
    slot_group[h] = static_cast<uint32_t>(g);
    const uint64_t f = mixed >> filter_shift;
    filter[f >> 6] |= uint64_t(1) << (f & 63);
  }

  // One pass over the cloud; each chunk marks its own copy, merged by OR (the same in any order).
  const int chunks = std::max(1, std::min(ResolveThreads(threads), 64));
  std::vector<std::vector<uint8_t>> marks(chunks);
  ParallelChunks(
      cloud.size(), chunks,
      [&](size_t b, size_t e, int c) {
        std::vector<uint8_t>& mine = marks[c];
        mine.assign(queries.size(), 0);
        // A scan's consecutive points mostly share a cell: the last cell's group is kept (kNoGroup: none).
        constexpr uint32_t kNoGroup = ~0u;
        uint64_t last_key = kEmpty;
        uint32_t last_group = kNoGroup;
        for (size_t i = b; i < e; ++i) {
          const Eigen::Vector3f& pf = cloud[i];
          if (!pf.allFinite()) continue;
          const Vec3 p = pf.cast<double>();
          const uint64_t key = pack(cell(p.x() * inv), cell(p.y() * inv), cell(p.z() * inv));
          if (key != last_key) {
            last_key = key;
            last_group = kNoGroup;
            const uint64_t mixed = mix(key), f = mixed >> filter_shift;
            if (filter[f >> 6] >> (f & 63) & 1) {
              uint64_t h = (mixed >> 17) & mask;
              while (slot_key[h] != kEmpty && slot_key[h] != key) h = (h + 1) & mask;
              if (slot_key[h] != kEmpty) last_group = slot_group[h];
            }
          }
          if (last_group == kNoGroup) continue;
          const uint32_t g = last_group;
          for (uint32_t m = start[g]; m < start[g + 1]; ++m) {
            const uint32_t k = members[m];
            if (!mine[k] && (queries[k] - p).squaredNorm() <= r2) mine[k] = 1;
          }
        }
      },
      size_t(1) << 16);
  for (const std::vector<uint8_t>& mine : marks)
    for (size_t k = 0; k < mine.size(); ++k) near[k] |= mine[k];
  return near;
}

bool ApplyPointToPlaneStep(const Eigen::Matrix<double, 6, 6>& H, const Eigen::Matrix<double, 6, 1>& g,
                           const Vec3& centre, double scale, Mat4* T, PointToPlaneStep* step) {
  const Eigen::Matrix<double, 6, 1> x = -H.ldlt().solve(g);
  if (!x.allFinite()) return false;
  const Vec3 w = x.head<3>() / scale;
  const Mat3 dR = w.norm() > 0 ? Eigen::AngleAxisd(w.norm(), w.normalized()).toRotationMatrix() : Mat3::Identity();
  const Mat3 R = T->topLeftCorner<3, 3>();
  const Vec3 t = T->topRightCorner<3, 1>();
  *T = MakeRigid(ProjectToRotation(dR * R), dR * (t - centre) + centre + x.tail<3>());
  if (step) {
    step->x = x;
    step->rotation = w;
    step->translation = x.tail<3>();
  }
  return true;
}

bool PosesApart(const Mat4& a, const Mat4& b, double rot_deg, double trans_m) {
  const Mat3 d = a.topLeftCorner<3, 3>().transpose() * b.topLeftCorner<3, 3>();
  const double c = std::clamp((d.trace() - 1.0) / 2.0, -1.0, 1.0);
  return std::acos(c) * 180.0 / M_PI > rot_deg ||
         (a.topRightCorner<3, 1>() - b.topRightCorner<3, 1>()).norm() > trans_m;
}

}  // namespace stationreg
