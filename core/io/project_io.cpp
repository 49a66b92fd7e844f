#include "core/io/project_io.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <set>
#include <sstream>

#include "core/common/atomic_file.h"
#include "core/common/error.h"
#include "core/common/json_text.h"
#include "core/common/limits.h"
#include "core/common/paths.h"
#include "core/common/text.h"
#include "core/io/cloud_io.h"
#include "core/io/image_check.h"
#include "core/io/options_json.h"
#include "core/io/scan_files.h"
#include "core/station/texture.h"

namespace stationreg {
namespace {

using json = nlohmann::json;
using ordered_json = nlohmann::ordered_json;

// Real data poses are not exactly orthonormal (7-Scenes deviates up to 4e-4), so rigidity is
// checked with a tolerance well above that and well below any real scale or shear.
constexpr double kRigidTolerance = 1e-3;

// Reads one JSON document and reports every problem as "<file>: <key>: <problem>".
class Reader {
 public:
  explicit Reader(std::string file) : file_(std::move(file)) {}

  [[noreturn]] void Fail(const std::string& key, const std::string& problem) const {
    throw InputError(file_ + ": " + (key.empty() ? std::string() : Printable(key, 200) + ": ") +
                     Printable(problem, 400));
  }

  static std::string TypeName(const json& j) {
    if (j.is_null()) return "null";
    if (j.is_boolean()) return "a boolean";
    if (j.is_number()) return "a number";
    if (j.is_string()) return "a string";
    if (j.is_array()) return "an array";
    return "an object";
  }

  const json& Object(const json& j, const std::string& key) const {
    if (!j.is_object()) Fail(key, "must be an object, not " + TypeName(j));
    return j;
  }
  const json& Array(const json& j, const std::string& key) const {
    if (!j.is_array()) Fail(key, "must be an array, not " + TypeName(j));
    return j;
  }
  std::string String(const json& j, const std::string& key) const {
    if (!j.is_string()) Fail(key, "must be a string, not " + TypeName(j));
    return j.get<std::string>();
  }
  std::string NonEmptyString(const json& j, const std::string& key) const {
    std::string s = String(j, key);
    if (s.empty()) Fail(key, "must not be empty");
    return Checked(s, key);
  }
  // Ids, names and paths reach messages and file headers (PLY comments, the report): printable text only.
  const std::string& Checked(const std::string& s, const std::string& key) const {
    if (!IsPrintableText(s)) Fail(key, "'" + s + "' is not printable text (control characters or invalid UTF-8)");
    return s;
  }
  double Number(const json& j, const std::string& key) const {
    if (!j.is_number()) Fail(key, "must be a number, not " + TypeName(j));
    const double v = j.get<double>();
    if (!std::isfinite(v)) Fail(key, "must be finite");
    return v;
  }
  long Integer(const json& j, const std::string& key) const {
    const double v = Number(j, key);
    if (v != std::floor(v) || std::abs(v) > 2e9) Fail(key, "must be an integer");
    return static_cast<long>(v);
  }
  Mat4 Matrix(const json& j, const std::string& key) const {
    if (!j.is_array() || j.size() != 16) {
      Fail(key, "must be an array of 16 numbers (a 4x4 row-major matrix)");
    }
    std::vector<double> v(16);
    for (size_t i = 0; i < 16; ++i) v[i] = Number(j[i], key + "[" + std::to_string(i) + "]");
    const Mat4 m = Mat4FromRowMajor(v);
    if (!IsRigid(m, kRigidTolerance)) {
      const Mat3 R = m.topLeftCorner<3, 3>();
      std::ostringstream why;
      why << "is not a rigid transform (";
      if (std::abs(m(3, 0)) > 1e-12 || std::abs(m(3, 1)) > 1e-12 || std::abs(m(3, 2)) > 1e-12 ||
          std::abs(m(3, 3) - 1.0) > 1e-12) {
        why << "last row must be 0 0 0 1";
      } else {
        why << "rotation part deviates from orthonormal by "
            << (R.transpose() * R - Mat3::Identity()).cwiseAbs().maxCoeff() << ", determinant " << R.determinant()
            << "; tolerance " << kRigidTolerance;
      }
      why << ")";
      Fail(key, why.str());
    }
    if (m.topRightCorner<3, 1>().cwiseAbs().maxCoeff() > kMaxCoordinateM) {
      Fail(key, "the translation is beyond 9e12 m, where a double no longer keeps millimetres");
    }
    return m;
  }
  // Returns the member or nullptr when absent.
  static const json* Find(const json& obj, const char* name) {
    auto it = obj.find(name);
    return it == obj.end() ? nullptr : &*it;
  }
  const json& Required(const json& obj, const char* name, const std::string& key) const {
    const json* v = Find(obj, name);
    if (!v) Fail(key, std::string("missing required key '") + name + "'");
    return *v;
  }

