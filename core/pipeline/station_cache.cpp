// Station cache: key texts, the binary entry format and its checked reader.
//
// Entry layout (little-endian as written by this machine; the magic's byte order check rejects others):
//   "SRGCACHE" | u32 format version | u32 part | u64 key length | key | u64 payload length | payload |
//   u64 FNV-1a of the payload
#include "core/pipeline/station_cache.h"

#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <sstream>

#include "core_source_id.h"

#include "core/common/atomic_file.h"
#include "core/common/error.h"
#include "core/common/resources.h"
#include "core/io/project_io.h"

namespace stationreg {
namespace {

constexpr char kMagic[8] = {'S', 'R', 'G', 'C', 'A', 'C', 'H', 'E'};
constexpr uint32_t kFormatVersion = 1;
constexpr uint32_t kByteOrder = 0x01020304;

uint64_t Fnv1a(const char* data, size_t n, uint64_t h = 1469598103934665603ull) {
  for (size_t i = 0; i < n; ++i) {
    h ^= static_cast<unsigned char>(data[i]);
    h *= 1099511628211ull;
  }
  return h;
}

std::string Hex(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%a", v);
  return buf;
}

// "path size mtime" of an input file, or "path missing".
std::string FileStamp(const std::string& path) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) return path + " missing";
  std::ostringstream os;
  os << path << " " << static_cast<long long>(st.st_size) << " " << static_cast<long long>(st.st_mtim.tv_sec) << "."
     << static_cast<long long>(st.st_mtim.tv_nsec);
  return os.str();
}

// --- Binary writer / checked reader ---------------------------------------------------------------

// Plain data, written byte for byte (Eigen's fixed vectors are plain floats in memory).
template <class T>
constexpr bool kPlain = std::is_trivially_copyable_v<T> || std::is_same_v<T, Eigen::Vector3f>;

class Writer {
 public:
  template <class T>
  void Pod(const T& v) {
    static_assert(std::is_trivially_copyable_v<T>);
    buf_.append(reinterpret_cast<const char*>(&v), sizeof(T));
  }
  template <class T>
  void Array(const T* p, size_t n) {
    static_assert(kPlain<T>);
    Pod<uint64_t>(n);
    if (n) buf_.append(reinterpret_cast<const char*>(p), n * sizeof(T));
  }
  template <class T>
  void Vector(const std::vector<T>& v) {
    Array(v.data(), v.size());
  }
  void Str(const std::string& s) { Array(s.data(), s.size()); }
  std::string& buffer() { return buf_; }

 private:
  std::string buf_;
};

struct Corrupt {};  // thrown inside the reader only; Load turns it into a miss

class Reader {
 public:
  Reader(const char* p, size_t n) : p_(p), end_(p + n) {}
  template <class T>
  T Pod() {
    Need(sizeof(T));
    T v;
    std::memcpy(&v, p_, sizeof(T));
    p_ += sizeof(T);
    return v;
  }
  // A count of elements of `size` bytes that must fit in what is left (no allocation on a bad word).
  uint64_t Count(size_t size) {
    const uint64_t n = Pod<uint64_t>();
    if (size && n > static_cast<uint64_t>(end_ - p_) / size) throw Corrupt{};
    return n;
  }
  template <class T>
  void Vector(std::vector<T>* v) {
    const uint64_t n = Count(sizeof(T));
    static_assert(kPlain<T>);
    v->resize(n);
    if (n) std::memcpy(static_cast<void*>(v->data()), p_, n * sizeof(T));
    p_ += n * sizeof(T);
  }
  std::string Str() {
    const uint64_t n = Count(1);
    std::string s(p_, n);
    p_ += n;
    return s;
  }
  bool AtEnd() const { return p_ == end_; }
  const char* Here() const { return p_; }

 private:
  void Need(size_t n) {
    if (static_cast<size_t>(end_ - p_) < n) throw Corrupt{};
  }
  const char* p_;
  const char* end_;
};

