#include "core/io/octree.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <functional>
#include <queue>
#include <sstream>

#include "core/common/atomic_file.h"
#include "core/common/error.h"
#include "core/io/cloud_stream.h"

namespace stationreg {
namespace {

constexpr char kMagic[8] = {'S', 'R', 'O', 'C', 'T', 'R', 'E', 'E'};
constexpr uint32_t kVersion = 1;
constexpr size_t kMaxKeyBytes = size_t(1) << 20;

// Fixed part of the file's header, then the key text, the point records and the node table.
struct HeaderDisk {
  char magic[8];
  uint32_t version;
  uint32_t record_size;
  uint32_t key_size;
  uint32_t flags;  // 1: colour, 2: intensity
  uint64_t node_count;
  uint64_t point_count;
  uint64_t table_offset;
  double shift[3];
  int32_t grid;
  uint32_t reserved;
  uint64_t checksum;  // over this header (checksum 0), the key and the node table
};
static_assert(sizeof(HeaderDisk) == 88, "octree header layout");

struct NodeDisk {
  float lo[3];
  float size;
  int32_t parent;
  int32_t children[8];
  int32_t depth;
  uint32_t count;
  uint32_t reserved;
  uint64_t first;
  uint64_t checksum;
};
static_assert(sizeof(NodeDisk) == 80, "octree node layout");

uint64_t Fnv(const void* data, size_t n, uint64_t h = 1469598103934665603ull) {
  const auto* p = static_cast<const uint8_t*>(data);
  for (size_t i = 0; i < n; ++i) {
    h ^= p[i];
    h *= 1099511628211ull;
  }
  return h;
}

// The octant of p in a cube (bit 0: x, 1: y, 2: z above the middle).
int Octant(const OctreePoint& p, const Eigen::Vector3f& mid) {
  return (p.x >= mid.x() ? 1 : 0) | (p.y >= mid.y() ? 2 : 0) | (p.z >= mid.z() ? 4 : 0);
}

Eigen::Vector3f ChildLo(const OctreeNode& n, int oct) {
  const float h = 0.5f * n.size;
  return n.lo + Eigen::Vector3f((oct & 1) ? h : 0, (oct & 2) ? h : 0, (oct & 4) ? h : 0);
}

// One point per grid cell of a node's cube.
class Occupancy {
 public:
  explicit Occupancy(int grid) : grid_(grid), bits_((size_t(grid) * grid * grid + 63) / 64, 0) {}
  // Marks the cell of p; false when it was taken.
  bool Take(const OctreeNode& n, const OctreePoint& p) {
    const float s = float(grid_) / n.size;
    auto cell = [&](float v, float lo) { return std::clamp(int((v - lo) * s), 0, grid_ - 1); };
    const size_t c =
        (size_t(cell(p.z, n.lo.z())) * grid_ + size_t(cell(p.y, n.lo.y()))) * grid_ + size_t(cell(p.x, n.lo.x()));
    uint64_t& w = bits_[c >> 6];
    const uint64_t bit = uint64_t(1) << (c & 63);
    if (w & bit) return false;
    if (w == 0) touched_.push_back(c >> 6);
    w |= bit;
    return true;
  }
  void Clear() {
    for (size_t i : touched_) bits_[i] = 0;
    touched_.clear();
  }

 private:
  int grid_;
  std::vector<uint64_t> bits_;
  std::vector<size_t> touched_;
};

using Batch = std::function<void(const OctreePoint*, size_t)>;
using Source = std::function<void(const Batch&)>;

class Builder {
 public:
  Builder(const OctreeOptions& o, FILE* out, uint64_t data_offset, std::string scratch, size_t total, JobControl* job)
      : o_(o),
        out_(out),
        data_offset_(data_offset),
        scratch_(std::move(scratch)),
        total_(total),
        job_(job),
        occ_(o.grid) {}

  std::vector<OctreeNode> nodes;
  int passes = 0;

  int NewNode(int parent, int oct, const Eigen::Vector3f& lo, float size) {
    OctreeNode n;
    n.lo = lo;
    n.size = size;
    n.parent = parent;
    n.depth = parent < 0 ? 0 : nodes[parent].depth + 1;
    const int id = int(nodes.size());
    nodes.push_back(n);
    if (parent >= 0) nodes[parent].children[oct] = id;
    return id;
  }

  void Write(int id, const std::vector<OctreePoint>& pts) {
    OctreeNode& n = nodes[id];
    n.first = written_;
    n.count = uint32_t(pts.size());
    n.checksum = Fnv(pts.data(), pts.size() * sizeof(OctreePoint));
    if (!pts.empty() && std::fwrite(pts.data(), sizeof(OctreePoint), pts.size(), out_) != pts.size())
      throw InputError("octree: write error (disk full?)");
    written_ += pts.size();
    ReportProgress(job_, total_ ? std::min(1.0, double(written_) / double(total_)) : 1.0, "octree: building");
  }