 private:
  std::string file_;
};

Camera ParseCamera(const Reader& r, const json& j, const std::string& id, const std::string& key) {
  r.Object(j, key);
  std::string m = "pinhole";
  if (const json* model = Reader::Find(j, "model")) m = r.String(*model, key + ".model");
  const int width = static_cast<int>(r.Integer(r.Required(j, "width", key), key + ".width"));
  const int height = static_cast<int>(r.Integer(r.Required(j, "height", key), key + ".height"));
  if (width <= 0 || height <= 0) r.Fail(key, "width and height must be positive");
  auto positive = [&](const char* name) {
    const double v = r.Number(r.Required(j, name, key), key + "." + name);
    if (!(v > 0)) r.Fail(key + "." + name, "must be positive");
    return v;
  };
  if (m == "spherical") {
    SphericalCamera c;
    c.width = width;
    c.height = height;
    c.pixel_width = positive("pixel_width");
    c.pixel_height = positive("pixel_height");
    Camera cam(c, id);
    try {
      cam.Check();
    } catch (const InputError& e) {
      r.Fail(key, e.what());
    }
    return cam;
  }
  if (m == "cylindrical") {
    CylindricalCamera c;
    c.width = width;
    c.height = height;
    c.pixel_width = positive("pixel_width");
    c.pixel_height = positive("pixel_height");
    c.radius = positive("radius");
    c.principal_point_y = r.Number(r.Required(j, "principal_point_y", key), key + ".principal_point_y");
    Camera cam(c, id);
    try {
      cam.Check();
    } catch (const InputError& e) {
      r.Fail(key, e.what());
    }
    return cam;
  }
  if (m != "pinhole")
    r.Fail(key + ".model", "unknown camera model '" + m + "' (supported: pinhole, spherical, cylindrical)");
  PinholeCamera c;
  c.id = id;
  c.width = width;
  c.height = height;
  c.fx = r.Number(r.Required(j, "fx", key), key + ".fx");
  c.fy = r.Number(r.Required(j, "fy", key), key + ".fy");
  c.cx = r.Number(r.Required(j, "cx", key), key + ".cx");
  c.cy = r.Number(r.Required(j, "cy", key), key + ".cy");
  if (const json* d = Reader::Find(j, "distortion")) {
    r.Array(*d, key + ".distortion");
    if (d->size() > 5) {
      r.Fail(key + ".distortion",
             "has " + std::to_string(d->size()) + " coefficients; the model takes up to 5 (k1, k2, p1, p2, k3)");
    }
    for (size_t i = 0; i < d->size(); ++i) {
      c.distortion[i] = r.Number((*d)[i], key + ".distortion[" + std::to_string(i) + "]");
    }
  }
  if (!(c.fx > 0) || !(c.fy > 0)) r.Fail(key, "fx and fy must be positive");
  return c;
}

HybridScanner ParseScanner(const Reader& r, const json& j, const std::string& id, const std::string& key) {
  r.Object(j, key);
  HybridScanner s;
  s.id = id;
  const std::string model = r.String(r.Required(j, "model", key), key + ".model");
  if (model != "hybrid-line") {
    r.Fail(key + ".model", "unknown scanner model '" + model + "' (supported: hybrid-line)");
  }
  const json& lines = r.Array(r.Required(j, "lines", key), key + ".lines");
  if (lines.empty()) r.Fail(key + ".lines", "must list at least one line scanner");
  for (size_t i = 0; i < lines.size(); ++i) {
    const std::string lk = key + ".lines[" + std::to_string(i) + "]";
    r.Object(lines[i], lk);
    LineScannerMount m;
    m.d1 = r.Number(r.Required(lines[i], "d1", lk), lk + ".d1");
    m.d3 = r.Number(r.Required(lines[i], "d3", lk), lk + ".d3");
    m.r2 = r.Number(r.Required(lines[i], "r2", lk), lk + ".r2");
    s.lines.push_back(m);
  }
  return s;
}

CloudSource ParseCloud(const Reader& r, const json& j, const Project& p, const std::string& key) {
  r.Object(j, key);
  CloudSource c;
  const json* path = Reader::Find(j, "path");
  const json* raw = Reader::Find(j, "raw");
  const json* depth = Reader::Find(j, "depth");
  const int kinds = (path ? 1 : 0) + (raw ? 1 : 0) + (depth ? 1 : 0);
  if (kinds != 1) {
    r.Fail(key,
           kinds == 0 ? "needs one of 'path', 'raw' or 'depth'" : "must have only one of 'path', 'raw' and 'depth'");
  }
  if (path) {
    c.kind = CloudSource::Kind::kFile;
    c.path = r.NonEmptyString(*path, key + ".path");
    if (const json* scan = Reader::Find(j, "scan")) {
      const long n = r.Integer(*scan, key + ".scan");
      if (n < 0) r.Fail(key + ".scan", "must be 0 or more (the scan's index in the file)");
      c.scan = static_cast<int>(n);
    }
  } else if (raw) {
    c.kind = CloudSource::Kind::kRaw;
    c.path = r.NonEmptyString(*raw, key + ".raw");
    c.scanner = r.NonEmptyString(r.Required(j, "scanner", key), key + ".scanner");
    if (!p.scanners.count(c.scanner)) r.Fail(key + ".scanner", "unknown scanner '" + c.scanner + "'");
  } else {
    c.kind = CloudSource::Kind::kDepth;
    c.path = r.NonEmptyString(*depth, key + ".depth");
    c.camera = r.NonEmptyString(r.Required(j, "camera", key), key + ".camera");
    if (!p.cameras.count(c.camera)) r.Fail(key + ".camera", "unknown camera '" + c.camera + "'");
    if (const json* s = Reader::Find(j, "depth_scale")) {
      c.depth_scale = r.Number(*s, key + ".depth_scale");
      if (!(c.depth_scale > 0)) r.Fail(key + ".depth_scale", "must be positive");
    }
    if (const json* m = Reader::Find(j, "max_depth")) {
      c.max_depth = r.Number(*m, key + ".max_depth");
      if (c.max_depth < 0) r.Fail(key + ".max_depth", "must be 0 (no limit) or positive");
    }
    if (const json* t = Reader::Find(j, "station_from_camera")) {
      c.station_from_camera = r.Matrix(*t, key + ".station_from_camera");
    }
  }
  return c;
}

Station ParseStation(const Reader& r, const json& j, const Project& p, const std::string& key) {
  r.Object(j, key);
  Station s;
  s.id = r.NonEmptyString(r.Required(j, "id", key), key + ".id");
  s.source = ParseCloud(r, r.Required(j, "cloud", key), p, key + ".cloud");
  if (const json* imgs = Reader::Find(j, "images")) {
    r.Array(*imgs, key + ".images");
    for (size_t i = 0; i < imgs->size(); ++i) {
      const std::string ik = key + ".images[" + std::to_string(i) + "]";
      const json& ij = (*imgs)[i];
      r.Object(ij, ik);
      StationImage im;
      if (const json* g = Reader::Find(ij, "scan_grid")) {
        if (!g->is_boolean()) r.Fail(ik + ".scan_grid", "must be true or false, not " + Reader::TypeName(*g));
        im.scan_grid = g->get<bool>();
      }
      if (im.scan_grid) {
        if (s.source.kind != CloudSource::Kind::kFile) {
          r.Fail(ik + ".scan_grid", "needs a cloud read from a scan file (PTX, E57) with a row/column grid");
        }
        if (Reader::Find(ij, "path") || Reader::Find(ij, "camera")) {
          r.Fail(ik, "a scan_grid image has no 'path' or 'camera': the scan's grid is the image");
        }
        s.images.push_back(std::move(im));
        continue;
      }
      im.path = r.NonEmptyString(r.Required(ij, "path", ik), ik + ".path");
      im.camera = r.NonEmptyString(r.Required(ij, "camera", ik), ik + ".camera");
      if (!p.cameras.count(im.camera)) r.Fail(ik + ".camera", "unknown camera '" + im.camera + "'");
      if (const json* t = Reader::Find(ij, "station_from_camera")) {
        im.station_from_camera = r.Matrix(*t, ik + ".station_from_camera");
      }
      s.images.push_back(std::move(im));
    }
  }
  if (const json* w = Reader::Find(j, "world_from_station")) {
    s.world_from_station = r.Matrix(*w, key + ".world_from_station");
    if (const json* src = Reader::Find(j, "world_from_station_source")) {
      const std::string v = r.String(*src, key + ".world_from_station_source");
      if (v != "file" && v != "project") {
        r.Fail(key + ".world_from_station_source",
               "must be 'file' (the scan file's pose) or 'project', not '" + v + "'");
      }
      s.pose_from_file = v == "file";
    }
  }
  if (const json* gt = Reader::Find(j, "ground_truth")) {
    r.Object(*gt, key + ".ground_truth");
    s.ground_truth_world_from_station = r.Matrix(r.Required(*gt, "world_from_station", key + ".ground_truth"),
                                                 key + ".ground_truth.world_from_station");
  }
  if (const json* rn = Reader::Find(j, "range_noise")) {
    // The scanner's specified range noise: sigma(r) = sigma_m + per_m * r + per_m2 * r^2 (per_m2: a
    // triangulating depth camera, whose noise grows with the square of the depth).
    const std::string k = key + ".range_noise";
    r.Object(*rn, k);
    RangeNoise n;
    n.sigma_m = r.Number(r.Required(*rn, "sigma_m", k), k + ".sigma_m");
    if (const json* pm = Reader::Find(*rn, "per_m")) n.per_m = r.Number(*pm, k + ".per_m");
    if (const json* pm2 = Reader::Find(*rn, "per_m2")) n.per_m2 = r.Number(*pm2, k + ".per_m2");
    if (const json* fp = Reader::Find(*rn, "footprint_rad")) {
      n.footprint_rad = r.Number(*fp, k + ".footprint_rad");
      if (n.footprint_rad < 0 || n.footprint_rad > 0.05) r.Fail(k, "footprint_rad must be between 0 and 0.05");
    }
    if (n.sigma_m < 0 || n.per_m < 0 || n.per_m2 < 0) r.Fail(k, "sigma_m, per_m and per_m2 must be >= 0");
    if (!(n.sigma_m + n.per_m + n.per_m2 > 0)) r.Fail(k, "sigma_m, per_m and per_m2 must not all be 0");
    if (n.sigma_m > 1 || n.per_m > 0.1 || n.per_m2 > 0.1)
      r.Fail(k, "sigma_m above 1 m, or per_m or per_m2 above 0.1, is not a scanner's range noise");
    n.source = "specification";
    s.range_noise = n;
  }
  return s;
}

std::string DisplayName(const std::string& path) { return path.empty() ? std::string("project") : path; }

ordered_json MatrixJson(const Mat4& m) {
  ordered_json a = ordered_json::array();
  for (double v : RowMajor(m)) a.push_back(v);
  return a;
}

bool IsFileReadable(const std::string& path) {
  std::error_code ec;
  return std::filesystem::is_regular_file(path, ec);
}

}  // namespace

Project ParseProject(const std::string& json_text, const std::string& path) {
  const std::string file = DisplayName(path);
  Reader r(file);
  const json root = ParseJsonText(json_text, file);
  r.Object(root, "(top level)");

  if (const json* f = Reader::Find(root, "format")) {
    const std::string fmt = r.String(*f, "format");
    if (fmt != "stationreg-project") {
      r.Fail("format", "is '" + fmt + "', expected 'stationreg-project'");
    }
  }
  if (const json* v = Reader::Find(root, "version")) {
    const long version = r.Integer(*v, "version");
    if (version < 1) r.Fail("version", "must be 1");
    if (version > 1) {
      r.Fail("version", "is " + std::to_string(version) + ", newer than this program reads (1)");
    }
  }

  Project p;
  if (!path.empty()) p.path = std::filesystem::absolute(path).lexically_normal().string();
  if (const json* n = Reader::Find(root, "name")) p.name = r.Checked(r.String(*n, "name"), "name");

  if (const json* cams = Reader::Find(root, "cameras")) {
    r.Object(*cams, "cameras");
    for (auto it = cams->begin(); it != cams->end(); ++it) {
      if (it.key().empty()) r.Fail("cameras", "a camera id must not be empty");
      r.Checked(it.key(), "cameras");
      p.cameras[it.key()] = ParseCamera(r, it.value(), it.key(), "cameras." + it.key());
    }
  }
  if (const json* scs = Reader::Find(root, "scanners")) {
    r.Object(*scs, "scanners");
    for (auto it = scs->begin(); it != scs->end(); ++it) {
      if (it.key().empty()) r.Fail("scanners", "a scanner id must not be empty");
      r.Checked(it.key(), "scanners");
      p.scanners[it.key()] = ParseScanner(r, it.value(), it.key(), "scanners." + it.key());
    }
  }

  const json& stations = r.Array(r.Required(root, "stations", ""), "stations");
  std::set<std::string> ids;
  for (size_t i = 0; i < stations.size(); ++i) {
    const std::string key = "stations[" + std::to_string(i) + "]";
    Station s = ParseStation(r, stations[i], p, key);
    if (!ids.insert(s.id).second) r.Fail(key + ".id", "duplicate station id '" + s.id + "'");
    p.stations.push_back(std::move(s));
  }

  if (const json* ref = Reader::Find(root, "reference")) {
    p.reference = r.NonEmptyString(*ref, "reference");
    if (!ids.count(p.reference)) r.Fail("reference", "unknown station '" + p.reference + "'");
  }
  const json* pairs = Reader::Find(root, "pairs");
  if (pairs && pairs->is_string()) {
    if (pairs->get<std::string>() != "auto")
      r.Fail("pairs",
             "expected a list of [target, source] pairs or \"auto\", got \"" + pairs->get<std::string>() + "\"");
    p.auto_pairs = true;
  } else if (pairs) {
    r.Array(*pairs, "pairs");
    std::set<std::pair<std::string, std::string>> seen;
    for (size_t i = 0; i < pairs->size(); ++i) {
      const std::string key = "pairs[" + std::to_string(i) + "]";
      const json& pj = (*pairs)[i];
      // [target, source], or {"target": ..., "source": ..., "start": [16 numbers]} with the pair's start.
      std::string t, s, tk = key + "[0]", sk = key + "[1]";
      std::optional<Mat4> start;
      if (pj.is_object()) {
        tk = key + ".target";
        sk = key + ".source";
        t = r.NonEmptyString(r.Required(pj, "target", key), tk);
        s = r.NonEmptyString(r.Required(pj, "source", key), sk);
        if (const json* st = Reader::Find(pj, "start")) start = r.Matrix(*st, key + ".start");
      } else {
        if (!pj.is_array() || pj.size() != 2)
          r.Fail(key, "must be an array of two station ids [target, source] or an object with target and source");
        t = r.NonEmptyString(pj[0], tk);
        s = r.NonEmptyString(pj[1], sk);
      }
      if (!ids.count(t)) r.Fail(tk, "unknown station '" + t + "'");
      if (!ids.count(s)) r.Fail(sk, "unknown station '" + s + "'");
      if (t == s) r.Fail(key, "pairs station '" + t + "' with itself");
      if (!seen.insert({t, s}).second) r.Fail(key, "duplicate pair ['" + t + "', '" + s + "']");
      p.pairs.emplace_back(t, s);
      if (start) p.pair_starts[{t, s}] = *start;
    }
  }
  if (const json* opts = Reader::Find(root, "options")) {
    r.Object(*opts, "options");
    p.options = ParseOptionsJson(opts->dump(), file + ": options");
  }
  return p;
}

Project LoadProject(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) throw InputError(path + ": project file not found");
  if (std::filesystem::is_directory(path, ec)) throw InputError(path + ": is a folder, not a project file");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path + ": cannot open project file");
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) throw InputError(path + ": read error");
  return ParseProject(ss.str(), path);
}

