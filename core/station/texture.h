#pragma once
// RGB texture mapping (the paper's 4.2): colour every point from the station's photos with a
// z-buffer visibility test, bilinear sampling and best view, keeping the maps both ways.
#include <cstdint>
#include <opencv2/core/mat.hpp>
#include <vector>

#include "core/common/progress.h"
#include "core/station/station.h"

namespace stationreg {

struct TextureOptions {
  // A point is visible in an image when its depth is within this of the z-buffer's nearest depth at
  // its pixel (relative part grows with distance): tol = abs + rel * depth.
  double occlusion_abs_m = 0.02;
  double occlusion_rel = 0.01;
  // Z-buffer splat radius in pixels (points are sparse compared with pixels far away).
  int splat_radius_px = 1;
  // pixel -> point lookups return the nearest visible point within this radius.
  double lookup_radius_px = 2.0;
  int threads = 0;  // 0 = all cores
  // Keep the point -> image maps (TextureMaps::point_image, point_u, point_v: 12 bytes a point). Registration
  // reads only the image -> point maps, so it leaves them out; whoever needs each point's photo and pixel asks.
  bool point_maps = false;
  void Check() const;
};

// For one image: the visible point nearest to each pixel.
class PixelPointMap {
 public:
  PixelPointMap() = default;
  PixelPointMap(int width, int height) : width_(width), height_(height), index_(size_t(width) * height, -1) {}
  // Resizes to width x height with every pixel empty (-1) and depth() cleared to +inf, allocating
  // large maps so that filling them is cheap.
  void Reset(int width, int height);
  int width() const { return width_; }
  int height() const { return height_; }
  // The nearest visible point to pixel (u, v) within `radius_px`, or -1.
  int32_t PointAt(double u, double v, double radius_px) const;
  // Raw access: the visible point whose projection is nearest the pixel centre, or -1.
  int32_t At(int x, int y) const { return index_[size_t(y) * width_ + x]; }
  int32_t& At(int x, int y) { return index_[size_t(y) * width_ + x]; }
  // Depth (camera z, metres) of the visible surface at each pixel, +inf where none.
  std::vector<float>& depth() { return depth_; }
  const std::vector<float>& depth() const { return depth_; }

 private:
  int width_ = 0, height_ = 0;
  std::vector<int32_t> index_;
  std::vector<float> depth_;
};

struct TextureMaps {
  // Per point: the image it took its colour from (-1 when no image sees it), and the pixel there. Empty unless
  // TextureOptions::point_maps.
  std::vector<int32_t> point_image;
  std::vector<float> point_u, point_v;
  // Per image: pixel -> point.
  std::vector<PixelPointMap> image_maps;
  size_t coloured_points = 0;
  // Per image: how many points it sees (0 = the camera sees nothing of the cloud).
  std::vector<size_t> visible_points;
};

// The panorama of a structured scan: its grid as an image whose pixels are its points (intensity
// stretched over its 1st-99th percentile, else the scan's colour, else the range), oriented from the
// points (up is up, azimuth decreasing to the right as SphericalCamera's), with the exact
// pixel -> point map (depth() = the point's range). A scan that covers the full circle repeats its
// first wrap_columns columns on the right (StationImage::wrap_columns).
struct ScanPanorama {
  cv::Mat image;  // BGR 8-bit, rows x (columns + wrap_columns)
  PixelPointMap map;
  int wrap_columns = 0;
};
ScanPanorama MakeScanPanorama(const Cloud& cloud, const ScanGrid& grid);

// Colours station.cloud from station.images (which must be loaded) and returns the maps. Points no
// image sees keep their colour if they had one, else get grey (128). Deterministic. Each camera
// model projects through Camera::Project; an image that is the scan's own grid (scan_grid) maps its
// pixels to their points exactly and leaves the colours alone.
TextureMaps ColourStation(const Project& project, Station& station, const TextureOptions& options = {},
                          JobControl* job = nullptr);

}  // namespace stationreg