static_assert(sizeof(Eigen::Vector3f) == 12 && sizeof(Rgb) == 3);

// --- Parts -----------------------------------------------------------------------------------------

void WriteBase(Writer& w, const Station& st, const StationData& d) {
  const Cloud& c = st.cloud;
  w.Vector(c.positions);
  w.Vector(c.colors);
  w.Vector(c.intensity);
  w.Vector(c.normals);
  for (int i = 0; i < 3; ++i) w.Pod<double>(c.shift[i]);
  for (int i = 0; i < 3; ++i) w.Pod<double>(d.origin[i]);
  const TextureMaps& m = d.maps;
  w.Vector(m.point_image);
  w.Vector(m.point_u);
  w.Vector(m.point_v);
  w.Pod<uint64_t>(m.coloured_points);
  std::vector<uint64_t> visible(m.visible_points.begin(), m.visible_points.end());
  w.Vector(visible);
  w.Pod<uint64_t>(m.image_maps.size());
  for (const PixelPointMap& pm : m.image_maps) {
    w.Pod<int32_t>(pm.width());
    w.Pod<int32_t>(pm.height());
    const std::vector<float>& depth = pm.depth();
    const size_t pixels = size_t(pm.width()) * pm.height();
    w.Pod<uint8_t>(depth.size() == pixels ? 1 : 0);
    // Sparse: the pixels that hold a point or a depth.
    std::vector<uint32_t> where;
    std::vector<int32_t> index;
    std::vector<float> z;
    for (size_t k = 0; k < pixels; ++k) {
      const int32_t id = pm.At(static_cast<int>(k % pm.width()), static_cast<int>(k / pm.width()));
      const float dz = depth.size() == pixels ? depth[k] : std::numeric_limits<float>::infinity();
      if (id < 0 && !(dz < std::numeric_limits<float>::infinity())) continue;
      where.push_back(static_cast<uint32_t>(k));
      index.push_back(id);
      z.push_back(dz);
    }
    w.Vector(where);
    w.Vector(index);
    w.Vector(z);
  }
}

void ReadBase(Reader& r, Cloud* c, StationData* d) {
  r.Vector(&c->positions);
  r.Vector(&c->colors);
  r.Vector(&c->intensity);
  r.Vector(&c->normals);
  const size_t n = c->positions.size();
  if (n == 0) throw Corrupt{};
  if ((!c->colors.empty() && c->colors.size() != n) || (!c->intensity.empty() && c->intensity.size() != n) ||
      (!c->normals.empty() && c->normals.size() != n))
    throw Corrupt{};
  for (int i = 0; i < 3; ++i) c->shift[i] = r.Pod<double>();
  for (int i = 0; i < 3; ++i) d->origin[i] = r.Pod<double>();
  TextureMaps& m = d->maps;
  r.Vector(&m.point_image);
  r.Vector(&m.point_u);
  r.Vector(&m.point_v);
  if (!m.point_image.empty() && (m.point_image.size() != n || m.point_u.size() != n || m.point_v.size() != n))
    throw Corrupt{};
  m.coloured_points = r.Pod<uint64_t>();
  std::vector<uint64_t> visible;
  r.Vector(&visible);
  m.visible_points.assign(visible.begin(), visible.end());
  const uint64_t maps = r.Count(8);
  m.image_maps.clear();
  m.image_maps.resize(maps);
  for (uint64_t k = 0; k < maps; ++k) {
    const int32_t width = r.Pod<int32_t>(), height = r.Pod<int32_t>();
    const bool has_depth = r.Pod<uint8_t>() != 0;
    std::vector<uint32_t> where;
    std::vector<int32_t> index;
    std::vector<float> z;
    r.Vector(&where);
    r.Vector(&index);
    r.Vector(&z);
    if (width < 0 || height < 0 || where.size() != index.size() || where.size() != z.size()) throw Corrupt{};
    const uint64_t pixels = uint64_t(width) * uint64_t(height);
    // A map is never larger than its entries allow: the image it belongs to bounds it.
    if (pixels > (uint64_t(1) << 31)) throw Corrupt{};
    PixelPointMap& pm = m.image_maps[k];
    if (has_depth) {
      pm.Reset(width, height);
    } else {
      pm = PixelPointMap(width, height);
    }
    for (size_t e = 0; e < where.size(); ++e) {
      if (where[e] >= pixels || index[e] >= static_cast<int64_t>(n) || index[e] < -1) throw Corrupt{};
      pm.At(static_cast<int>(where[e] % width), static_cast<int>(where[e] / width)) = index[e];
      if (has_depth) pm.depth()[where[e]] = z[e];
    }
  }
  for (int32_t im : m.point_image)
    if (im < -1 || im >= static_cast<int64_t>(maps)) throw Corrupt{};
}