std::string ProjectToJson(const Project& p) {
  ordered_json root;
  root["format"] = "stationreg-project";
  root["version"] = 1;
  if (!p.name.empty()) root["name"] = p.name;
  ordered_json cams = ordered_json::object();
  for (const auto& [id, c] : p.cameras) {
    ordered_json cj;
    cj["model"] = c.ModelName();
    cj["width"] = c.width();
    cj["height"] = c.height();
    if (const PinholeCamera* ph = c.pinhole()) {
      cj["fx"] = ph->fx;
      cj["fy"] = ph->fy;
      cj["cx"] = ph->cx;
      cj["cy"] = ph->cy;
      cj["distortion"] = ordered_json(std::vector<double>(ph->distortion.begin(), ph->distortion.end()));
    } else if (const SphericalCamera* sp = c.spherical()) {
      cj["pixel_width"] = sp->pixel_width;
      cj["pixel_height"] = sp->pixel_height;
    } else if (const CylindricalCamera* cy = c.cylindrical()) {
      cj["pixel_width"] = cy->pixel_width;
      cj["pixel_height"] = cy->pixel_height;
      cj["radius"] = cy->radius;
      cj["principal_point_y"] = cy->principal_point_y;
    }
    cams[id] = cj;
  }
  root["cameras"] = cams;
  if (!p.scanners.empty()) {
    ordered_json scs = ordered_json::object();
    for (const auto& [id, s] : p.scanners) {
      ordered_json sj;
      sj["model"] = "hybrid-line";
      ordered_json lines = ordered_json::array();
      for (const auto& l : s.lines) lines.push_back({{"d1", l.d1}, {"d3", l.d3}, {"r2", l.r2}});
      sj["lines"] = lines;
      scs[id] = sj;
    }
    root["scanners"] = scs;
  }
  ordered_json stations = ordered_json::array();
  for (const Station& s : p.stations) {
    ordered_json sj;
    sj["id"] = s.id;
    ordered_json cj;
    switch (s.source.kind) {
      case CloudSource::Kind::kFile:
        cj["path"] = s.source.path;
        if (s.source.scan != 0 || IsMultiScanFormat(s.source.path)) cj["scan"] = s.source.scan;
        break;
      case CloudSource::Kind::kRaw:
        cj["raw"] = s.source.path;
        cj["scanner"] = s.source.scanner;
        break;
      case CloudSource::Kind::kDepth:
        cj["depth"] = s.source.path;
        cj["camera"] = s.source.camera;
        cj["depth_scale"] = s.source.depth_scale;
        cj["max_depth"] = s.source.max_depth;
        if (s.source.station_from_camera) cj["station_from_camera"] = MatrixJson(*s.source.station_from_camera);
        break;
    }
    sj["cloud"] = cj;
    if (!s.images.empty()) {
      ordered_json imgs = ordered_json::array();
      for (const auto& im : s.images) {
        ordered_json ij;
        if (im.scan_grid) {
          ij["scan_grid"] = true;
          imgs.push_back(ij);
          continue;
        }
        ij["path"] = im.path;
        ij["camera"] = im.camera;
        ij["station_from_camera"] = MatrixJson(im.station_from_camera);
        imgs.push_back(ij);
      }
      sj["images"] = imgs;
    }
    if (s.world_from_station) {
      sj["world_from_station"] = MatrixJson(*s.world_from_station);
      if (s.pose_from_file) sj["world_from_station_source"] = "file";
    }
    if (s.ground_truth_world_from_station) {
      sj["ground_truth"] = {{"world_from_station", MatrixJson(*s.ground_truth_world_from_station)}};
    }
    if (s.range_noise) {
      sj["range_noise"] = {{"sigma_m", s.range_noise->sigma_m}, {"per_m", s.range_noise->per_m}};
      if (s.range_noise->per_m2 > 0) sj["range_noise"]["per_m2"] = s.range_noise->per_m2;
      if (s.range_noise->footprint_rad > 0) sj["range_noise"]["footprint_rad"] = s.range_noise->footprint_rad;
    }
    stations.push_back(sj);
  }
  root["stations"] = stations;
  if (!p.reference.empty()) root["reference"] = p.reference;
  if (p.auto_pairs) {
    root["pairs"] = "auto";
  } else if (!p.pairs.empty()) {
    ordered_json pairs = ordered_json::array();
    for (const auto& [t, s] : p.pairs) {
      const auto start = p.pair_starts.find({t, s});
      if (start == p.pair_starts.end()) {
        pairs.push_back({t, s});
      } else {
        ordered_json pj;
        pj["target"] = t;
        pj["source"] = s;
        pj["start"] = MatrixJson(start->second);
        pairs.push_back(pj);
      }
    }
    root["pairs"] = pairs;
  }
  if (!p.options.empty()) root["options"] = ordered_json::parse(OptionsJsonText(p.options));
  return root.dump(1) + "\n";
}

