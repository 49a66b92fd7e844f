#pragma once
// The robotic hybrid LiDAR of the paper: 2D line scanners on a rotating body. Eq. (1):
//   X = r2 cos(t1) + d3 sin(t1) + r4 cos(t1) cos(t3)
//   Y = r2 sin(t1) - d3 cos(t1) + r4 sin(t1) cos(t3)
//   Z = d1 + r4 sin(t3)
// with t1 the body angle, t3 the line scanner's angle, r4 the measured range, and d1, d3, r2 the
// fixed mounting offsets of each line scanner. The body frame is the station frame.
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <string>
#include <vector>

namespace stationreg {

struct LineScannerMount {
  double d1 = 0, d3 = 0, r2 = 0;
};

struct HybridScanner {
  std::string id;
  std::vector<LineScannerMount> lines;

  // Eq. (1). Throws InputError when `line` is not one of the scanner's lines.
  Eigen::Vector3d Point(int line, double theta1, double theta3, double r4) const;
  // Pose of the rotating body at angle theta1 in the station frame: a rotation about Z by theta1.
  // A camera fixed on the body at `body_from_camera` (its pose at theta1 = 0) has
  // station_from_camera = BodyPose(theta1) * body_from_camera.
  static Eigen::Matrix4d BodyPose(double theta1);
};

}  // namespace stationreg
