#pragma once
// E57 (ASTM E2807) files: every scan of a job with its pose, colour, intensity and row/column grid,
// and the job's photos with their camera models.
//
// Reading checks the CRC-32C of every 1024-byte page it reads; a broken file throws InputError naming
// the file and the byte offset of the problem. Offsets stored in the file are physical, lengths logical
// (1020 data bytes a page). Scans are decoded packet by packet straight into the Cloud's arrays, so a
// large scan is held once; files over 4 GB work (64-bit offsets throughout).
//
// Conventions of the results:
//  - points are in the scan's own frame; world_from_station is the E57 pose (p_file = R(q) p + t).
//  - colour is scaled to 0..255 by the scan's colorLimits (8- or 16-bit files alike); intensity to
//    0..1 by intensityLimits (else the field's declared range; raw values when neither is usable).
//  - points whose cartesianInvalidState / sphericalInvalidState is not 0 (invalid or direction only) or
//    whose coordinates are not finite are dropped and counted; of several returns only the first is kept
//    (E57ReadOptions::return_index).
//  - coordinates too large for single precision to keep 1 mm (|c| >= 8192 m) are stored minus a shift
//    rounded to 1 km, kept in Cloud::shift (double).
//  - fields the product does not use (timeStamp, returnCount, extensions ...) are skipped with a note.
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "core/common/progress.h"
#include "core/geometry/transform.h"
#include "core/station/cloud.h"