std::vector<FileRole> ProjectInputFiles(const Project& p) {
  std::vector<FileRole> in;
  if (!p.path.empty()) in.push_back({p.path, "project"});
  for (const Station& s : p.stations) {
    const char* kind = s.source.kind == CloudSource::Kind::kRaw     ? "raw scan"
                       : s.source.kind == CloudSource::Kind::kDepth ? "depth image"
                                                                    : "cloud";
    if (!s.source.path.empty()) in.push_back({p.Resolve(s.source.path), "station '" + s.id + "' " + kind});
    for (size_t i = 0; i < s.images.size(); ++i) {
      if (s.images[i].scan_grid) continue;  // the scan's grid: no file of its own
      in.push_back({p.Resolve(s.images[i].path), "station '" + s.id + "' image " + std::to_string(i)});
    }
  }
  return in;
}

void SaveProject(const Project& project, const std::string& path) {
  std::vector<FileRole> inputs = ProjectInputFiles(project);
  inputs.erase(std::remove_if(inputs.begin(), inputs.end(), [](const FileRole& f) { return f.role == "project"; }),
               inputs.end());
  CheckOutputs(inputs, {{path, "project"}});
  const std::string text = ProjectToJson(project);
  WriteFileAtomically(path, [&](std::ostream& out) { out << text; });
}

