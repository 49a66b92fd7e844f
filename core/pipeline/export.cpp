#include "core/pipeline/export.h"

#include <unistd.h>

#include <algorithm>
#include <charconv>
#include <chrono>
#include <cmath>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <limits>
#include <memory>
#include <sstream>

#include "core/common/atomic_file.h"
#include "core/common/error.h"
#include "core/common/limits.h"
#include "core/common/text.h"
#include "core/io/project_io.h"
#include "core/io/scan_files.h"
#include "core/pipeline/outputs.h"
#include "core/pipeline/voxel_dedup.h"

namespace stationreg {
namespace {

// One point as it goes to the writers: world position in double, colour, station.
struct OutPoint {
  double x, y, z;
  Rgb rgb;
  uint16_t intensity;
};

std::string Lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

template <typename T>
void Put(std::string& buf, T v) {
  char b[sizeof(T)];
  std::memcpy(b, &v, sizeof(T));
  buf.append(b, sizeof(T));
}

class Writer {
 public:
  virtual ~Writer() = default;
  virtual void Begin(std::ofstream& out) = 0;
  // A batch of points of one station.
  virtual void Write(std::ofstream& out, const std::vector<OutPoint>& pts, int station) = 0;
  virtual void Finish(std::ofstream& out, size_t count) = 0;
};

// Headers whose point count is known only at the end are written at a fixed length and rewritten
// in place; a comment line absorbs the difference.
std::string PadTo(const std::string& head_before_pad, const std::string& pad_prefix, const std::string& rest,
                  size_t length) {
  std::string s = head_before_pad + pad_prefix;
  const size_t used = s.size() + 1 + rest.size();
  if (used < length) s.append(length - used, ' ');
  s += "\n";
  s += rest;
  return s;
}

// A binary writer whose header (Header(count, length), `length` bytes long once known) is written first
// with no points and rewritten in place with their count at the end.
class FixedHeaderWriter : public Writer {
 public:
  explicit FixedHeaderWriter(bool use_double) : double_(use_double) {}
  void Begin(std::ofstream& out) override {
    header_length_ = Header(0, 0).size() + 32;
    const std::string h = Header(0, header_length_);
    out.write(h.data(), static_cast<std::streamsize>(h.size()));
  }
  void Finish(std::ofstream& out, size_t count) override {
    const std::string h = Header(count, header_length_);
    if (h.size() != header_length_) throw std::logic_error("merged cloud header length changed");
    out.seekp(0);
    out.write(h.data(), static_cast<std::streamsize>(h.size()));
  }

 protected:
  virtual std::string Header(size_t count, size_t length) const = 0;
  // The point's position as the header declares it: three doubles or three floats.
  void PutPosition(std::string& buf, const OutPoint& p) const {
    if (double_) {
      Put(buf, p.x);
      Put(buf, p.y);
      Put(buf, p.z);
    } else {
      Put(buf, static_cast<float>(p.x));
      Put(buf, static_cast<float>(p.y));
      Put(buf, static_cast<float>(p.z));
    }
  }
  bool double_ = false;

 private:
  size_t header_length_ = 0;
};

class PlyWriter : public FixedHeaderWriter {
 public:
  PlyWriter(const std::vector<ExportStation>& stations, bool use_double)
      : FixedHeaderWriter(use_double), stations_(stations) {
    int max_index = 0;
    for (const auto& s : stations) max_index = std::max(max_index, s.index);
    ushort_ = max_index > 255;
  }
  void Write(std::ofstream& out, const std::vector<OutPoint>& pts, int station) override {
    std::string buf;
    buf.reserve(pts.size() * (double_ ? 29 : 17));
    for (const OutPoint& p : pts) {
      PutPosition(buf, p);
      buf.append(reinterpret_cast<const char*>(p.rgb.data()), 3);
      if (ushort_) Put(buf, static_cast<uint16_t>(station));
      else Put(buf, static_cast<uint8_t>(station));
    }
    out.write(buf.data(), static_cast<std::streamsize>(buf.size()));
  }

