#pragma once
// Point grids of the core: integer cells, a stable radix sort of cell keys, an open-addressing cell map and a
// bucketed point grid for radius and nearest-point searches. Deterministic: every answer is independent of
// insertion and bucket order.
#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <utility>
#include <vector>

namespace stationreg::geom {

struct CellIndex {
  int64_t x = 0, y = 0, z = 0;
};

// Sorts (key, value) pairs by key (stable LSD radix sort on the bits in use).
inline void RadixSortPairs(std::vector<std::pair<uint64_t, uint32_t>>* a) {
  const size_t n = a->size();
  if (n < 2) return;
  uint64_t mx = 0;
  for (const auto& p : *a) mx = std::max(mx, p.first);
  int bits = 0;
  while (bits < 64 && (mx >> bits) != 0) ++bits;
  std::vector<std::pair<uint64_t, uint32_t>> tmp(n);
  constexpr int kDigit = 11;
  std::vector<size_t> count(1u << kDigit);
  for (int shift = 0; shift < bits; shift += kDigit) {
    std::fill(count.begin(), count.end(), 0);
    for (const auto& p : *a) ++count[(p.first >> shift) & ((1u << kDigit) - 1)];
    size_t sum = 0;
    for (auto& c : count) {
      const size_t t = c;
      c = sum;
      sum += t;
    }
    for (const auto& p : *a) tmp[count[(p.first >> shift) & ((1u << kDigit) - 1)]++] = p;
    a->swap(tmp);
  }
}

// Integer cells of a fixed size over a bounded set of points, keyed so that the key order is the
// lexicographic order of (x, y, z): the cells of one (x, y) column are consecutive.
struct CellKeyer {
  double inv = 1;
  int64_t x0 = 0, y0 = 0, z0 = 0;
  uint64_t ny = 1, nz = 1;
  template <typename P>
  void Init(const std::vector<P>& pts, double cell) {
    inv = 1.0 / cell;
    int64_t lo[3] = {0, 0, 0}, hi[3] = {0, 0, 0};
    for (size_t i = 0; i < pts.size(); ++i)
      for (int k = 0; k < 3; ++k) {
        const int64_t c = static_cast<int64_t>(std::floor(pts[i](k) * inv));
        if (i == 0 || c < lo[k]) lo[k] = c;
        if (i == 0 || c > hi[k]) hi[k] = c;
      }
    // One spare cell on each side so that neighbour keys never wrap.
    x0 = lo[0] - 1;
    y0 = lo[1] - 1;
    z0 = lo[2] - 1;
    ny = static_cast<uint64_t>(hi[1] - lo[1] + 3);
    nz = static_cast<uint64_t>(hi[2] - lo[2] + 3);
  }
  CellIndex Cell(const Eigen::Vector3f& p) const {
    return {static_cast<int64_t>(std::floor(p.x() * inv)) - x0, static_cast<int64_t>(std::floor(p.y() * inv)) - y0,
            static_cast<int64_t>(std::floor(p.z() * inv)) - z0};
  }
  uint64_t Key(int64_t x, int64_t y, int64_t z) const {
    return (static_cast<uint64_t>(x) * ny + static_cast<uint64_t>(y)) * nz + static_cast<uint64_t>(z);
  }
};

inline uint64_t PackCell(int64_t x, int64_t y, int64_t z) {
  const uint64_t m = (1ull << 21) - 1;
  return ((static_cast<uint64_t>(x) & m) << 42) | ((static_cast<uint64_t>(y) & m) << 21) |
         (static_cast<uint64_t>(z) & m);
}

inline uint64_t MixHash(uint64_t k) {
  k ^= k >> 33;
  k *= 0xff51afd7ed558ccdull;
  k ^= k >> 33;
  k *= 0xc4ceb9fe1a85ec53ull;
  k ^= k >> 33;
  return k;
}

// Open-addressing map from a packed cell to a value; no erase.
class CellMap {
 public:
  void Reserve(size_t n) {
    size_t cap = 16;
    while (cap < 2 * n + 16) cap <<= 1;
    keys_.assign(cap, kEmpty);
    values_.assign(cap, 0);
    mask_ = cap - 1;
    size_ = 0;
  }
  // Returns a reference to the value of key, inserting `init` when absent.
  uint32_t& Insert(uint64_t key, uint32_t init, bool* inserted = nullptr) {
    if (2 * (size_ + 1) > keys_.size()) Grow();
    size_t i = MixHash(key) & mask_;
    while (keys_[i] != kEmpty && keys_[i] != key) i = (i + 1) & mask_;
    if (keys_[i] == kEmpty) {
      keys_[i] = key;
      values_[i] = init;
      ++size_;
      if (inserted) *inserted = true;
    } else if (inserted) {
      *inserted = false;
    }
    return values_[i];
  }
  const uint32_t* Find(uint64_t key) const {
    if (keys_.empty()) return nullptr;
    size_t i = MixHash(key) & mask_;
    while (keys_[i] != kEmpty) {
      if (keys_[i] == key) return &values_[i];
      i = (i + 1) & mask_;
    }
    return nullptr;
  }
  size_t size() const { return size_; }
  // Asks the processor to bring key's first slot into cache ahead of an Insert or Find of it.
  void Prefetch(uint64_t key) const {
    if (keys_.empty()) return;
    const size_t i = MixHash(key) & mask_;
    __builtin_prefetch(&keys_[i]);
    __builtin_prefetch(&values_[i]);
  }

