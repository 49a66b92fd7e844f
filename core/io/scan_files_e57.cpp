// E57 files through the scan-file interface: scans with their grids and poses, images with cameras.
#include <cmath>

#include "core/common/error.h"
#include "core/io/scan_files.h"

#if __has_include("core/io/e57.h")
#include "core/io/e57.h"
#define STATIONREG_HAVE_E57 1
#endif

namespace stationreg {

#ifdef STATIONREG_HAVE_E57
namespace {

std::optional<Camera> CameraOf(const E57ImageInfo& im, const std::string& id) {
  switch (im.kind) {
    case E57ImageInfo::Kind::kPinhole: {
      PinholeCamera c;
      c.id = id;
      c.width = im.width;
      c.height = im.height;
      // E57 gives the focal length and the pixel size in metres.
      c.fx = im.focal_length / im.pixel_width;
      c.fy = im.focal_length / im.pixel_height;
      c.cx = im.principal_point_x;
      c.cy = im.principal_point_y;
      return Camera(c);
    }
    case E57ImageInfo::Kind::kSpherical: {
      SphericalCamera c;
      c.width = im.width;
      c.height = im.height;
      c.pixel_width = im.pixel_width;
      c.pixel_height = im.pixel_height;
      return Camera(c, id);
    }
    case E57ImageInfo::Kind::kCylindrical: {
      CylindricalCamera c;
      c.width = im.width;
      c.height = im.height;
      c.pixel_width = im.pixel_width;
      c.pixel_height = im.pixel_height;
      c.radius = im.radius;
      c.principal_point_y = im.principal_point_y;
      return Camera(c, id);
    }
    case E57ImageInfo::Kind::kVisualReferenceOnly: break;
  }
  return std::nullopt;
}

}  // namespace

ScanFileInfo InspectE57File(const std::string& path, JobControl* job) {
  const E57Summary sum = InspectE57(path);
  ScanFileInfo info;
  info.path = path;
  info.format = "e57";
  info.notes = sum.notes;
  for (size_t i = 0; i < sum.scans.size(); ++i) {
    const E57ScanInfo& e = sum.scans[i];
    ScanInfo s;
    s.index = int(i);
    s.name = e.name.empty() ? "scan " + std::to_string(i) : e.name;
    s.guid = e.guid;
    s.points = e.points;
    if (e.has_grid) {
      s.rows = e.rows;
      s.columns = e.columns;
    }
    s.has_color = e.has_color;
    s.has_intensity = e.has_intensity;
    s.world_from_station = e.world_from_station;
    info.scans.push_back(s);
  }
  for (size_t i = 0; i < sum.images.size(); ++i) {
    const E57ImageInfo& e = sum.images[i];
    ScanFileImage im;
    im.index = int(i);
    im.name = e.name.empty() ? "image " + std::to_string(i) : e.name;
    im.guid = e.guid;
    im.associated_scan_guid = e.associated_scan_guid;
    for (const ScanInfo& s : info.scans)
      if (!e.associated_scan_guid.empty() && s.guid == e.associated_scan_guid) im.associated_scan = s.index;
    im.camera = CameraOf(e, im.name);
    if (im.camera) {
      try {
        im.camera->Check();
      } catch (const InputError& err) {
        info.notes.push_back(path + ": image '" + im.name + "': its camera is not usable (" + err.what() +
                             "): kept without calibration");
        im.camera.reset();
      }
    }
    im.world_from_camera = e.world_from_camera.value_or(Mat4::Identity());
    // A pinhole's E57 camera frame looks along -z with y up; ours looks along +z with y down.
    if (e.kind == E57ImageInfo::Kind::kPinhole) im.world_from_camera = im.world_from_camera * E57CameraFromOurCamera();
    im.blob_extension = e.blob_format == "png" ? ".png" : ".jpg";
    info.images.push_back(im);
  }
  return info;
}

LoadedScan LoadE57Scan(const std::string& path, int index, JobControl* job) {
  E57Scan scan = ReadE57Scan(path, index, job);
  LoadedScan out;
  out.world_from_station = scan.info.world_from_station;
  out.notes = std::move(scan.notes);
  if (scan.invalid_dropped > 0) {
    out.notes.push_back("scan " + std::to_string(index) + ": " + std::to_string(scan.invalid_dropped) +
                        " invalid points dropped");
  }
  const size_t n = scan.cloud.size();
  if (scan.info.has_grid && scan.row_index.size() == n && scan.column_index.size() == n && scan.info.rows > 0 &&
      scan.info.columns > 0) {
    out.grid.Reset(scan.info.rows, scan.info.columns);
    for (size_t i = 0; i < n; ++i) {
      const int r = scan.row_index[i], c = scan.column_index[i];
      if (r < 0 || c < 0 || r >= scan.info.rows || c >= scan.info.columns) {
        out.notes.push_back("scan " + std::to_string(index) +
                            ": a point's row/column lies outside the grid; the grid is not used");
        out.grid = ScanGrid();
        break;
      }
      out.grid.point[size_t(r) * scan.info.columns + c] = int32_t(i);
    }
  }
  out.cloud = std::move(scan.cloud);
  return out;
}

std::vector<uint8_t> ReadScanFileImage(const std::string& path, int index) { return ReadE57ImageBlob(path, index); }

#else

ScanFileInfo InspectE57File(const std::string& path, JobControl*) {
  throw InputError(path + ": E57 files are not read by this build");
}
LoadedScan LoadE57Scan(const std::string& path, int, JobControl*) {
  throw InputError(path + ": E57 files are not read by this build");
}
std::vector<uint8_t> ReadScanFileImage(const std::string& path, int) {
  throw InputError(path + ": E57 files are not read by this build");
}

#endif

}  // namespace stationreg