struct PackedKeypoint {
  float x, y, size, angle, response;
  int32_t laplacian, octave;
};

void WriteFeatures(Writer& w, const StationFeatures& f) {
  w.Pod<uint64_t>(f.per_image.size());
  for (const SurfFeatures& s : f.per_image) {
    std::vector<PackedKeypoint> kp;
    kp.reserve(s.keypoints.size());
    for (const SurfKeypoint& k : s.keypoints)
      kp.push_back({k.x, k.y, k.size, k.angle, k.response, k.laplacian, k.octave});
    w.Vector(kp);
    const cv::Mat d = s.descriptors.isContinuous() ? s.descriptors : s.descriptors.clone();
    w.Pod<int32_t>(d.rows);
    w.Pod<int32_t>(d.cols);
    w.Pod<int32_t>(d.type());
    w.Array(reinterpret_cast<const float*>(d.data), d.empty() ? 0 : size_t(d.rows) * d.cols);
  }
}

void ReadFeatures(Reader& r, StationFeatures* f) {
  const uint64_t images = r.Count(8);
  f->per_image.assign(images, {});
  for (uint64_t i = 0; i < images; ++i) {
    std::vector<PackedKeypoint> kp;
    r.Vector(&kp);
    SurfFeatures& s = f->per_image[i];
    for (const PackedKeypoint& k : kp) {
      SurfKeypoint o;
      o.x = k.x;
      o.y = k.y;
      o.size = k.size;
      o.angle = k.angle;
      o.response = k.response;
      o.laplacian = k.laplacian;
      o.octave = k.octave;
      s.keypoints.push_back(o);
    }
    const int32_t rows = r.Pod<int32_t>(), cols = r.Pod<int32_t>(), type = r.Pod<int32_t>();
    std::vector<float> data;
    r.Vector(&data);
    if (rows < 0 || cols < 0) throw Corrupt{};
    if (uint64_t(rows) * uint64_t(cols) != data.size()) throw Corrupt{};
    if (rows == 0) {
      s.descriptors = cv::Mat();
      if (!kp.empty()) throw Corrupt{};
      continue;
    }
    if (type != CV_32F || static_cast<size_t>(rows) != kp.size()) throw Corrupt{};
    s.descriptors = cv::Mat(rows, cols, CV_32F);
    std::memcpy(s.descriptors.data, data.data(), data.size() * sizeof(float));
  }
}

void WriteVec3(Writer& w, const Eigen::Vector3d& v) {
  for (int i = 0; i < 3; ++i) w.Pod<double>(v[i]);
}
Eigen::Vector3d ReadVec3(Reader& r) {
  Eigen::Vector3d v;
  for (int i = 0; i < 3; ++i) v[i] = r.Pod<double>();
  return v;
}

