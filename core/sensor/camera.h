#pragma once
// Pinhole camera with Brown-Conrady distortion (k1, k2, p1, p2, k3), OpenCV's conventions:
// camera frame x right, y down, z forward; pixel (0,0) is the centre of the top-left pixel.
#include <Eigen/Core>
#include <array>
#include <string>

namespace stationreg {

struct PinholeCamera {
  std::string id;
  int width = 0, height = 0;
  double fx = 0, fy = 0, cx = 0, cy = 0;
  std::array<double, 5> distortion{0, 0, 0, 0, 0};  // k1, k2, p1, p2, k3

  bool HasDistortion() const;
  // Throws InputError naming the camera when intrinsics are not usable.
  void Check() const;

  // Camera-frame point -> pixel. Returns false when z <= 0 (behind the camera).
  bool Project(const Eigen::Vector3d& p_camera, Eigen::Vector2d* pixel) const;
  // Normalised undistorted coordinates (x/z, y/z) -> distorted pixel.
  Eigen::Vector2d NormalizedToPixel(const Eigen::Vector2d& xy) const;
  // Pixel -> undistorted normalised coordinates (x/z, y/z), by Gauss-Newton on the distortion model.
  Eigen::Vector2d PixelToNormalized(const Eigen::Vector2d& pixel) const;
  // Pixel -> unit ray in the camera frame.
  Eigen::Vector3d Unproject(const Eigen::Vector2d& pixel) const;
  // Pixel -> pixel of an ideal (undistorted) camera with the same fx, fy, cx, cy.
  Eigen::Vector2d UndistortPixel(const Eigen::Vector2d& pixel) const;
  bool InImage(const Eigen::Vector2d& pixel) const {
    return pixel.x() > -0.5 && pixel.y() > -0.5 && pixel.x() < width - 0.5 && pixel.y() < height - 0.5;
  }
};

}  // namespace stationreg