  void InMemory(int id, std::vector<OctreePoint> pts) {
    CheckCancel(job_);
    const OctreeNode n = nodes[id];
    if (pts.size() <= o_.leaf_points || n.depth >= o_.max_depth) {
      Write(id, pts);
      return;
    }
    std::vector<OctreePoint> kept;
    std::array<std::vector<OctreePoint>, 8> child;
    const Eigen::Vector3f mid = n.lo + Eigen::Vector3f::Constant(0.5f * n.size);
    for (const OctreePoint& p : pts) {
      if (kept.size() < o_.node_points && occ_.Take(n, p)) kept.push_back(p);
      else child[Octant(p, mid)].push_back(p);
    }
    occ_.Clear();
    std::vector<OctreePoint>().swap(pts);
    Write(id, kept);
    std::vector<OctreePoint>().swap(kept);
    for (int c = 0; c < 8; ++c) {
      if (child[c].empty()) continue;
      const int cid = NewNode(id, c, ChildLo(n, c), 0.5f * n.size);
      InMemory(cid, std::move(child[c]));
    }
  }

  // The node's points come from `source` (count of them known): in memory when they fit, else the
  // node and its children sample them while streaming and the grandchildren spill to scratch files.
  void Streaming(int id, const Source& source, size_t count) {
    CheckCancel(job_);
    const OctreeNode n = nodes[id];
    if (count <= o_.memory_points || n.depth + 2 >= o_.max_depth) {
      std::vector<OctreePoint> pts;
      pts.reserve(count);
      source([&](const OctreePoint* p, size_t k) { pts.insert(pts.end(), p, p + k); });
      InMemory(id, std::move(pts));
      return;
    }
    ++passes;
    std::vector<OctreePoint> kept;
    std::array<int, 8> child_id;
    child_id.fill(-1);
    std::array<std::vector<OctreePoint>, 8> child_kept;
    std::vector<std::unique_ptr<Occupancy>> child_occ(8);
    struct Spill {
      FILE* f = nullptr;
      std::string path;
      size_t count = 0;
      std::unique_ptr<TempFileInProgress> guard;
    };
    std::array<Spill, 64> spill;
    auto close_all = [&](bool remove) {
      for (Spill& s : spill) {
        if (s.f) std::fclose(s.f);
        s.f = nullptr;
        if (remove && !s.path.empty()) std::remove(s.path.c_str());
      }
    };
    const Eigen::Vector3f mid = n.lo + Eigen::Vector3f::Constant(0.5f * n.size);
    try {
      source([&](const OctreePoint* pts, size_t k) {
        for (size_t i = 0; i < k; ++i) {
          const OctreePoint& p = pts[i];
          if (kept.size() < o_.node_points && occ_.Take(n, p)) {
            kept.push_back(p);
            continue;
          }
          const int c = Octant(p, mid);
          if (child_id[c] < 0) {
            child_id[c] = NewNode(id, c, ChildLo(n, c), 0.5f * n.size);
            child_occ[c] = std::make_unique<Occupancy>(o_.grid);
          }
          const OctreeNode& cn = nodes[child_id[c]];
          if (child_kept[c].size() < o_.node_points && child_occ[c]->Take(cn, p)) {
            child_kept[c].push_back(p);
            continue;
          }
          const Eigen::Vector3f cmid = cn.lo + Eigen::Vector3f::Constant(0.5f * cn.size);
          Spill& s = spill[c * 8 + Octant(p, cmid)];
          if (!s.f) {
            s.path = scratch_ + "." + std::to_string(id) + "-" + std::to_string(&s - spill.data()) + ".spill";
            s.guard = std::make_unique<TempFileInProgress>(s.path);
            s.f = std::fopen(s.path.c_str(), "w+b");
            if (!s.f) throw InputError(s.path + ": cannot create a scratch file of the octree build");
            std::setvbuf(s.f, nullptr, _IOFBF, 1 << 18);
          }
          if (std::fwrite(&p, sizeof p, 1, s.f) != 1) throw InputError(s.path + ": write error (disk full?)");
          ++s.count;
        }
        CheckCancel(job_);
      });
    } catch (...) {
      occ_.Clear();
      close_all(true);
      throw;
    }
    occ_.Clear();
    try {
      Write(id, kept);
      for (int c = 0; c < 8; ++c)
        if (child_id[c] >= 0) Write(child_id[c], child_kept[c]);
      child_kept = {};
      child_occ.clear();
      for (int s = 0; s < 64; ++s) {
        Spill& sp = spill[s];
        if (!sp.f) continue;
        if (std::fflush(sp.f) != 0) throw InputError(sp.path + ": write error (disk full?)");
        const int c = s / 8, g = s % 8;
        const OctreeNode& cn = nodes[child_id[c]];
        const int gid = NewNode(child_id[c], g, ChildLo(cn, g), 0.5f * cn.size);
        FILE* f = sp.f;
        const std::string path = sp.path;
        const size_t cnt = sp.count;
        Source from_file = [f, path, cnt](const Batch& sink) {
          std::rewind(f);
          std::vector<OctreePoint> buf(size_t(1) << 18);
          for (size_t done = 0; done < cnt;) {
            const size_t want = std::min(buf.size(), cnt - done);
            if (std::fread(buf.data(), sizeof(OctreePoint), want, f) != want)
              throw InputError(path + ": read error in a scratch file of the octree build");
            sink(buf.data(), want);
            done += want;
          }
        };
        Streaming(gid, from_file, cnt);
        std::fclose(sp.f);
        sp.f = nullptr;
        std::remove(sp.path.c_str());
        sp.guard.reset();
      }
    } catch (...) {
      close_all(true);
      throw;
    }
  }