namespace {
// The station's images (photos, and the scan's grid as a panorama from `cloud` and `grid`).
void LoadImagesOf(const Project& project, Station& station, const Cloud& cloud, const ScanGrid& grid, JobControl* job);
}  // namespace

void LoadStationData(const Project& project, Station& station, JobControl* job) {
  const std::string who = "station '" + station.id + "'";
  const CloudSource& src = station.source;
  const std::string file = project.Resolve(src.path);
  CheckCancel(job);
  Cloud cloud;
  ScanGrid grid;
  try {
    if (!IsFileReadable(file)) {
      std::error_code ec;
      throw InputError(file + (std::filesystem::exists(file, ec) ? ": not a regular file" : ": file not found"));
    }
    switch (src.kind) {
      case CloudSource::Kind::kFile: {
        LoadedScan scan = LoadScan(file, src.scan, job);
        cloud = std::move(scan.cloud);
        grid = std::move(scan.grid);
        // The scan's pose in the file starts the station when the project gives it none.
        if (!station.world_from_station && scan.world_from_station) {
          station.world_from_station = scan.world_from_station;
          station.pose_from_file = true;
        }
        break;
      }
      case CloudSource::Kind::kRaw: {
        auto it = project.scanners.find(src.scanner);
        if (it == project.scanners.end()) throw InputError("unknown scanner '" + src.scanner + "'");
        cloud = ReadRawLineScan(file, it->second);
        break;
      }
      case CloudSource::Kind::kDepth: {
        const PinholeCamera* cam = project.Camera(src.camera).pinhole();
        if (!cam) throw InputError("depth image " + file + ": camera '" + src.camera + "' is not a pinhole camera");
        cloud = ReadDepthImage(file, *cam, src.depth_scale, src.max_depth);
        if (src.station_from_camera) {
          const Eigen::Matrix3f R = src.station_from_camera->topLeftCorner<3, 3>().cast<float>();
          const Eigen::Vector3f t = src.station_from_camera->topRightCorner<3, 1>().cast<float>();
          for (auto& q : cloud.positions) q = R * q + t;
          for (auto& n : cloud.normals) n = R * n;
        }
        break;
      }
    }
  } catch (const InputError& e) {
    throw InputError(who + ": " + e.what());
  } catch (const std::bad_alloc&) {
    throw InputError(who + ": " + file + ": not enough memory to read the cloud");
  }
  if (grid.empty()) {
    cloud.RemoveNonFinite();
  } else if (cloud.RemoveNonFinite() > 0) {
    throw InputError(who + ": " + file + ": the scan has non-finite points inside its grid");
  }
  if (cloud.empty()) throw InputError(who + ": " + file + ": the cloud has no valid points");
  ReportProgress(job, 0.5, "loading station " + station.id);
  JobControl image_job([&](double f, const std::string& s) { ReportProgress(job, 0.5 + 0.5 * f, s); });
  LoadImagesOf(project, station, cloud, grid, job ? &image_job : nullptr);
  station.cloud = std::move(cloud);
  station.grid = std::move(grid);
  station.loaded = true;
}

