#include "core/sensor/hybrid_scanner.h"

#include <cmath>

#include "core/common/error.h"

namespace stationreg {

Eigen::Vector3d HybridScanner::Point(int line, double t1, double t3, double r4) const {
  if (line < 0 || line >= static_cast<int>(lines.size())) {
    throw InputError("scanner '" + id + "': line " + std::to_string(line) + " does not exist (it has " +
                     std::to_string(lines.size()) + " lines)");
  }
  const LineScannerMount& m = lines[line];
  const double c1 = std::cos(t1), s1 = std::sin(t1), c3 = std::cos(t3), s3 = std::sin(t3);
  return {m.r2 * c1 + m.d3 * s1 + r4 * c1 * c3, m.r2 * s1 - m.d3 * c1 + r4 * s1 * c3, m.d1 + r4 * s3};
}

Eigen::Matrix4d HybridScanner::BodyPose(double theta1) {
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T.topLeftCorner<3, 3>() = Eigen::AngleAxisd(theta1, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  return T;
}

}  // namespace stationreg