void WritePlanes(Writer& w, const std::vector<Plane>& planes) {
  w.Pod<uint64_t>(planes.size());
  for (const Plane& p : planes) {
    w.Pod<int32_t>(p.id);
    WriteVec3(w, p.normal);
    w.Pod<double>(p.offset);
    WriteVec3(w, p.centroid);
    w.Pod<uint64_t>(p.inlier_count);
    w.Vector(p.inliers);
    w.Pod<double>(p.area_m2);
    w.Pod<double>(p.rms_m);
    w.Pod<uint64_t>(p.outline.size());
    for (const auto& q : p.outline) WriteVec3(w, q);
    for (int i = 0; i < 3; ++i) w.Pod<float>(p.mean_color[i]);
    w.Pod<uint8_t>(p.horizontal ? 1 : 0);
    w.Pod<uint8_t>(p.vertical ? 1 : 0);
  }
}

void ReadPlanes(Reader& r, size_t cloud_size, std::vector<Plane>* planes) {
  const uint64_t n = r.Count(8);
  planes->assign(n, {});
  for (uint64_t k = 0; k < n; ++k) {
    Plane& p = (*planes)[k];
    p.id = r.Pod<int32_t>();
    p.normal = ReadVec3(r);
    p.offset = r.Pod<double>();
    p.centroid = ReadVec3(r);
    p.inlier_count = r.Pod<uint64_t>();
    r.Vector(&p.inliers);
    for (uint32_t i : p.inliers)
      if (i >= cloud_size) throw Corrupt{};
    p.area_m2 = r.Pod<double>();
    p.rms_m = r.Pod<double>();
    const uint64_t outline = r.Count(24);
    p.outline.resize(outline);
    for (auto& q : p.outline) q = ReadVec3(r);
    for (int i = 0; i < 3; ++i) p.mean_color[i] = r.Pod<float>();
    p.horizontal = r.Pod<uint8_t>() != 0;
    p.vertical = r.Pod<uint8_t>() != 0;
    if (!p.normal.allFinite() || std::abs(p.normal.norm() - 1.0) > 1e-6) throw Corrupt{};
  }
}

const char* PartName(StationCache::Part part) {
  switch (part) {
    case StationCache::Part::kBase: return "base";
    case StationCache::Part::kFeatures: return "surf";
    case StationCache::Part::kPlanes: return "planes";
    case StationCache::Part::kSummary: return "summary";
  }
  return "part";
}

}  // namespace

namespace {

// True when `dir` lies inside `root` (both made absolute and normal; symbolic links resolved where they exist).
bool Inside(const std::filesystem::path& dir, const std::filesystem::path& root) {
  std::error_code ec;
  const std::filesystem::path d = std::filesystem::weakly_canonical(dir, ec);
  if (ec) return false;
  const std::filesystem::path r = std::filesystem::weakly_canonical(root, ec);
  if (ec || r.empty()) return false;
  auto di = d.begin();
  for (auto ri = r.begin(); ri != r.end(); ++ri, ++di)
    if (di == d.end() || *di != *ri) return false;
  return true;
}

}  // namespace

std::string DefaultCacheDir(const Project& project) {
  const std::filesystem::path beside = !project.path.empty()
                                           ? std::filesystem::path(project.path + ".cache")
                                           : std::filesystem::path(project.BaseDir()) / "stationreg.cache";
  // A project inside the program's installed data (the bundled sample under <prefix>/share/stationreg) or in a
  // folder we cannot write keeps its cache in the user's cache folder instead: installed files are never
  // written, whoever runs the program.
  const std::filesystem::path folder = beside.parent_path().empty() ? "." : beside.parent_path();
  const std::string resources = ResourceDir();
  const bool installed_data = !resources.empty() && Inside(folder, resources);
  if (!installed_data && ::access(folder.c_str(), W_OK) == 0) return beside.string();
  std::filesystem::path base;
  if (const char* xdg = std::getenv("XDG_CACHE_HOME"); xdg && *xdg == '/') base = xdg;
  else if (const char* home = std::getenv("HOME"); home && *home == '/') base = std::filesystem::path(home) / ".cache";
  else base = std::filesystem::temp_directory_path();
  std::error_code ec;
  const std::string absolute = std::filesystem::absolute(beside, ec).lexically_normal().string();
  char h[20];
  std::snprintf(h, sizeof h, "%08llx",
                static_cast<unsigned long long>(Fnv1a(absolute.data(), absolute.size()) & 0xffffffffull));
  return (base / "stationreg" / (beside.filename().string() + "-" + h)).string();
}