void LoadStationImages(const Project& project, Station& station, JobControl* job) {
  // A cloud from the preparation cache comes without the scan's grid and without the pose the file
  // gives the scan: both are taken from the file again (the grid only when an image is the grid).
  const CloudSource& src = station.source;
  if (src.kind == CloudSource::Kind::kFile && IsMultiScanFormat(src.path)) {
    const std::string file = project.Resolve(src.path);
    const bool need_grid = station.grid.empty() && std::any_of(station.images.begin(), station.images.end(),
                                                               [](const StationImage& im) { return im.scan_grid; });
    try {
      if (need_grid) {
        LoadedScan scan = LoadScan(file, src.scan, job);
        scan.cloud.RemoveNonFinite();
        if (scan.cloud.size() != station.cloud.size()) {
          throw InputError(file + ": scan " + std::to_string(src.scan) + " has " + std::to_string(scan.cloud.size()) +
                           " points, the station's cloud " + std::to_string(station.cloud.size()) +
                           ": the file changed");
        }
        station.grid = std::move(scan.grid);
        if (!station.world_from_station && scan.world_from_station) {
          station.world_from_station = scan.world_from_station;
          station.pose_from_file = true;
        }
      } else if (!station.world_from_station) {
        const ScanFileInfo info = InspectScanFile(file, job);
        if (src.scan >= 0 && src.scan < int(info.scans.size()) && info.scans[size_t(src.scan)].world_from_station) {
          station.world_from_station = info.scans[size_t(src.scan)].world_from_station;
          station.pose_from_file = true;
        }
      }
    } catch (const InputError& e) {
      throw InputError("station '" + station.id + "': " + e.what());
    }
  }
  LoadImagesOf(project, station, station.cloud, station.grid, job);
}