  uint64_t written() const { return written_; }

 private:
  OctreeOptions o_;
  FILE* out_;
  uint64_t data_offset_;
  std::string scratch_;
  size_t total_;
  JobControl* job_;
  Occupancy occ_;
  uint64_t written_ = 0;
};

std::string ResolvedPath(const std::string& p) {
  std::error_code ec;
  auto r = std::filesystem::weakly_canonical(p, ec);
  return ec ? std::filesystem::absolute(p).string() : r.string();
}

bool ReadAll(int fd, void* dst, size_t n, uint64_t at) {
  auto* d = static_cast<uint8_t*>(dst);
  size_t got = 0;
  while (got < n) {
    const ssize_t r = ::pread(fd, d + got, n - got, static_cast<off_t>(at + got));
    if (r <= 0) return false;
    got += size_t(r);
  }
  return true;
}

}  // namespace

void OctreeOptions::Check() const {
  if (grid < 4 || grid > 1024) throw InputError("octree.grid must be within 4..1024 (is " + std::to_string(grid) + ")");
  if (node_points < 1) throw InputError("octree.node_points must be at least 1");
  if (leaf_points < 1) throw InputError("octree.leaf_points must be at least 1");
  if (max_depth < 1 || max_depth > 30)
    throw InputError("octree.max_depth must be within 1..30 (is " + std::to_string(max_depth) + ")");
  if (memory_points < leaf_points)
    throw InputError("octree.memory_points must be at least octree.leaf_points (" + std::to_string(leaf_points) + ")");
}

std::string OctreeOptions::KeyText() const {
  return "grid=" + std::to_string(grid) + " node_points=" + std::to_string(node_points) +
         " leaf_points=" + std::to_string(leaf_points) + " max_depth=" + std::to_string(max_depth) +
         " memory_points=" + std::to_string(memory_points);
}

std::string OctreeKey(const std::string& cloud_path, const OctreeOptions& options) {
  struct stat st;
  const std::string resolved = ResolvedPath(cloud_path);
  if (::stat(resolved.c_str(), &st) != 0 || !S_ISREG(st.st_mode))
    throw InputError(cloud_path + ": cloud file not found (or not a regular file)");
  std::ostringstream k;
  k << "stationreg-octree " << kVersion << "\ncloud " << resolved << "\nsize " << uint64_t(st.st_size) << "\nmtime_ns "
    << int64_t(st.st_mtim.tv_sec) * 1000000000 + st.st_mtim.tv_nsec << "\noptions " << options.KeyText() << "\n";
  return k.str();
}

namespace {

using Chunks = std::function<void(const std::function<void(const Cloud&)>&)>;

// The build over a cloud handed over in chunks (twice, the same each time); `source` names it.
void Build(const Chunks& chunks_of, const std::string& source, const std::string& key, const std::string& octree_path,
           const OctreeOptions& options, JobControl* job, OctreeBuildStats* stats) {
  options.Check();
  const auto t0 = std::chrono::steady_clock::now();
  const std::string& cloud_path = source;
  // Pass 1: bounds, count, attributes and the intensity range (from an even sample).
  Eigen::Vector3f lo = Eigen::Vector3f::Constant(std::numeric_limits<float>::max()), hi = -lo;
  size_t count = 0;
  bool colour = false, intensity = false, first = true;
  Eigen::Vector3d shift = Eigen::Vector3d::Zero();
  std::vector<float> sample;
  size_t stride = 1;
  ReportProgress(job, 0.0, "octree: reading " + cloud_path);
  chunks_of([&](const Cloud& c) {
    if (first) {
      colour = c.HasColors();
      intensity = c.HasIntensity();
      shift = c.shift;
      first = false;
    }
    for (size_t i = 0; i < c.size(); ++i) {
      lo = lo.cwiseMin(c.positions[i]);
      hi = hi.cwiseMax(c.positions[i]);
      if (intensity && (count + i) % stride == 0) {
        sample.push_back(c.intensity[i]);
        if (sample.size() >= (size_t(1) << 18)) {
          // Keep every second sample and double the stride: still an even sample.
          for (size_t k = 0; 2 * k < sample.size(); ++k) sample[k] = sample[2 * k];
          sample.resize((sample.size() + 1) / 2);
          stride *= 2;
        }
      }
    }
    count += c.size();
    CheckCancel(job);
  });
  if (count > std::numeric_limits<uint32_t>::max())
    throw InputError(cloud_path + ": " + std::to_string(count) + " points: more than an octree holds (2^32 - 1)");
  float ilo = 0, ihi = 1;
  if (!sample.empty()) {
    const size_t a = sample.size() / 50, b = sample.size() - 1 - sample.size() / 50;
    std::nth_element(sample.begin(), sample.begin() + a, sample.end());
    ilo = sample[a];
    std::nth_element(sample.begin(), sample.begin() + b, sample.end());
    ihi = std::max(sample[b], ilo + 1e-6f);
  }
  std::vector<float>().swap(sample);
  float edge = count ? (hi - lo).maxCoeff() : 1.0f;
  edge = std::max(edge * 1.0001f + 1e-4f, 1e-3f);
  if (!count) lo.setZero();

  const std::string scratch = octree_path + ".build";
  std::error_code ec;
  std::filesystem::create_directories(std::filesystem::path(octree_path).parent_path(), ec);
  Builder* keep_stats = nullptr;
  int passes = 0;
  size_t node_count = 0;
  WriteFileAtomicallyByName(octree_path, [&](const std::string& tmp) {
    FILE* out = std::fopen(tmp.c_str(), "wb");
    if (!out) throw InputError(octree_path + ": cannot write the octree cache (" + std::strerror(errno) + ")");
    std::setvbuf(out, nullptr, _IOFBF, 1 << 20);
    struct Closer {
      FILE*& f;
      ~Closer() {
        if (f) std::fclose(f);
      }
    } closer{out};
    HeaderDisk h{};
    std::memcpy(h.magic, kMagic, 8);
    h.version = kVersion;
    h.record_size = sizeof(OctreePoint);
    h.key_size = uint32_t(key.size());
    h.flags = (colour ? 1u : 0u) | (intensity ? 2u : 0u);
    for (int a = 0; a < 3; ++a) h.shift[a] = shift[a];
    h.grid = options.grid;
    if (std::fwrite(&h, sizeof h, 1, out) != 1 || std::fwrite(key.data(), 1, key.size(), out) != key.size())
      throw InputError(octree_path + ": write error");
    Builder b(options, out, sizeof h + key.size(), scratch, count, job);
    keep_stats = &b;
    b.NewNode(-1, 0, lo, edge);
    // The cloud again, as records with their index, colour and quantised intensity.
    Source from_cloud = [&](const Batch& sink) {
      std::vector<OctreePoint> buf;
      uint32_t index = 0;
      chunks_of([&](const Cloud& c) {
        buf.resize(c.size());
        for (size_t i = 0; i < c.size(); ++i) {
          OctreePoint& p = buf[i];
          p.x = c.positions[i].x();
          p.y = c.positions[i].y();
          p.z = c.positions[i].z();
          if (c.HasColors()) {
            p.r = c.colors[i][0];
            p.g = c.colors[i][1];
            p.b = c.colors[i][2];
          } else {
            p.r = p.g = p.b = 150;
          }
          p.intensity = c.HasIntensity()
                            ? uint8_t(std::clamp((c.intensity[i] - ilo) / (ihi - ilo), 0.0f, 1.0f) * 235 + 20)
                            : uint8_t(150);
          p.index = index++;
        }
        sink(buf.data(), buf.size());
      });
      if (index != count) throw InputError(cloud_path + ": the file changed while its octree was built");
    };
    b.Streaming(0, from_cloud, count);
    if (b.written() != count) throw InputError(octree_path + ": octree build lost points (internal error)");
    // Node table.
    std::vector<NodeDisk> table(b.nodes.size());
    for (size_t i = 0; i < b.nodes.size(); ++i) {
      const OctreeNode& n = b.nodes[i];
      NodeDisk& d = table[i];
      std::memset(&d, 0, sizeof d);
      for (int a = 0; a < 3; ++a) d.lo[a] = n.lo[a];
      d.size = n.size;
      d.parent = n.parent;
      for (int c = 0; c < 8; ++c) d.children[c] = n.children[c];
      d.depth = n.depth;
      d.count = n.count;
      d.first = n.first;
      d.checksum = n.checksum;
    }
    h.node_count = table.size();
    h.point_count = count;
    h.table_offset = sizeof h + key.size() + uint64_t(count) * sizeof(OctreePoint);
    if (std::fwrite(table.data(), sizeof(NodeDisk), table.size(), out) != table.size())
      throw InputError(octree_path + ": write error (disk full?)");
    h.checksum = 0;
    uint64_t sum = Fnv(&h, sizeof h);
    sum = Fnv(key.data(), key.size(), sum);
    h.checksum = Fnv(table.data(), table.size() * sizeof(NodeDisk), sum);
    if (std::fseek(out, 0, SEEK_SET) != 0 || std::fwrite(&h, sizeof h, 1, out) != 1)
      throw InputError(octree_path + ": write error");
    FILE* f = out;
    out = nullptr;
    if (std::fclose(f) != 0) throw InputError(octree_path + ": write error (disk full?)");
    passes = b.passes;
    node_count = b.nodes.size();
  });
  (void)keep_stats;
  if (stats) {
    stats->points = count;
    stats->nodes = node_count;
    stats->spill_passes = passes;
    stats->build_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  }
}

}  // namespace

void BuildOctree(const std::string& cloud_path, const std::string& octree_path, const OctreeOptions& options,
                 JobControl* job, OctreeBuildStats* stats) {
  options.Check();
  const std::string key = OctreeKey(cloud_path, options);
  Build([&](const std::function<void(const Cloud&)>& sink) { ForEachCloudChunk(cloud_path, size_t(1) << 20, sink); },
        cloud_path, key, octree_path, options, job, stats);
}

std::string CloudOctreeKey(const std::string& inputs_key, const OctreeOptions& options) {
  return "stationreg-octree " + std::to_string(kVersion) + " of a station's cloud\n" + inputs_key + "\noptions " +
         options.KeyText() + "\n";
}

namespace {
// What opening a valid cached octree did: nothing built.
OctreeBuildStats ReusedStats(const OctreeFile& t) {
  OctreeBuildStats s;
  s.reused = true;
  s.points = t.points();
  s.nodes = t.nodes().size();
  return s;
}
}  // namespace

std::shared_ptr<OctreeFile> OpenOrBuildOctree(const Cloud& cloud, const std::string& inputs_key,
                                              const std::string& octree_path, const OctreeOptions& options,
                                              JobControl* job, OctreeBuildStats* stats) {
  options.Check();
  const std::string key = CloudOctreeKey(inputs_key, options);
  std::string why;
  if (auto t = OctreeFile::Open(octree_path, key, &why); t && t->points() == cloud.size()) {
    if (stats) *stats = ReusedStats(*t);
    return t;
  }
  OctreeBuildStats local;
  Build(
      [&](const std::function<void(const Cloud&)>& sink) {
        const size_t per = size_t(1) << 20;
        Cloud part;
        part.shift = cloud.shift;
        for (size_t b = 0; b < cloud.size(); b += per) {
          const size_t e = std::min(cloud.size(), b + per);
          part.positions.assign(cloud.positions.begin() + b, cloud.positions.begin() + e);
          if (cloud.HasColors()) part.colors.assign(cloud.colors.begin() + b, cloud.colors.begin() + e);
          if (cloud.HasIntensity()) part.intensity.assign(cloud.intensity.begin() + b, cloud.intensity.begin() + e);
          sink(part);
        }
      },
      "the station's cloud", key, octree_path, options, job, &local);
  local.rebuilt_why = why;
  if (stats) *stats = local;
  auto t = OctreeFile::Open(octree_path, key, &why);
  if (!t) throw InputError(why + " (just after building it)");
  return t;
}

std::shared_ptr<OctreeFile> OctreeFile::Open(const std::string& path, const std::string& key, std::string* why) {
  auto fail = [&](const std::string& w) {
    if (why) *why = path + ": " + w;
    return std::shared_ptr<OctreeFile>();
  };
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return fail("no octree cache yet");
  std::shared_ptr<OctreeFile> t(new OctreeFile());
  t->fd_ = fd;
  t->path_ = path;
  struct stat st;
  if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) return fail("not a regular file");
  const uint64_t size = uint64_t(st.st_size);
  HeaderDisk h;
  if (size < sizeof h || !ReadAll(fd, &h, sizeof h, 0)) return fail("truncated header");
  if (std::memcmp(h.magic, kMagic, 8) != 0) return fail("not an octree cache file");
  if (h.version != kVersion) return fail("octree cache of another version (" + std::to_string(h.version) + ")");
  if (h.record_size != sizeof(OctreePoint)) return fail("damaged header (record size)");
  if (h.key_size > kMaxKeyBytes || h.key_size > size - sizeof h) return fail("damaged header (key size)");
  std::string stored(h.key_size, '\0');
  if (!ReadAll(fd, stored.data(), stored.size(), sizeof h)) return fail("truncated key");
  if (stored != key) return fail("built for another cloud file, file version or options");
  const uint64_t data = sizeof h + h.key_size;
  // Every count bounded by the file's size before anything is allocated.
  if (h.point_count > (size - data) / sizeof(OctreePoint) || h.point_count > std::numeric_limits<uint32_t>::max())
    return fail("damaged header (point count beyond the file)");
  if (h.table_offset != data + h.point_count * sizeof(OctreePoint)) return fail("damaged header (table offset)");
  if (h.node_count < 1 || h.node_count > (size - h.table_offset) / sizeof(NodeDisk) ||
      h.table_offset + h.node_count * sizeof(NodeDisk) != size)
    return fail("truncated or damaged (node table does not end the file)");
  if (h.grid < 4 || h.grid > 1024) return fail("damaged header (grid)");
  std::vector<NodeDisk> table(h.node_count);
  if (!ReadAll(fd, table.data(), table.size() * sizeof(NodeDisk), h.table_offset)) return fail("truncated node table");
  const uint64_t stored_sum = h.checksum;
  h.checksum = 0;
  uint64_t sum = Fnv(&h, sizeof h);
  sum = Fnv(stored.data(), stored.size(), sum);
  sum = Fnv(table.data(), table.size() * sizeof(NodeDisk), sum);
  if (sum != stored_sum) return fail("checksum mismatch (damaged)");
  // The tree's structure: parents before children, each range inside the records and disjoint.
  t->nodes_.resize(table.size());
  uint64_t total = 0;
  std::vector<std::pair<uint64_t, uint64_t>> ranges;
  for (size_t i = 0; i < table.size(); ++i) {
    const NodeDisk& d = table[i];
    OctreeNode& n = t->nodes_[i];
    for (int a = 0; a < 3; ++a) n.lo[a] = d.lo[a];
    n.size = d.size;
    n.parent = d.parent;
    n.depth = d.depth;
    n.first = d.first;
    n.count = d.count;
    n.checksum = d.checksum;
    for (int c = 0; c < 8; ++c) n.children[c] = d.children[c];
    const std::string at = "damaged node " + std::to_string(i);
    if (!n.lo.allFinite() || !(n.size > 0) || !std::isfinite(n.size)) return fail(at + " (cube)");
    if ((i == 0) != (n.parent < 0) || n.parent >= int64_t(i)) return fail(at + " (parent)");
    if (i > 0 && n.depth != t->nodes_[n.parent].depth + 1) return fail(at + " (depth)");
    if (i == 0 && n.depth != 0) return fail(at + " (depth)");
    if (n.depth > 64) return fail(at + " (depth)");
    for (int c = 0; c < 8; ++c) {
      if (n.children[c] < 0) continue;
      if (uint64_t(n.children[c]) <= i || uint64_t(n.children[c]) >= table.size() ||
          table[n.children[c]].parent != int32_t(i))
        return fail(at + " (children)");
    }
    if (n.first > h.point_count || n.count > h.point_count - n.first) return fail(at + " (point range)");
    total += n.count;
    ranges.emplace_back(n.first, n.first + n.count);
  }
  if (total != h.point_count) return fail("node point counts do not add up to the file's points");
  std::sort(ranges.begin(), ranges.end());
  for (size_t i = 1; i < ranges.size(); ++i)
    if (ranges[i].first < ranges[i - 1].second) return fail("node point ranges overlap");
  t->data_offset_ = data;
  t->points_ = h.point_count;
  t->grid_ = h.grid;
  t->has_colour_ = h.flags & 1;
  t->has_intensity_ = h.flags & 2;
  t->shift_ = Eigen::Vector3d(h.shift[0], h.shift[1], h.shift[2]);
  if (!t->shift_.allFinite()) return fail("damaged header (shift)");
  return t;
}

