#pragma once
// The station model: a scanner set-up with its cloud (in the station frame) and photos, and the
// project that holds many stations. Project files are described in shared formats.md.
#include <Eigen/Core>
#include <map>
#include <memory>
#include <opencv2/core/mat.hpp>
#include <optional>
#include <string>
#include <vector>

#include "core/geometry/transform.h"
#include "core/sensor/camera.h"
#include "core/sensor/hybrid_scanner.h"
#include "core/sensor/range_noise.h"
#include "core/station/cloud.h"
#include "core/station/scan_grid.h"

namespace stationreg {

// Where a station's cloud comes from, as written in the project file.
struct CloudSource {
  enum class Kind { kFile, kRaw, kDepth };
  Kind kind = Kind::kFile;
  std::string path;             // kFile: the cloud file; kRaw: the CSV; kDepth: the depth image (as written)
  int scan = 0;                 // kFile: the scan's 0-based index in a multi-scan file (E57, PTX)
  std::string scanner;          // kRaw
  std::string camera;           // kDepth
  double depth_scale = 1000.0;  // kDepth: value / depth_scale = metres
  double max_depth = 0.0;       // kDepth: 0 = no limit
  std::optional<Mat4> station_from_camera;  // kDepth: optional
};

struct StationImage {
  std::string path;    // as written in the project file (relative to the project folder or absolute)
  std::string camera;  // key into Project::cameras
  Mat4 station_from_camera = Mat4::Identity();
  cv::Mat image;  // BGR 8-bit once loaded; empty until LoadStationData
  // The scan's own grid as the image (project file `{ "scan_grid": true }`): each pixel is a grid
  // cell and maps to exactly its point (Station::grid); no file, no camera. When the scan covers the
  // full circle the image repeats its first `wrap_columns` columns on the right, so that a feature
  // across the seam is seen whole (features are kept for one turn only).
  bool scan_grid = false;
  int wrap_columns = 0;
};

struct Station {
  std::string id;
  CloudSource source;
  std::vector<StationImage> images;
  std::optional<Mat4> world_from_station;  // starting or known pose
  // world_from_station is the pose the scan file gives the scan (E57 pose, PTX registration): set by
  // `import` (project key "world_from_station_source": "file") and by LoadStationData when the
  // project gives the station no pose of its own.
  bool pose_from_file = false;
  std::optional<Mat4> ground_truth_world_from_station;  // read only by evaluation
  // The scanner's specified range noise (project key `range_noise`); when absent it is estimated from the data.
  std::optional<RangeNoise> range_noise;
  Cloud cloud;    // empty until LoadStationData
  ScanGrid grid;  // the scan's row/column grid when the file has one (PTX, E57); empty until loaded
  bool loaded = false;
};

struct Project {
  std::string path;  // the project file (absolute), empty for a project not yet saved
  std::string name;
  std::map<std::string, stationreg::Camera> cameras;
  std::map<std::string, HybridScanner> scanners;
  std::vector<Station> stations;
  std::string reference;                                   // station id; the first station when empty
  std::vector<std::pair<std::string, std::string>> pairs;  // (target, source); may be empty
  // A listed pair's start (a pair entry's "start"): target_from_source in the files' frames that the pair's
  // registration starts from in place of its coarse step, as automatic pairs' second round starts from the
  // composed poses. Only pairs listed in `pairs` have one.
  std::map<std::pair<std::string, std::string>, Mat4> pair_starts;
  // Registration options saved with the project: dotted name -> value text (core/pipeline/options_table.h
  // gives them meaning; the file's `options` block nests them as objects).
  std::map<std::string, std::string> options;
  bool auto_pairs = false;  // "pairs": "auto": registration finds the overlapping pairs (auto_pairs.h)

  // The folder that relative paths are resolved against.
  std::string BaseDir() const;
  // A path from the project file resolved against BaseDir().
  std::string Resolve(const std::string& path) const;

  int FindStation(const std::string& id) const;                   // -1 when absent
  const stationreg::Camera& Camera(const std::string& id) const;  // throws InputError when unknown
  // The project's pairs, or the chain in file order when it lists none.
  std::vector<std::pair<std::string, std::string>> EffectivePairs() const;
  // The listed pair's start (pair_starts), none for a pair without one or with automatic pairs.
  std::optional<Mat4> PairStart(const std::string& target, const std::string& source) const;
  std::string ReferenceId() const;
};

}  // namespace stationreg