 private:
  static constexpr uint64_t kEmpty = ~0ull;
  void Grow() {
    std::vector<uint64_t> k = std::move(keys_);
    std::vector<uint32_t> v = std::move(values_);
    Reserve(std::max<size_t>(16, k.size()));
    for (size_t i = 0; i < k.size(); ++i)
      if (k[i] != kEmpty) Insert(k[i], v[i]);
  }
  std::vector<uint64_t> keys_;
  std::vector<uint32_t> values_;
  size_t mask_ = 0, size_ = 0;
};

// Points bucketed by cubic cells of a fixed size; radius searches visit the 27 neighbouring cells
// (the cell size must be at least the search radius).
class PointGrid {
 public:
  PointGrid() = default;
  PointGrid(const std::vector<Eigen::Vector3f>& pts, double cell) { Build(pts, cell); }

  void Build(const std::vector<Eigen::Vector3f>& pts, double cell) {
    cell_ = cell;
    inv_ = 1.0 / cell;
    const size_t n = pts.size();
    std::vector<uint64_t> keys(n);
    std::vector<uint32_t> cell_of(n);
    map_.Reserve(n / 4 + 16);
    std::vector<uint32_t> counts;
    for (size_t i = 0; i < n; ++i) {
      const CellIndex c = Cell(pts[i]);
      bool ins = false;
      uint32_t& slot = map_.Insert(PackCell(c.x, c.y, c.z), static_cast<uint32_t>(counts.size()), &ins);
      if (ins) counts.push_back(0);
      cell_of[i] = slot;
      ++counts[slot];
    }
    start_.assign(counts.size() + 1, 0);
    for (size_t c = 0; c < counts.size(); ++c) start_[c + 1] = start_[c] + counts[c];
    items_.assign(n, 0);
    std::vector<uint32_t> fill(start_.begin(), start_.end() - 1);
    for (size_t i = 0; i < n; ++i) items_[fill[cell_of[i]]++] = static_cast<uint32_t>(i);
  }

  CellIndex Cell(const Eigen::Vector3f& p) const {
    return {static_cast<int64_t>(std::floor(p.x() * inv_)), static_cast<int64_t>(std::floor(p.y() * inv_)),
            static_cast<int64_t>(std::floor(p.z() * inv_))};
  }
  CellIndex Cell(const Eigen::Vector3d& p) const {
    return {static_cast<int64_t>(std::floor(p.x() * inv_)), static_cast<int64_t>(std::floor(p.y() * inv_)),
            static_cast<int64_t>(std::floor(p.z() * inv_))};
  }

  // Calls fn(point index) for every point in the 27 cells around p (a superset of the radius).
  template <typename P, typename Fn>
  void ForNeighbourCells(const P& p, Fn&& fn) const {
    const CellIndex c = Cell(p);
    for (int64_t dz = -1; dz <= 1; ++dz)
      for (int64_t dy = -1; dy <= 1; ++dy)
        for (int64_t dx = -1; dx <= 1; ++dx) {
          const uint32_t* id = map_.Find(PackCell(c.x + dx, c.y + dy, c.z + dz));
          if (!id) continue;
          for (uint32_t k = start_[*id]; k < start_[*id + 1]; ++k) fn(items_[k]);
        }
  }
  // The point of `pts` (the points the grid was built on) nearest to p within sqrt(max_d2), or -1;
  // ties go to the lowest index, so the answer does not depend on bucket order.
  int Nearest(const std::vector<Eigen::Vector3f>& pts, const Eigen::Vector3d& p, double max_d2) const {
    double best = max_d2;
    int best_j = -1;
    ForNeighbourCells(p, [&](uint32_t j) {
      const double d2 = (pts[j].cast<double>() - p).squaredNorm();
      if (d2 < best || (d2 == best && static_cast<int>(j) < best_j)) {
        best = d2;
        best_j = static_cast<int>(j);
      }
    });
    return best_j;
  }
  size_t CellCount() const { return start_.empty() ? 0 : start_.size() - 1; }
  double cell() const { return cell_; }

 private:
  double cell_ = 1, inv_ = 1;
  CellMap map_;
  std::vector<uint32_t> start_, items_;
};

}  // namespace stationreg::geom