OctreeFile::~OctreeFile() {
  if (fd_ >= 0) ::close(fd_);
}

std::vector<OctreePoint> OctreeFile::ReadNode(int node) const {
  if (node < 0 || size_t(node) >= nodes_.size())
    throw InputError(path_ + ": no node " + std::to_string(node) + " in the octree");
  const OctreeNode& n = nodes_[node];
  std::vector<OctreePoint> pts(n.count);
  if (!ReadAll(fd_, pts.data(), pts.size() * sizeof(OctreePoint), data_offset_ + n.first * sizeof(OctreePoint)))
    throw InputError(path_ + ": read error in octree node " + std::to_string(node));
  if (Fnv(pts.data(), pts.size() * sizeof(OctreePoint)) != n.checksum)
    throw InputError(path_ + ": octree node " + std::to_string(node) + " is damaged (checksum mismatch)");
  for (const OctreePoint& p : pts)
    if (p.index >= points_)
      throw InputError(path_ + ": octree node " + std::to_string(node) + " holds a point index beyond the cloud");
  return pts;
}

std::shared_ptr<OctreeFile> OpenOrBuildOctree(const std::string& cloud_path, const std::string& octree_path,
                                              const OctreeOptions& options, JobControl* job, OctreeBuildStats* stats) {
  options.Check();
  const std::string key = OctreeKey(cloud_path, options);
  std::string why;
  if (auto t = OctreeFile::Open(octree_path, key, &why)) {
    if (stats) *stats = ReusedStats(*t);
    return t;
  }
  OctreeBuildStats local;
  BuildOctree(cloud_path, octree_path, options, job, &local);
  local.rebuilt_why = why;
  if (stats) *stats = local;
  std::string why2;
  auto t = OctreeFile::Open(octree_path, OctreeKey(cloud_path, options), &why2);
  if (!t) throw InputError(why2 + " (just after building it; did the cloud file change meanwhile?)");
  return t;
}