StationCache::StationCache(std::string dir) : dir_(std::move(dir)) {}

std::string StationCache::EntryPath(Part part, const std::string& station_id) const {
  // Station ids are free text: keep the safe characters, and a hash of the whole id keeps two ids
  // that differ only in the others apart.
  std::string safe;
  for (char c : station_id) safe += (std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_') ? c : '_';
  if (safe.size() > 64) safe.resize(64);
  char h[20];
  std::snprintf(h, sizeof h, "%08llx",
                static_cast<unsigned long long>(Fnv1a(station_id.data(), station_id.size()) & 0xffffffffull));
  return (std::filesystem::path(dir_) / (safe + "-" + h + "." + PartName(part) + ".bin")).string();
}

std::string StationCache::BaseKey(const Project& project, int index, const TextureOptions& texture) {
  using nlohmann::json;
  const Station& st = project.stations.at(index);
  // The station's entry as the project file states it (whatever fields it has), without what does not
  // decide the preparation (poses), with the cameras and scanner it names.
  const json root = json::parse(ProjectToJson(project));
  json station;
  for (const json& s : root.at("stations"))
    if (s.value("id", std::string()) == st.id) station = s;
  station.erase("world_from_station");
  station.erase("ground_truth");
  std::ostringstream key;
  key << "stationreg " << STATIONREG_VERSION << " station cache base\n";
  // Another build of the same version (its core code changed) prepares differently.
  key << "core sources " << STATIONREG_CORE_SOURCE_ID << "\n";
  key << "station " << station.dump() << "\n";
  std::vector<std::string> cams;
  for (const StationImage& im : st.images) cams.push_back(im.camera);
  if (st.source.kind == CloudSource::Kind::kDepth) cams.push_back(st.source.camera);
  std::sort(cams.begin(), cams.end());
  cams.erase(std::unique(cams.begin(), cams.end()), cams.end());
  for (const std::string& c : cams) {
    const json* cj = nullptr;
    if (root.contains("cameras") && root["cameras"].contains(c)) cj = &root["cameras"][c];
    key << "camera " << c << " " << (cj ? cj->dump() : std::string("?")) << "\n";
  }
  if (st.source.kind == CloudSource::Kind::kRaw) {
    const json* sj = nullptr;
    if (root.contains("scanners") && root["scanners"].contains(st.source.scanner))
      sj = &root["scanners"][st.source.scanner];
    key << "scanner " << st.source.scanner << " " << (sj ? sj->dump() : std::string("?")) << "\n";
  }
  key << "cloud file " << FileStamp(project.Resolve(st.source.path)) << "\n";
  for (const StationImage& im : st.images)
    if (!im.scan_grid) key << "image file " << FileStamp(project.Resolve(im.path)) << "\n";
  key << "texture " << Hex(texture.occlusion_abs_m) << " " << Hex(texture.occlusion_rel) << " "
      << texture.splat_radius_px << " " << Hex(texture.lookup_radius_px) << " " << texture.point_maps << "\n";
  return key.str();
}

std::string StationCache::FeaturesKey(const std::string& base_key, const SurfOptions& s) {
  std::ostringstream key;
  key << base_key << "surf " << Hex(s.hessian_threshold) << " " << s.octaves << " " << s.intervals << " " << s.upright
      << " " << s.extended << " " << s.max_keypoints << " " << Hex(s.descriptor_sigma) << "\n";
  return key.str();
}

std::string StationCache::PlanesKey(const std::string& base_key, const PlaneOptions& p) {
  std::ostringstream key;
  // "full-points refit": the plane parameters come from the full points (planes.cpp), not the voxels.
  key << base_key << "planes full-points refit " << Hex(p.voxel_m) << " " << Hex(p.distance_threshold_m) << " "
      << Hex(p.normal_angle_deg) << " " << Hex(p.normal_radius_m) << " " << Hex(p.min_area_m2) << " " << p.min_points
      << " " << Hex(p.connectivity_m) << " " << p.max_planes << " " << p.max_iterations << " " << p.seed << "\n";
  return key.str();
}

// The payload of the part's entry when it holds `key` and is sound; false (counted as a miss or a
// rejection) otherwise.
bool StationCache::ReadEntry(Part part, const std::string& key, const std::string& station_id, std::string* file,
                             size_t* payload_offset, size_t* payload_size) {
  const std::string path = EntryPath(part, station_id);
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    ++stats_.misses;
    return false;
  }
  *file = std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  try {
    Reader r(file->data(), file->size());
    char magic[8];
    for (char& c : magic) c = r.Pod<char>();
    if (std::memcmp(magic, kMagic, 8) != 0) throw Corrupt{};
    if (r.Pod<uint32_t>() != kByteOrder) throw Corrupt{};
    if (r.Pod<uint32_t>() != kFormatVersion) throw Corrupt{};
    if (r.Pod<uint32_t>() != static_cast<uint32_t>(part)) throw Corrupt{};
    if (r.Str() != key) {
      ++stats_.misses;  // an entry for other inputs or options: stale
      return false;
    }
    const uint64_t len = r.Count(1);
    // The payload is read in place; its checksum follows it, and nothing after that.
    const char* payload = r.Here();
    if (static_cast<size_t>(payload - file->data()) + len + sizeof(uint64_t) != file->size()) throw Corrupt{};
    uint64_t sum;
    std::memcpy(&sum, payload + len, sizeof sum);
    if (sum != Fnv1a(payload, len)) throw Corrupt{};
    *payload_offset = static_cast<size_t>(payload - file->data());
    *payload_size = len;
  } catch (const Corrupt&) {
    ++stats_.rejected;
    return false;
  }
  return true;
}