namespace {
void LoadImagesOf(const Project& project, Station& station, const Cloud& cloud, const ScanGrid& grid, JobControl* job) {
  const std::string who = "station '" + station.id + "'";
  const std::string file = project.Resolve(station.source.path);
  std::vector<cv::Mat> images(station.images.size());
  std::vector<int> wraps(station.images.size(), 0);
  for (size_t i = 0; i < station.images.size(); ++i) {
    CheckCancel(job);
    const StationImage& im = station.images[i];
    if (im.scan_grid) {
      if (grid.empty()) {
        throw InputError(who + ": image " + std::to_string(i) + " is the scan's grid, but " + file +
                         " has no row/column grid for this scan");
      }
      {
        ScanPanorama pano = MakeScanPanorama(cloud, grid);
        images[i] = pano.image;
        wraps[i] = pano.wrap_columns;
      }
      continue;
    }
    const std::string ifile = project.Resolve(im.path);
    if (!IsFileReadable(ifile)) throw InputError(who + ": image " + ifile + ": file not found");
    auto cit = project.cameras.find(im.camera);
    if (cit == project.cameras.end()) {
      throw InputError(who + ": image " + ifile + ": unknown camera '" + im.camera + "'");
    }
    const Camera& cam = cit->second;
    cv::Mat m;
    try {
      // The header's size is checked against the camera before the image is decoded.
      m = ReadImageChecked(ifile, cv::IMREAD_COLOR, cam.width(), cam.height(), im.camera);
    } catch (const InputError& e) {
      throw InputError(who + ": image " + e.what());
    }
    if (m.cols != cam.width() || m.rows != cam.height()) {
      throw InputError(who + ": image " + ifile + " is " + std::to_string(m.cols) + "x" + std::to_string(m.rows) +
                       " but camera '" + im.camera + "' is " + std::to_string(cam.width()) + "x" +
                       std::to_string(cam.height()));
    }
    images[i] = m;
    ReportProgress(job, double(i + 1) / station.images.size(), "loading station " + station.id);
  }
  for (size_t i = 0; i < images.size(); ++i) {
    station.images[i].image = images[i];
    if (station.images[i].scan_grid) station.images[i].wrap_columns = wraps[i];
  }
}
}  // namespace