std::vector<SelectedNode> SelectOctreeNodes(const std::vector<OctreeInView>& trees, const OctreeCamera& camera,
                                            size_t budget_points, double spacing_px) {
  struct Item {
    double priority;
    int tree, node;
    bool operator<(const Item& o) const {
      if (priority != o.priority) return priority < o.priority;
      if (tree != o.tree) return tree > o.tree;
      return node > o.node;
    }
  };
  std::vector<Eigen::Matrix4d> clip_from_station(trees.size());
  for (size_t t = 0; t < trees.size(); ++t) clip_from_station[t] = camera.clip_from_world * trees[t].world_from_station;
  // Projected radius in pixels; negative when the cube is wholly outside the view.
  auto measure = [&](int t, const OctreeNode& n) {
    const Eigen::Matrix4d& M = clip_from_station[t];
    // Culled by the four side planes of the view and by lying behind the eye; the near and far planes
    // follow what is drawn, so they do not cull.
    int out_lo[2] = {0, 0}, out_hi[2] = {0, 0}, behind = 0;
    for (int c = 0; c < 8; ++c) {
      const Eigen::Vector4d p((c & 1) ? n.lo.x() + n.size : n.lo.x(), (c & 2) ? n.lo.y() + n.size : n.lo.y(),
                              (c & 4) ? n.lo.z() + n.size : n.lo.z(), 1.0);
      const Eigen::Vector4d q = M * p;
      if (q.w() <= 0) {
        ++behind;
        continue;
      }
      for (int a = 0; a < 2; ++a) {
        if (q[a] < -q.w()) ++out_lo[a];
        if (q[a] > q.w()) ++out_hi[a];
      }
    }
    if (behind == 8) return -1.0;
    if (behind == 0)
      for (int a = 0; a < 2; ++a)
        if (out_lo[a] == 8 || out_hi[a] == 8) return -1.0;
    const Eigen::Vector3d centre =
        (trees[t].world_from_station * (n.lo + Eigen::Vector3f::Constant(0.5f * n.size)).cast<double>().homogeneous())
            .head<3>();
    const double radius = 0.5 * std::sqrt(3.0) * n.size;
    const double dist = (centre - camera.eye).norm();
    if (dist <= radius) return 1e12;
    return radius / dist * camera.pixels_per_radian;
  };
  std::priority_queue<Item> heap;
  for (size_t t = 0; t < trees.size(); ++t) {
    if (!trees[t].octree || trees[t].octree->nodes().empty()) continue;
    const double px = measure(int(t), trees[t].octree->nodes()[0]);
    if (px >= 0) heap.push({px, int(t), 0});
  }
  std::vector<SelectedNode> out;
  size_t total = 0;
  while (!heap.empty()) {
    const Item it = heap.top();
    heap.pop();
    const OctreeFile& f = *trees[it.tree].octree;
    const OctreeNode& n = f.nodes()[it.node];
    // This subtree does not fit (smaller ones may); a tree's root is always drawn, a view with nothing
    // being worse than one a node over the budget.
    if (it.node != 0 && total + n.count > budget_points) continue;
    total += n.count;
    out.push_back({it.tree, it.node, it.priority});
    // Spacing of the node's points on screen: its edge over the grid, in pixels.
    const double spacing = it.priority * 2.0 / std::sqrt(3.0) / f.grid();
    if (spacing <= spacing_px) continue;
    for (int c = 0; c < 8; ++c) {
      const int k = n.children[c];
      if (k < 0) continue;
      const double px = measure(it.tree, f.nodes()[k]);
      if (px >= 0) heap.push({px, it.tree, k});
    }
  }
  return out;
}