bool StationCache::Load(Part part, const std::string& key, Station& station, StationData& data) {
  if (part == Part::kSummary) return false;  // LoadSummary
  std::string file;
  size_t offset = 0, len = 0;
  if (!ReadEntry(part, key, station.id, &file, &offset, &len)) return false;
  try {
    Reader p(file.data() + offset, len);
    switch (part) {
      case Part::kBase: {
        Cloud cloud;
        StationData d;
        ReadBase(p, &cloud, &d);
        if (!p.AtEnd()) throw Corrupt{};
        if (d.maps.image_maps.size() != (station.images.empty() ? 0 : station.images.size())) throw Corrupt{};
        station.cloud = std::move(cloud);
        data.maps = std::move(d.maps);
        data.origin = d.origin;
        break;
      }
      case Part::kFeatures: {
        StationFeatures f;
        ReadFeatures(p, &f);
        if (!p.AtEnd() || f.per_image.size() != station.images.size()) throw Corrupt{};
        data.features = std::move(f);
        break;
      }
      case Part::kPlanes: {
        std::vector<Plane> planes;
        ReadPlanes(p, station.cloud.size(), &planes);
        if (!p.AtEnd()) throw Corrupt{};
        data.planes = std::move(planes);
        break;
      }
      case Part::kSummary: break;
    }
  } catch (const Corrupt&) {
    ++stats_.rejected;
    return false;
  }
  ++stats_.hits;
  return true;
}