namespace stationreg {

// One images2D entry.
struct E57ImageInfo {
  std::string name, guid, associated_scan_guid;  // associatedData3DGuid ("" when none)
  std::string description;
  // kVisualReferenceOnly: a picture for display with no camera model.
  enum class Kind { kPinhole, kSpherical, kCylindrical, kVisualReferenceOnly } kind = Kind::kVisualReferenceOnly;
  int width = 0, height = 0;
  // As in E57: pinhole focalLength, pixelWidth/Height in metres, principal point in pixels; spherical
  // pixelWidth/Height in radians a pixel; cylindrical radius (m), principalPointY (px), pixelWidth (rad),
  // pixelHeight (m).
  double focal_length = 0, pixel_width = 0, pixel_height = 0;
  double principal_point_x = 0, principal_point_y = 0, radius = 0;
  std::optional<Mat4> world_from_camera;  // the image's pose (absent when the file gives none)
  std::string blob_format;                // "jpeg" or "png"
  uint64_t blob_offset = 0;               // physical offset of the blob section (reader only)
  uint64_t blob_length = 0;               // logical length of the image bytes (reader only)
};

struct E57ScanInfo {
  std::string name, guid, description;
  uint64_t points = 0;  // recordCount of the scan's points (before invalid points and other returns are dropped)
  bool has_color = false, has_intensity = false, has_grid = false, spherical = false;
  bool has_normals = false;                // the libE57 surface-normals extension (nor:normalX/Y/Z)
  bool has_returns = false;                // a returnIndex field (several returns a pulse)
  int rows = 0, columns = 0;               // the grid's extent (from indexBounds, else the fields' declared ranges)
  std::optional<Mat4> world_from_station;  // the scan's pose; absent when the file has none (identity)
  std::vector<std::string> fields;         // the prototype's field names, in file order
};

struct E57Summary {
  std::string guid, library_version;
  std::vector<E57ScanInfo> scans;
  std::vector<E57ImageInfo> images;  // images the product can use (see notes for those left out)
  std::vector<std::string> notes;
};

// E57's pinhole camera frame against ours. An E57 pinhole image's pose places a camera frame with x to
// the right of the image, y up and the view along -z (the frame CloudCompare's camera sensor takes the pose
// as; a real Matterport export needs the same turn); ours is OpenCV's, x right, y down, z forward
// (method.md). The turn between them is half a turn about x, its own inverse:
//   world_from_camera(ours) = world_from_camera(E57) * E57CameraFromOurCamera().
inline Mat4 E57CameraFromOurCamera() {
  Mat4 m = Mat4::Identity();
  m(1, 1) = -1;
  m(2, 2) = -1;
  return m;
}

// Header, the CRCs of the pages it reads, the XML only (no point data is read).
E57Summary InspectE57(const std::string& path);

struct E57ReadOptions {
  int return_index = 0;  // which return to keep when a scan has several; -1 keeps all
};

struct E57Scan {
  E57ScanInfo info;
  Cloud cloud;  // points in the scan's own frame; cloud.shift set for large coordinates
  std::vector<int32_t> row_index, column_index;  // empty or one per point of `cloud`
  uint64_t invalid_dropped = 0;                  // invalid, direction-only or non-finite points dropped
  uint64_t other_returns_dropped = 0;            // points of returns other than the one kept
  std::vector<std::string> notes;
};

// Scan `scan_index` (0-based among the file's data3D). Throws InputError naming the file for a broken
// file or an index out of range; Cancelled through `job`.
E57Scan ReadE57Scan(const std::string& path, int scan_index, JobControl* job = nullptr,
                    const E57ReadOptions& options = {});

// The JPEG/PNG bytes of image `image_index` (index into InspectE57(path).images).
std::vector<uint8_t> ReadE57ImageBlob(const std::string& path, int image_index);

// Writer: one data3D per entry (points in its own frame, its pose, colour, intensity, normals and the
// grid when present) and the images2D with their representations and JPEG/PNG blobs. A conforming file:
// header, 1024-byte pages with CRC-32C, the XML with the standard's required elements, bit-packed
// compressed vectors of data packets (at most 64 KiB, whole words a bytestream) followed by an index
// packet, blob sections; sections 4-byte aligned; the XML last. GUIDs are derived from the contents, so
// the same input gives the same bytes. Written atomically; throws InputError naming the file.
struct E57WriteScan {
  std::string name;
  const Cloud* cloud = nullptr;  // coordinates written are positions + shift (double)
  Mat4 world_from_station = Mat4::Identity();
  const std::vector<int32_t>* row_index = nullptr;  // both or neither; one per point
  const std::vector<int32_t>* column_index = nullptr;
  std::string guid;  // derived from the contents when empty
  std::string description;
  // When given: the coordinates written, one per point, in double; `cloud` then gives only colour,
  // intensity and normals (its positions may be empty). Merged scans far apart keep their millimetres.
  const std::vector<Eigen::Vector3d>* coordinates = nullptr;
};

struct E57WriteImage {
  std::string name;
  std::string associated_scan_name;  // name of one of the written scans, or ""
  E57ImageInfo camera;               // kind, size, model, pose and blob_format ("jpeg" or "png")
  std::vector<uint8_t> blob;         // the JPEG or PNG bytes
};

struct E57WriteOptions {
  // kDouble: Float (double) cartesianX/Y/Z; kSingle: Float (single), refused when single precision would
  // lose `resolution_m`; kScaledInteger: ScaledInteger with scale `resolution_m`, bits from the data's range.
  enum class Coordinates { kDouble, kSingle, kScaledInteger } coordinates = Coordinates::kDouble;
  double resolution_m = 1e-4;  // kScaledInteger's scale (0.1 mm)
  bool spherical = false;      // sphericalRange/Azimuth/Elevation (double) instead of Cartesian
  int color_bits = 8;          // colorRed/Green/Blue as 8- or 16-bit integers (colorLimits 0..255 or 0..65535)
  enum class Intensity {
    kFloat,
    kInteger16
  } intensity = Intensity::kFloat;  // kInteger16: 0..65535 of the data's range
  std::string library_version;      // e57LibraryVersion ("StationReg <version>" when empty)
  void Check() const;
};

void WriteE57(const std::string& path, const std::vector<E57WriteScan>& scans, const std::vector<E57WriteImage>& images,
              const E57WriteOptions& options = {}, JobControl* job = nullptr);

// Streaming form: scan_at(i) is called once for each i in order; what it returns (and the arrays it
// points to) must stay valid until the next call, so a caller can hold one station's cloud at a time.
void WriteE57(const std::string& path, int scan_count, const std::function<E57WriteScan(int)>& scan_at,
              const std::vector<E57WriteImage>& images, const E57WriteOptions& options = {}, JobControl* job = nullptr);

}  // namespace stationreg