OctreeLoader::OctreeLoader(size_t budget_bytes) : budget_(budget_bytes) {
  worker_ = std::thread([this] { Run(); });
}

OctreeLoader::~OctreeLoader() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  wake_.notify_all();
  worker_.join();
}

int OctreeLoader::AddTree(std::shared_ptr<OctreeFile> tree) {
  std::lock_guard<std::mutex> lock(mutex_);
  trees_.push_back(std::move(tree));
  return int(trees_.size()) - 1;
}

void OctreeLoader::RemoveTree(int tree) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (tree < 0 || size_t(tree) >= trees_.size()) return;
  trees_[tree].reset();
  for (auto it = loaded_.begin(); it != loaded_.end();) {
    if (it->first.first == tree) {
      resident_ -= it->second.points->size() * sizeof(OctreePoint);
      it = loaded_.erase(it);
    } else {
      ++it;
    }
  }
  wanted_.erase(std::remove_if(wanted_.begin(), wanted_.end(), [&](const SelectedNode& s) { return s.tree == tree; }),
                wanted_.end());
}

void OctreeLoader::SetBudget(size_t budget_bytes) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    budget_ = budget_bytes;
  }
  wake_.notify_all();
}

size_t OctreeLoader::budget() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return budget_;
}

void OctreeLoader::Want(const std::vector<SelectedNode>& nodes) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    ++generation_;
    wanted_ = nodes;
    for (const SelectedNode& s : wanted_) {
      auto it = loaded_.find({s.tree, s.node});
      if (it != loaded_.end()) it->second.last_wanted = generation_;
    }
  }
  wake_.notify_all();
}

