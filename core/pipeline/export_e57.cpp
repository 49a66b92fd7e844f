#include "core/pipeline/export_e57.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <set>

#include "core/common/error.h"
#include "core/io/e57.h"
#include "core/io/project_io.h"

namespace stationreg {
namespace {

namespace fs = std::filesystem;

std::string Canonical(const std::string& p) {
  std::error_code ec;
  const fs::path c = fs::weakly_canonical(fs::absolute(p), ec);
  return ec ? fs::absolute(p).lexically_normal().string() : c.string();
}

struct Registered {
  int index = 0;
  Mat4 world_from_station = Mat4::Identity();
};

// The E57 camera of one of our models. A pinhole's pixels are given a nominal size of 1 um, so that
// focalLength / pixelWidth and focalLength / pixelHeight are its fx and fy.
E57ImageInfo E57CameraOf(const Camera& cam, const std::string& who, std::vector<std::string>* notes) {
  E57ImageInfo im;
  im.width = cam.width();
  im.height = cam.height();
  if (const PinholeCamera* p = cam.pinhole()) {
    constexpr double kPixel = 1e-6;
    im.kind = E57ImageInfo::Kind::kPinhole;
    im.pixel_width = kPixel;
    im.focal_length = p->fx * kPixel;
    im.pixel_height = im.focal_length / p->fy;
    im.principal_point_x = p->cx;
    im.principal_point_y = p->cy;
    if (p->HasDistortion()) {
      notes->push_back(who +
                       ": E57's pinholeRepresentation has no lens distortion: the image is written with its "
                       "intrinsics only (its distortion coefficients are left out)");
    }
  } else if (const SphericalCamera* s = cam.spherical()) {
    im.kind = E57ImageInfo::Kind::kSpherical;
    im.pixel_width = s->pixel_width;
    im.pixel_height = s->pixel_height;
  } else if (const CylindricalCamera* c = cam.cylindrical()) {
    im.kind = E57ImageInfo::Kind::kCylindrical;
    im.pixel_width = c->pixel_width;
    im.pixel_height = c->pixel_height;
    im.radius = c->radius;
    im.principal_point_y = c->principal_point_y;
  }
  return im;
}

std::vector<uint8_t> ReadBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path + ": cannot read the image");
  return std::vector<uint8_t>(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

// The image file's encoding from its first bytes ("jpeg", "png", "" for anything else).
std::string BlobFormat(const std::vector<uint8_t>& b) {
  if (b.size() >= 3 && b[0] == 0xFF && b[1] == 0xD8 && b[2] == 0xFF) return "jpeg";
  if (b.size() >= 8 && b[0] == 0x89 && b[1] == 'P' && b[2] == 'N' && b[3] == 'G') return "png";
  return "";
}

}  // namespace

E57ExportStats ExportE57(const Project& project, const ProjectResult& result, const std::string& out_path,
                         const E57ExportOptions& options, JobControl* job) {
  options.texture.Check();
  E57ExportStats stats;
  for (const auto& [id, sr] : result.stations) {
    if (project.FindStation(id) < 0) {
      throw InputError("the result names station '" + id + "', which is not in the project " + project.path +
                       ": is it the result of another project?");
    }
  }
  std::vector<Registered> stations;
  for (size_t i = 0; i < project.stations.size(); ++i) {
    const Station& s = project.stations[i];
    auto it = result.stations.find(s.id);
    if (it == result.stations.end()) {
      stats.skipped.push_back(s.id + ": not in the result");
      continue;
    }
    if (it->second.status == StationStatus::kUnregistered || !it->second.world_from_station) {
      stats.skipped.push_back(s.id + ": unregistered" +
                              (it->second.reason.empty() ? "" : " (" + it->second.reason + ")"));
      continue;
    }
    stations.push_back({int(i), *it->second.world_from_station});
  }
  if (stations.empty()) throw InputError(out_path + ": the result registers no station of " + project.path);

  // Never over an input.
  const std::string out_c = Canonical(out_path);
  for (const Station& s : project.stations) {
    std::vector<std::string> inputs = {project.Resolve(s.source.path)};
    for (const StationImage& im : s.images)
      if (!im.scan_grid) inputs.push_back(project.Resolve(im.path));
    for (const std::string& in : inputs) {
      if (Canonical(in) == out_c) throw InputError(out_path + ": the output would write over the input " + in);
    }
  }
  if (!project.path.empty() && Canonical(project.path) == out_c) {
    throw InputError(out_path + ": the output would write over the project file");
  }

  auto load = [&](int index) {
    Station st = project.stations[size_t(index)];
    LoadStationData(project, st, nullptr);
    const bool photos =
        std::any_of(st.images.begin(), st.images.end(), [](const StationImage& im) { return !im.scan_grid; });
    if (photos) ColourStation(project, st, options.texture, nullptr);
    st.cloud.normals.clear();
    st.cloud.normals.shrink_to_fit();
    return st;
  };

  // The photos (loaded from their files; per station they go with its scan).
  std::vector<E57WriteImage> images;
  if (!options.merged) {
    for (const Registered& r : stations) {
      const Station& s = project.stations[size_t(r.index)];
      for (size_t k = 0; k < s.images.size(); ++k) {
        const StationImage& im = s.images[k];
        if (im.scan_grid) continue;  // the scan's own grid: written as the scan's rowIndex/columnIndex
        const std::string file = project.Resolve(im.path);
        const std::string who = s.id + ": image " + im.path;
        E57WriteImage w;
        w.name = s.id + "_" + fs::path(im.path).stem().string();
        w.associated_scan_name = s.id;
        w.camera = E57CameraOf(project.Camera(im.camera), who, &stats.notes);
        w.camera.world_from_camera = r.world_from_station * im.station_from_camera;
        // E57's pinhole frame looks along -z with y up (e57.h); ours along +z with y down.
        if (w.camera.kind == E57ImageInfo::Kind::kPinhole)
          w.camera.world_from_camera = *w.camera.world_from_camera * E57CameraFromOurCamera();
        w.blob = ReadBytes(file);
        w.camera.blob_format = BlobFormat(w.blob);
        if (w.camera.blob_format.empty()) {
          stats.notes.push_back(who + ": not a JPEG or PNG file (E57 holds only those): left out");
          continue;
        }
        images.push_back(std::move(w));
      }
    }
  }

  E57WriteOptions wo;
  wo.coordinates = E57WriteOptions::Coordinates::kDouble;
  if (options.merged) {
    // One scan in world coordinates, added and written in double: stations held with different shifts
    // (or kilometres apart) keep their millimetres. The cloud holds the colour and intensity only.
    Cloud merged;
    std::vector<Eigen::Vector3d> world;
    bool any_colour = false, any_intensity = false;
    std::vector<Station> loaded;
    for (const Registered& r : stations) {
      CheckCancel(job);
      ReportProgress(job, 0.5 * double(loaded.size()) / double(stations.size()),
                     "export: loading " + project.stations[size_t(r.index)].id);
      loaded.push_back(load(r.index));
      any_colour = any_colour || loaded.back().cloud.HasColors();
      any_intensity = any_intensity || loaded.back().cloud.HasIntensity();
    }
    size_t total = 0;
    for (const Station& s : loaded) total += s.cloud.size();
    world.reserve(total);
    if (any_colour) merged.colors.reserve(total);
    if (any_intensity) merged.intensity.reserve(total);
    for (size_t si = 0; si < loaded.size(); ++si) {
      const Cloud& c = loaded[si].cloud;
      const Mat4& W = stations[si].world_from_station;
      const Mat3 R = W.topLeftCorner<3, 3>();
      const Vec3 t = W.topRightCorner<3, 1>() + R * c.shift;
      for (size_t i = 0; i < c.size(); ++i) {
        world.push_back(R * c.positions[i].cast<double>() + t);
        if (any_colour) merged.colors.push_back(c.HasColors() ? c.colors[i] : Rgb{128, 128, 128});
        if (any_intensity) merged.intensity.push_back(c.HasIntensity() ? c.intensity[i] : 0.0f);
      }
      loaded[si] = Station();  // frees the station's cloud
    }
    E57WriteScan scan;
    scan.name = project.name.empty() ? std::string("merged") : project.name + " (merged)";
    scan.cloud = &merged;
    scan.coordinates = &world;
    scan.description =
        "StationReg: " + std::to_string(stations.size()) + " registered stations merged in world coordinates";
    WriteE57(out_path, {scan}, {}, wo, job);
    stats.scans_written = 1;
    stats.points_written = world.size();
    return stats;
  }

  // One scan per station, one station held at a time.
  Station current;
  std::vector<int32_t> rows, columns;
  WriteE57(
      out_path, int(stations.size()),
      [&](int i) {
        const Registered& r = stations[size_t(i)];
        CheckCancel(job);
        ReportProgress(job, double(i) / double(stations.size()), "export: " + project.stations[size_t(r.index)].id);
        current = load(r.index);
        rows.clear();
        columns.clear();
        E57WriteScan scan;
        scan.name = current.id;
        scan.cloud = &current.cloud;
        scan.world_from_station = r.world_from_station;
        if (!current.grid.empty()) {
          rows.assign(current.cloud.size(), -1);
          columns.assign(current.cloud.size(), -1);
          for (int y = 0; y < current.grid.rows; ++y)
            for (int x = 0; x < current.grid.columns; ++x) {
              const int32_t p = current.grid.At(y, x);
              if (p >= 0 && size_t(p) < rows.size()) {
                rows[size_t(p)] = y;
                columns[size_t(p)] = x;
              }
            }
          const bool complete = std::find(rows.begin(), rows.end(), -1) == rows.end();
          if (complete) {
            scan.row_index = &rows;
            scan.column_index = &columns;
          }
        }
        stats.points_written += current.cloud.size();
        return scan;
      },
      images, wo, job);
  current = Station();
  stats.scans_written = stations.size();
  stats.images_written = images.size();
  return stats;
}

}  // namespace stationreg