std::vector<std::string> ValidateProject(const Project& p) {
  std::vector<std::string> problems;
  const std::string file = DisplayName(p.path);
  std::set<std::string> ids;
  if (p.stations.empty()) problems.push_back(file + ": the project has no stations");
  for (const auto& [id, c] : p.cameras) {
    try {
      c.Check();
    } catch (const InputError& e) {
      problems.push_back(file + ": " + e.what());
    }
  }
  for (const auto& [id, s] : p.scanners) {
    if (s.lines.empty()) problems.push_back(file + ": scanner '" + id + "' has no lines");
  }
  auto missing = [&](const std::string& who, const std::string& what, const std::string& path) {
    const std::string f = p.Resolve(path);
    if (!IsFileReadable(f)) problems.push_back(who + ": " + what + " " + f + ": file not found");
  };
  for (const Station& s : p.stations) {
    const std::string who = "station '" + s.id + "'";
    if (s.id.empty()) problems.push_back(file + ": a station has an empty id");
    if (!ids.insert(s.id).second) problems.push_back(file + ": duplicate station id '" + s.id + "'");
    const CloudSource& c = s.source;
    if (c.path.empty()) {
      problems.push_back(who + ": no cloud file given");
    } else {
      missing(who,
              c.kind == CloudSource::Kind::kFile  ? "cloud"
              : c.kind == CloudSource::Kind::kRaw ? "raw scan"
                                                  : "depth image",
              c.path);
    }
    if (c.kind == CloudSource::Kind::kRaw && !p.scanners.count(c.scanner)) {
      problems.push_back(who + ": unknown scanner '" + c.scanner + "'");
    }
    if (c.kind == CloudSource::Kind::kDepth) {
      if (!p.cameras.count(c.camera)) problems.push_back(who + ": unknown camera '" + c.camera + "'");
      if (!(c.depth_scale > 0)) problems.push_back(who + ": depth_scale must be positive");
      if (c.station_from_camera && !IsRigid(*c.station_from_camera, kRigidTolerance)) {
        problems.push_back(who + ": cloud.station_from_camera is not a rigid transform");
      }
    }
    if (c.kind == CloudSource::Kind::kFile) {
      const std::string ext = std::filesystem::path(c.path).extension().string();
      if (!IsScanFile(c.path)) {
        problems.push_back(who + ": cloud " + c.path + ": unknown cloud format '" + ext +
                           "' (supported: .e57, .ptx, .pts, .las, .ply, .pcd, .xyz, .txt)");
      } else if (c.scan != 0 && !IsMultiScanFormat(c.path)) {
        problems.push_back(who + ": cloud " + c.path + ": scan " + std::to_string(c.scan) +
                           " does not exist (the format holds one scan)");
      }
    }
    for (size_t i = 0; i < s.images.size(); ++i) {
      const StationImage& im = s.images[i];
      const std::string iw = who + ": image " + std::to_string(i);
      if (im.scan_grid) {
        if (c.kind != CloudSource::Kind::kFile || !IsMultiScanFormat(c.path)) {
          problems.push_back(iw + ": the scan's grid as an image needs a PTX or E57 cloud");
        }
        continue;
      }
      if (!p.cameras.count(im.camera)) problems.push_back(iw + ": unknown camera '" + im.camera + "'");
      if (!IsRigid(im.station_from_camera, kRigidTolerance)) {
        problems.push_back(iw + ": station_from_camera is not a rigid transform");
      }
      missing(who, "image", im.path);
    }
    if (s.world_from_station && !IsRigid(*s.world_from_station, kRigidTolerance)) {
      problems.push_back(who + ": world_from_station is not a rigid transform");
    }
  }
  if (!p.reference.empty() && !ids.count(p.reference)) {
    problems.push_back(file + ": reference names unknown station '" + p.reference + "'");
  }
  for (const auto& [t, s] : p.pairs) {
    if (!ids.count(t)) problems.push_back(file + ": pair [" + t + ", " + s + "] names unknown station '" + t + "'");
    if (!ids.count(s)) problems.push_back(file + ": pair [" + t + ", " + s + "] names unknown station '" + s + "'");
    if (t == s) problems.push_back(file + ": pair [" + t + ", " + s + "] pairs a station with itself");
    const auto start = p.pair_starts.find({t, s});
    if (start != p.pair_starts.end() && !IsRigid(start->second, kRigidTolerance))
      problems.push_back(file + ": pair [" + t + ", " + s + "]'s start is not a rigid transform");
  }
  return problems;
}

}  // namespace stationreg