OctreeLoader::Points OctreeLoader::Get(int tree, int node) const {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = loaded_.find({tree, node});
  return it == loaded_.end() ? nullptr : it->second.points;
}

// Keeps the node when room can be made by dropping nodes not wanted now, least recently wanted first.
void OctreeLoader::InsertLocked(int tree, int node, Points pts) {
  const size_t bytes = pts->size() * sizeof(OctreePoint);
  while (resident_ + bytes > budget_) {
    auto victim = loaded_.end();
    for (auto it = loaded_.begin(); it != loaded_.end(); ++it)
      if (it->second.last_wanted < generation_ &&
          (victim == loaded_.end() || it->second.last_wanted < victim->second.last_wanted))
        victim = it;
    if (victim == loaded_.end()) break;
    resident_ -= victim->second.points->size() * sizeof(OctreePoint);
    loaded_.erase(victim);
  }
  if (resident_ + bytes > budget_) return;
  resident_ += bytes;
  loaded_[{tree, node}] = Entry{std::move(pts), generation_};
}

bool OctreeLoader::NextLocked(int* tree, int* node) {
  if (stalled_ == generation_) return false;
  size_t wanted_bytes = 0;
  for (const SelectedNode& s : wanted_) {
    if (s.tree < 0 || size_t(s.tree) >= trees_.size() || !trees_[s.tree]) continue;
    const auto& nodes = trees_[s.tree]->nodes();
    if (s.node < 0 || size_t(s.node) >= nodes.size()) continue;
    wanted_bytes += nodes[s.node].count * sizeof(OctreePoint);
    if (wanted_bytes > budget_) return false;  // the rest does not fit
    if (loaded_.count({s.tree, s.node}) || failed_.count({s.tree, s.node})) continue;
    *tree = s.tree;
    *node = s.node;
    return true;
  }
  return false;
}