 private:
  std::string Header(size_t count, size_t length) const override {
    std::ostringstream a;
    a << "ply\nformat binary_little_endian 1.0\ncomment StationReg merged cloud, world frame, metres\n";
    // Ids are printable text from the project; escaped again so that no byte can end the comment line.
    for (const auto& s : stations_) a << "comment station " << s.index << " " << Printable(s.id, 1000) << "\n";
    std::ostringstream b;
    const char* t = double_ ? "double" : "float";
    b << "element vertex " << count << "\nproperty " << t << " x\nproperty " << t << " y\nproperty " << t
      << " z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nproperty "
      << (ushort_ ? "ushort" : "uchar") << " station\nend_header\n";
    return PadTo(a.str(), "comment", b.str(), length);
  }
  const std::vector<ExportStation>& stations_;
  bool ushort_ = false;
};

class PcdWriter : public FixedHeaderWriter {
 public:
  explicit PcdWriter(bool use_double) : FixedHeaderWriter(use_double) {}
  void Write(std::ofstream& out, const std::vector<OutPoint>& pts, int station) override {
    std::string buf;
    buf.reserve(pts.size() * (double_ ? 30 : 18));
    for (const OutPoint& p : pts) {
      PutPosition(buf, p);
      const uint32_t packed = (uint32_t(p.rgb[0]) << 16) | (uint32_t(p.rgb[1]) << 8) | uint32_t(p.rgb[2]);
      Put(buf, packed);
      Put(buf, static_cast<uint16_t>(station));
    }
    out.write(buf.data(), static_cast<std::streamsize>(buf.size()));
  }

 private:
  std::string Header(size_t count, size_t length) const override {
    std::ostringstream b;
    b << "VERSION 0.7\nFIELDS x y z rgb station\nSIZE " << (double_ ? "8 8 8" : "4 4 4")
      << " 4 2\nTYPE F F F F U\nCOUNT 1 1 1 1 1\nWIDTH " << count << "\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS "
      << count << "\nDATA binary\n";
    return PadTo("", "# .PCD v0.7 - Point Cloud Data file format (StationReg merged cloud)", b.str(), length);
  }
};

class XyzWriter : public Writer {
 public:
  void Begin(std::ofstream&) override {}
  void Write(std::ofstream& out, const std::vector<OutPoint>& pts, int) override {
    std::string buf;
    buf.reserve(pts.size() * 40);
    char tmp[64];
    for (const OutPoint& p : pts) {
      for (double v : {p.x, p.y, p.z}) {
        auto r = std::to_chars(tmp, tmp + sizeof(tmp), v, std::chars_format::fixed, 4);
        buf.append(tmp, r.ptr);
        buf += ' ';
      }
      for (int c = 0; c < 3; ++c) {
        auto r = std::to_chars(tmp, tmp + sizeof(tmp), static_cast<int>(p.rgb[c]));
        buf.append(tmp, r.ptr);
        buf += c < 2 ? ' ' : '\n';
      }
    }
    out.write(buf.data(), static_cast<std::streamsize>(buf.size()));
  }
  void Finish(std::ofstream&, size_t) override {}
};

// LAS 1.4, point data record format 7 (36 bytes: xyz, intensity, returns, flags, class, user data,
// scan angle, point source, GPS time, RGB).
class LasWriter : public Writer {
 public:
  LasWriter(const Vec3& offset, const std::string& path) : offset_(offset), path_(path) {
    lo_ = Vec3::Constant(std::numeric_limits<double>::infinity());
    hi_ = -lo_;
  }
  static constexpr double kScale = 0.001;
  static constexpr uint16_t kHeaderSize = 375;
  static constexpr uint16_t kRecordLength = 36;