bool StationCache::LoadSummary(const std::string& key, const std::string& station_id, StationSummary* summary) {
  std::string file;
  size_t offset = 0, len = 0;
  if (!ReadEntry(Part::kSummary, key, station_id, &file, &offset, &len)) return false;
  try {
    Reader p(file.data() + offset, len);
    StationSummary s;
    s.prepared = p.Pod<uint8_t>() != 0;
    for (int i = 0; i < 3; ++i) s.origin[i] = p.Pod<double>();
    s.range_m = p.Pod<double>();
    const uint64_t rows = p.Pod<uint64_t>(), cols = p.Pod<uint64_t>();
    std::vector<float> values;
    p.Vector(&values);
    if (cols > 4096 || (cols == 0 && rows != 0) || (cols != 0 && values.size() / cols != rows) ||
        values.size() != rows * cols)
      throw Corrupt{};
    s.descriptors.resize(static_cast<Eigen::Index>(rows), static_cast<Eigen::Index>(cols));
    if (!values.empty()) std::memcpy(s.descriptors.data(), values.data(), values.size() * sizeof(float));
    p.Vector(&s.plane_signature);
    if (!p.AtEnd()) throw Corrupt{};
    *summary = std::move(s);
  } catch (const Corrupt&) {
    ++stats_.rejected;
    return false;
  }
  ++stats_.hits;
  return true;
}

bool StationCache::WriteEntry(Part part, const std::string& key, const std::string& station_id,
                              const std::string& payload, std::string* why) {
  Writer head;
  for (char c : kMagic) head.Pod<char>(c);
  head.Pod<uint32_t>(kByteOrder);
  head.Pod<uint32_t>(kFormatVersion);
  head.Pod<uint32_t>(static_cast<uint32_t>(part));
  head.Str(key);
  head.Pod<uint64_t>(payload.size());
  const uint64_t sum = Fnv1a(payload.data(), payload.size());
  try {
    std::error_code ec;
    std::filesystem::create_directories(dir_, ec);
    if (ec) throw InputError(dir_ + ": cannot create the cache folder (" + ec.message() + ")");
    WriteFileAtomically(EntryPath(part, station_id), [&](std::ostream& out) {
      out.write(head.buffer().data(), static_cast<std::streamsize>(head.buffer().size()));
      out.write(payload.data(), static_cast<std::streamsize>(payload.size()));
      out.write(reinterpret_cast<const char*>(&sum), sizeof sum);
    });
  } catch (const InputError& e) {
    if (why) *why = e.what();
    return false;
  }
  ++stats_.written;
  return true;
}

bool StationCache::Store(Part part, const std::string& key, const Station& station, const StationData& data,
                         std::string* why) {
  Writer payload;
  switch (part) {
    case Part::kBase: WriteBase(payload, station, data); break;
    case Part::kFeatures: WriteFeatures(payload, data.features); break;
    case Part::kPlanes: WritePlanes(payload, data.planes); break;
    case Part::kSummary: return StoreSummary(key, station.id, SummariseStation(station, data), why);
  }
  return WriteEntry(part, key, station.id, payload.buffer(), why);
}

bool StationCache::StoreSummary(const std::string& key, const std::string& station_id, const StationSummary& summary,
                                std::string* why) {
  Writer p;
  p.Pod<uint8_t>(summary.prepared ? 1 : 0);
  for (int i = 0; i < 3; ++i) p.Pod<double>(summary.origin[i]);
  p.Pod<double>(summary.range_m);
  p.Pod<uint64_t>(static_cast<uint64_t>(summary.descriptors.rows()));
  p.Pod<uint64_t>(static_cast<uint64_t>(summary.descriptors.cols()));
  p.Array(summary.descriptors.data(), static_cast<size_t>(summary.descriptors.size()));
  p.Vector(summary.plane_signature);
  return WriteEntry(Part::kSummary, key, station_id, p.buffer(), why);
}

std::string StationCache::SummaryKey(const std::string& planes_key) { return planes_key + "summary 1\n"; }

}  // namespace stationreg