void OctreeLoader::Run() {
  std::unique_lock<std::mutex> lock(mutex_);
  while (!stop_) {
    int tree = 0, node = 0;
    if (!NextLocked(&tree, &node)) {
      busy_ = false;
      idle_.notify_all();
      wake_.wait(lock);
      continue;
    }
    busy_ = true;
    std::shared_ptr<OctreeFile> file = trees_[tree];
    lock.unlock();
    Points pts;
    std::string err;
    try {
      pts = std::make_shared<const std::vector<OctreePoint>>(file->ReadNode(node));
    } catch (const std::exception& e) {
      err = e.what();
    }
    lock.lock();
    if (size_t(tree) >= trees_.size() || trees_[tree] != file) continue;  // removed meanwhile
    if (!err.empty()) {
      failed_[{tree, node}] = true;
      if (error_.empty()) error_ = err;
      continue;
    }
    InsertLocked(tree, node, std::move(pts));
    // What is wanted now does not fit beside what the caller fetched: wait for the next wish.
    if (!loaded_.count({tree, node})) stalled_ = generation_;
  }
}

OctreeLoader::Points OctreeLoader::Fetch(int tree, int node) {
  std::shared_ptr<OctreeFile> file;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = loaded_.find({tree, node});
    if (it != loaded_.end()) return it->second.points;
    if (tree < 0 || size_t(tree) >= trees_.size() || !trees_[tree]) return nullptr;
    file = trees_[tree];
  }
  try {
    Points pts = std::make_shared<const std::vector<OctreePoint>>(file->ReadNode(node));
    std::lock_guard<std::mutex> lock(mutex_);
    if (size_t(tree) < trees_.size() && trees_[tree] == file && !loaded_.count({tree, node}))
      InsertLocked(tree, node, pts);
    return pts;
  } catch (const std::exception& e) {
    std::lock_guard<std::mutex> lock(mutex_);
    failed_[{tree, node}] = true;
    if (error_.empty()) error_ = e.what();
    return nullptr;
  }
}

bool OctreeLoader::WaitIdle(double seconds) {
  std::unique_lock<std::mutex> lock(mutex_);
  const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
  while (true) {
    int t, n;
    if (!busy_ && !NextLocked(&t, &n)) return true;
    if (idle_.wait_until(lock, until) == std::cv_status::timeout) return false;
  }
}

size_t OctreeLoader::resident_bytes() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return resident_;
}

size_t OctreeLoader::resident_nodes() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return loaded_.size();
}

bool OctreeLoader::Failed(int tree, int node) const {
  std::lock_guard<std::mutex> lock(mutex_);
  return failed_.count({tree, node}) > 0;
}

std::string OctreeLoader::error() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return error_;
}

}  // namespace stationreg