  void Begin(std::ofstream& out) override {
    const std::string h = Header(0);
    out.write(h.data(), static_cast<std::streamsize>(h.size()));
  }
  void Write(std::ofstream& out, const std::vector<OutPoint>& pts, int station) override {
    std::string buf;
    buf.reserve(pts.size() * kRecordLength);
    for (const OutPoint& p : pts) {
      const double v[3] = {p.x, p.y, p.z};
      int32_t q[3];
      for (int k = 0; k < 3; ++k) {
        const double s = std::round((v[k] - offset_[k]) / kScale);
        if (!(std::abs(s) < 2147483647.0)) {
          throw InputError(path_ +
                           ": a point lies more than 2147 km from the LAS file's offset (scale 1 mm); use PLY or PCD");
        }
        q[k] = static_cast<int32_t>(s);
        const double back = q[k] * kScale + offset_[k];
        lo_[k] = std::min(lo_[k], back);
        hi_[k] = std::max(hi_[k], back);
      }
      Put(buf, q[0]);
      Put(buf, q[1]);
      Put(buf, q[2]);
      Put(buf, p.intensity);
      Put(buf, static_cast<uint8_t>(0x11));      // return 1 of 1
      Put(buf, static_cast<uint8_t>(0));         // classification flags, channel, scan direction, edge
      Put(buf, static_cast<uint8_t>(0));         // classification: created, never classified
      Put(buf, static_cast<uint8_t>(0));         // user data
      Put(buf, static_cast<int16_t>(0));         // scan angle
      Put(buf, static_cast<uint16_t>(station));  // point source ID
      Put(buf, 0.0);                             // GPS time
      for (int c = 0; c < 3; ++c) Put(buf, static_cast<uint16_t>(p.rgb[c] * 257));
    }
    out.write(buf.data(), static_cast<std::streamsize>(buf.size()));
  }
  void Finish(std::ofstream& out, size_t count) override {
    const std::string h = Header(count);
    out.seekp(0);
    out.write(h.data(), static_cast<std::streamsize>(h.size()));
  }

 private:
  std::string Header(uint64_t count) const {
    std::string h;
    h.append("LASF", 4);
    Put(h, static_cast<uint16_t>(0));   // file source ID
    Put(h, static_cast<uint16_t>(16));  // global encoding: WKT (required for formats 6-10)
    h.append(16, '\0');                 // project GUID
    Put(h, static_cast<uint8_t>(1));
    Put(h, static_cast<uint8_t>(4));
    auto fixed = [&](const std::string& s, size_t n) {
      std::string f = s.substr(0, n);
      f.resize(n, '\0');
      h += f;
    };
    fixed("StationReg merge", 32);
    fixed(std::string("StationReg ") + STATIONREG_VERSION, 32);
    const std::time_t now = std::time(nullptr);
    std::tm tm{};
    gmtime_r(&now, &tm);
    Put(h, static_cast<uint16_t>(tm.tm_yday + 1));
    Put(h, static_cast<uint16_t>(tm.tm_year + 1900));
    Put(h, kHeaderSize);
    Put(h, static_cast<uint32_t>(kHeaderSize));  // offset to point data (no VLRs)
    Put(h, static_cast<uint32_t>(0));            // number of VLRs
    Put(h, static_cast<uint8_t>(7));
    Put(h, kRecordLength);
    Put(h, static_cast<uint32_t>(0));  // legacy point count: 0 for formats 6-10
    for (int i = 0; i < 5; ++i) Put(h, static_cast<uint32_t>(0));
    for (int i = 0; i < 3; ++i) Put(h, kScale);
    for (int i = 0; i < 3; ++i) Put(h, offset_[i]);
    const bool any = count > 0;
    for (int i = 0; i < 3; ++i) {
      Put(h, any ? hi_[i] : 0.0);
      Put(h, any ? lo_[i] : 0.0);
    }
    Put(h, static_cast<uint64_t>(0));  // start of waveform data
    Put(h, static_cast<uint64_t>(0));  // start of first EVLR
    Put(h, static_cast<uint32_t>(0));  // number of EVLRs
    Put(h, count);
    Put(h, count);  // all points are first returns
    for (int i = 1; i < 15; ++i) Put(h, static_cast<uint64_t>(0));
    if (h.size() != kHeaderSize) throw std::logic_error("LAS header size");
    return h;
  }
  Vec3 offset_, lo_, hi_;
  std::string path_;
};

uint64_t VoxelKey(const Eigen::Vector3d& p, double voxel) {
  constexpr int64_t kHalf = int64_t(1) << 20;
  uint64_t key = 0;
  for (int k = 0; k < 3; ++k) {
    const double c = std::floor(p[k] / voxel);
    if (!(c >= -kHalf && c < kHalf)) {
      throw InputError("export --voxel: the site spans more than 2^21 voxels along an axis; use a larger voxel");
    }
    key = (key << 21) | static_cast<uint64_t>(static_cast<int64_t>(c) + kHalf);
  }
  return key;
}

void FreeCloud(Cloud& c) { c = Cloud(); }

// `first_shift`: the first station's cloud shift. Georeferenced clouds are held minus such a shift
// while their poses may be identity, so the stations' places are their translations plus their
// rotated shift (the first station's shift is taken for all: the clouds of one site share it).
std::unique_ptr<Writer> MakeWriter(MergedFormat f, const std::vector<ExportStation>& stations, const std::string& path,
                                   const Vec3& first_shift) {
  auto place = [&](const ExportStation& s) -> Vec3 {
    return s.world_from_station.topRightCorner<3, 1>() + s.world_from_station.topLeftCorner<3, 3>() * first_shift;
  };
  double far = 0;
  for (const auto& s : stations) far = std::max(far, place(s).cwiseAbs().maxCoeff());
  // Floats keep millimetres to kSinglePrecisionLimitM from the origin; beyond half of it (room for the
  // scans' reach around their stations) the coordinates are doubles.
  const bool use_double = far > 0.5 * kSinglePrecisionLimitM;
  switch (f) {
    case MergedFormat::kPly: return std::make_unique<PlyWriter>(stations, use_double);
    case MergedFormat::kPcd: return std::make_unique<PcdWriter>(use_double);
    case MergedFormat::kXyz: return std::make_unique<XyzWriter>();
    case MergedFormat::kLas: {
      // The offset is the middle of the stations' positions (whole km); 32-bit millimetres reach 2147 km
      // from it, so stations further apart than that (less a 100 km reach of their clouds) are refused here.
      Vec3 lo = Vec3::Constant(std::numeric_limits<double>::infinity()), hi = -lo;
      for (const auto& s : stations) {
        lo = lo.cwiseMin(place(s));
        hi = hi.cwiseMax(place(s));
      }
      Vec3 offset = Vec3::Zero();
      for (int k = 0; k < 3 && !stations.empty(); ++k) offset[k] = std::round((lo[k] + hi[k]) / 2000.0) * 1000.0;
      if (!stations.empty() && (hi - lo).maxCoeff() / 2 > 2047e3) {
        throw InputError(path +
                         ": the stations lie more than 4000 km apart, beyond what LAS with a 1 mm scale holds; "
                         "use PLY or PCD");
      }
      return std::make_unique<LasWriter>(offset, path);
    }
  }
  throw std::logic_error("unknown format");
}

std::string Num(double v) {
  char b[64];
  std::snprintf(b, sizeof(b), "%.12g", v);
  return b;
}

}  // namespace

void ExportOptions::Check() const {
  if (!(voxel_m >= 0) || !std::isfinite(voxel_m)) throw InputError("export: --voxel must be >= 0 metres");
  texture.Check();
}

MergedFormat MergedFormatFor(const std::string& path) {
  const std::string ext = Lower(std::filesystem::path(path).extension().string());
  if (ext == ".ply") return MergedFormat::kPly;
  if (ext == ".pcd") return MergedFormat::kPcd;
  if (ext == ".xyz" || ext == ".txt") return MergedFormat::kXyz;
  if (ext == ".las") return MergedFormat::kLas;
  throw InputError(path + ": unknown output format '" + ext + "' (use .ply, .pcd, .xyz or .las)");
}

std::string MatrixPathFor(const std::string& out_path, const std::string& station_id) {
  std::filesystem::path p(out_path);
  std::string safe;
  for (char c : station_id)
    safe += (std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_' || c == '.') ? c : '_';
  return (p.parent_path() / (p.stem().string() + "." + safe + ".txt")).string();
}

void WriteMatrixText(const std::string& path, const Mat4& m) {
  WriteFileAtomically(path, [&](std::ostream& out) {
    for (int r = 0; r < 4; ++r) {
      for (int c = 0; c < 4; ++c) out << (c ? " " : "") << Num(m(r, c));
      out << "\n";
    }
  });
}

Vec3 StationOrigin(const Station& station) {
  if (station.source.kind == CloudSource::Kind::kDepth && station.source.station_from_camera)
    return station.source.station_from_camera->topRightCorner<3, 1>();
  return Vec3::Zero();
}

ExportStats ExportStations(const std::vector<ExportStation>& stations, const StationCloudLoader& loader,
                           const std::string& out_path, const ExportOptions& options, JobControl* job) {
  options.Check();
  const MergedFormat format = MergedFormatFor(out_path);
  if (stations.empty()) throw InputError(out_path + ": no station to export");
  for (const ExportStation& s : stations) {
    if (!s.world_from_station.allFinite() ||
        s.world_from_station.topRightCorner<3, 1>().cwiseAbs().maxCoeff() > kMaxCoordinateM) {
      throw InputError(out_path + ": station '" + s.id +
                       "': world_from_station is not finite or its translation is "
                       "beyond 9e12 m, where a double no longer keeps millimetres");
    }
  }
  // The first station is read before the writer is made: its shift tells where the site lies.
  Cloud first_cloud = loader(stations[0].index, true);
  const std::unique_ptr<Writer> writer = MakeWriter(format, stations, out_path, first_cloud.shift);
  ExportStats stats;
  stats.per_station_written.assign(stations.size(), 0);
  const size_t n_st = stations.size();
  const bool dedup = options.voxel_m > 0;
  const double passes = dedup ? 2.0 : 1.0;

  // First pass of de-duplication: per voxel, the point closest to its own scanner (ties: the earlier
  // point in station order). Points are numbered across stations (station offset + index).
  std::vector<uint64_t> offset(n_st + 1, 0);
  std::vector<bool> keep;
  Vec3 key_origin = Vec3::Zero();
  if (dedup) {
    const std::filesystem::path op(out_path);
    const std::string scratch =
        (op.parent_path() / ("." + op.filename().string() + ".voxels" + std::to_string(::getpid()))).string();
    VoxelDeduplicator winners(scratch, out_path);
    for (size_t s = 0; s < n_st; ++s) {
      ReportProgress(job, s / (passes * n_st), "export: voxels of " + stations[s].id);
      Cloud c = loader(stations[s].index, false);
      offset[s + 1] = offset[s] + c.size();
      if (offset[s + 1] > std::numeric_limits<uint32_t>::max())
        throw InputError("export --voxel: more than 4294967295 points in all; export without --voxel");
      const Mat4& W = stations[s].world_from_station;
      const Mat3 R = W.topLeftCorner<3, 3>();
      // The cloud is held minus its shift; voxel keys count from the first station's place, so that
      // a georeferenced site keeps its voxels within the key's range.
      const Vec3 t = W.topRightCorner<3, 1>() + R * c.shift;
      if (s == 0) key_origin = t.array().round().matrix();
      const uint32_t first = static_cast<uint32_t>(offset[s]);
      for (size_t i = 0; i < c.size(); ++i) {
        const Vec3 p = c.positions[i].cast<double>();
        const float d = static_cast<float>((p + c.shift - stations[s].origin).norm());
        winners.Offer(VoxelKey(R * p + (t - key_origin), options.voxel_m), d, first + static_cast<uint32_t>(i));
      }
    }
    ReportProgress(job, n_st / (passes * n_st), "export: voxel winners");
    keep = winners.Winners(offset[n_st], job);
  }

  WriteFileAtomicallyByName(out_path, [&](const std::string& tmp) {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw InputError(out_path + ": cannot write file (" + std::strerror(errno) + ")");
    writer->Begin(out);
    size_t total = 0;
    std::vector<OutPoint> batch;
    constexpr size_t kBatch = 1 << 16;
    batch.reserve(kBatch);
    for (size_t s = 0; s < n_st; ++s) {
      const ExportStation& st = stations[s];
      ReportProgress(job, ((dedup ? 1.0 : 0.0) * n_st + s) / (passes * n_st), "export: " + st.id);
      Cloud c = s == 0 ? std::move(first_cloud) : loader(st.index, true);
      const size_t first = offset[s];
      if (dedup && c.size() != offset[s + 1] - first) {
        throw InputError(st.id + ": the cloud changed while exporting (" + std::to_string(offset[s + 1] - first) +
                         " then " + std::to_string(c.size()) + " points)");
      }
      stats.points_read += c.size();
      const Mat3 R = st.world_from_station.topLeftCorner<3, 3>();
      // The file's coordinates are positions + shift: the shift is added back in double.
      const Vec3 t = st.world_from_station.topRightCorner<3, 1>() + R * c.shift;
      float imax = 0;
      for (float v : c.intensity) imax = std::max(imax, v);
      // Intensities in [0, 1] are spread over the 16-bit range; larger ones are taken as counts.
      const float iscale = imax <= 1.0f ? 65535.0f : 1.0f;
      size_t written = 0;
      for (size_t i = 0; i < c.size(); ++i) {
        if (dedup && !keep[first + i]) continue;
        const Vec3 p = R * c.positions[i].cast<double>() + t;
        OutPoint o;
        o.x = p.x();
        o.y = p.y();
        o.z = p.z();
        o.rgb = c.HasColors() ? c.colors[i] : Rgb{128, 128, 128};
        o.intensity = c.HasIntensity()
                          ? static_cast<uint16_t>(std::clamp(std::round(c.intensity[i] * iscale), 0.0f, 65535.0f))
                          : 0;
        batch.push_back(o);
        if (batch.size() == kBatch) {
          writer->Write(out, batch, st.index);
          batch.clear();
          CheckCancel(job);
        }
        ++written;
      }
      if (!batch.empty()) writer->Write(out, batch, st.index);
      batch.clear();
      FreeCloud(c);
      stats.per_station_written[s] = written;
      total += written;
      if (!out) throw InputError(out_path + ": write failed (disk full or I/O error)");
    }
    writer->Finish(out, total);
    out.flush();
    if (!out) throw InputError(out_path + ": write failed (disk full or I/O error)");
    // A cancelled export never replaces the earlier file, however late the cancel came.
    CheckCancel(job);
    stats.points_written = total;
  });
  stats.merged_bytes_in_memory = stats.points_written * (sizeof(Eigen::Vector3f) + sizeof(Rgb));
  if (options.write_matrices) {
    for (const ExportStation& st : stations) {
      const std::string mp = MatrixPathFor(out_path, st.id);
      WriteMatrixText(mp, st.world_from_station);
      stats.matrix_files.push_back(mp);
    }
  }
  ReportProgress(job, 1.0, "export: done");
  return stats;
}

ExportStats ExportMergedCloud(const Project& project, const ProjectResult& result, const std::string& out_path,
                              const ExportOptions& options, JobControl* job) {
  options.Check();
  CheckOutputs(ProjectInputFiles(project), MergedCloudOutputFiles(out_path, project, options.write_matrices));
  for (const auto& [id, sr] : result.stations) {
    if (project.FindStation(id) < 0) {
      throw InputError("the result names station '" + id + "', which is not in the project " + project.path +
                       ": is it the result of another project?");
    }
  }
  std::vector<ExportStation> stations;
  std::vector<std::string> skipped;
  for (size_t i = 0; i < project.stations.size(); ++i) {
    const Station& s = project.stations[i];
    auto it = result.stations.find(s.id);
    if (it == result.stations.end()) {
      skipped.push_back(s.id + ": not in the result");
      continue;
    }
    if (it->second.status == StationStatus::kUnregistered || !it->second.world_from_station) {
      skipped.push_back(s.id + ": unregistered" + (it->second.reason.empty() ? "" : " (" + it->second.reason + ")"));
      continue;
    }
    ExportStation e;
    e.index = static_cast<int>(i);
    e.id = s.id;
    e.world_from_station = *it->second.world_from_station;
    e.origin = StationOrigin(s);
    stations.push_back(e);
  }
  if (stations.empty()) throw InputError(out_path + ": the result registers no station of " + project.path);
  StationCloudLoader loader = [&](int index, bool colour) {
    Station st = project.stations[index];  // a copy: the data is freed when it goes out of scope
    LoadStationData(project, st, nullptr);
    if (colour && !st.images.empty()) ColourStation(project, st, options.texture, nullptr);
    Cloud c = std::move(st.cloud);
    c.normals.clear();
    c.normals.shrink_to_fit();
    return c;
  };
  ExportStats stats = ExportStations(stations, loader, out_path, options, job);
  stats.skipped = skipped;
  return stats;
}

}  // namespace stationreg
