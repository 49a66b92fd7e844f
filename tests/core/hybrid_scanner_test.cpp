#include <gtest/gtest.h>

#include <cmath>

#include "core/common/error.h"
#include "core/sensor/hybrid_scanner.h"

namespace stationreg {
namespace {

HybridScanner Scanner() {
  HybridScanner s;
  s.id = "hybrid";
  s.lines = {{0.85, 0.12, 0.20}, {1.10, -0.05, 0.30}};
  return s;
}

TEST(HybridScanner, EquationOneAtHandComputedAngles) {
  const HybridScanner s = Scanner();
  // theta1 = 0, theta3 = 0: X = r2 + r4, Y = -d3, Z = d1.
  Eigen::Vector3d p = s.Point(0, 0, 0, 5.0);
  EXPECT_NEAR(p.x(), 5.2, 1e-12);
  EXPECT_NEAR(p.y(), -0.12, 1e-12);
  EXPECT_NEAR(p.z(), 0.85, 1e-12);
  // theta1 = 90 deg: X = d3, Y = r2 + r4 cos(t3); theta3 = 30 deg: Z = d1 + r4 / 2.
  p = s.Point(0, M_PI / 2, M_PI / 6, 4.0);
  EXPECT_NEAR(p.x(), 0.12, 1e-12);
  EXPECT_NEAR(p.y(), 0.20 + 4.0 * std::sqrt(3.0) / 2, 1e-12);
  EXPECT_NEAR(p.z(), 0.85 + 2.0, 1e-12);
  // theta1 = 180 deg, theta3 = -90 deg (straight down): X = -r2, Y = d3, Z = d1 - r4.
  p = s.Point(0, M_PI, -M_PI / 2, 0.5);
  EXPECT_NEAR(p.x(), -0.20, 1e-12);
  EXPECT_NEAR(p.y(), 0.12, 1e-12);
  EXPECT_NEAR(p.z(), 0.35, 1e-12);
  // Line 1 has its own offsets; theta1 = 45 deg, theta3 = 60 deg, r4 = 2:
  // X = 0.3 c + (-0.05) s + 2 c * 0.5, Y = 0.3 s + 0.05 c + 2 s * 0.5 with c = s = sqrt(2)/2.
  const double c = std::sqrt(2.0) / 2;
  p = s.Point(1, M_PI / 4, M_PI / 3, 2.0);
  EXPECT_NEAR(p.x(), 0.3 * c - 0.05 * c + 1.0 * c, 1e-12);
  EXPECT_NEAR(p.y(), 0.3 * c + 0.05 * c + 1.0 * c, 1e-12);
  EXPECT_NEAR(p.z(), 1.10 + 2.0 * std::sqrt(3.0) / 2, 1e-12);
}

TEST(HybridScanner, PointsOfOneSweepLieOnTheRotatedScanPlane) {
  // For fixed theta1 the measured points lie in the vertical plane through the line scanner,
  // at horizontal distance r2 + r4 cos(theta3) along the body's heading.
  const HybridScanner s = Scanner();
  const double t1 = 0.7;
  const Eigen::Vector3d heading(std::cos(t1), std::sin(t1), 0), side(std::sin(t1), -std::cos(t1), 0);
  for (double t3 = -1.2; t3 < 1.2; t3 += 0.3) {
    const Eigen::Vector3d p = s.Point(0, t1, t3, 3.0);
    EXPECT_NEAR(p.dot(side), 0.12, 1e-12);
    EXPECT_NEAR(p.dot(heading), 0.20 + 3.0 * std::cos(t3), 1e-12);
  }
}

TEST(HybridScanner, BodyPoseIsTheRotationAboutZ) {
  const Eigen::Matrix4d T = HybridScanner::BodyPose(M_PI / 2);
  EXPECT_NEAR((T.topLeftCorner<3, 3>() * Eigen::Vector3d::UnitX() - Eigen::Vector3d::UnitY()).norm(), 0, 1e-12);
  const Eigen::Vector3d t = T.topRightCorner<3, 1>();
  EXPECT_TRUE(t.isZero());
  // The camera's pose implied by the kinematics: body pose at theta1 times the mounting.
  Eigen::Matrix4d body_from_camera = Eigen::Matrix4d::Identity();
  body_from_camera.topRightCorner<3, 1>() = Eigen::Vector3d(0.2, 0.0, 1.0);
  const Eigen::Matrix4d station_from_camera = HybridScanner::BodyPose(M_PI) * body_from_camera;
  EXPECT_NEAR((station_from_camera.topRightCorner<3, 1>() - Eigen::Vector3d(-0.2, 0, 1.0)).norm(), 0, 1e-12);
}

TEST(HybridScanner, UnknownLineIsAnError) {
  const HybridScanner s = Scanner();
  EXPECT_THROW(s.Point(2, 0, 0, 1), InputError);
  EXPECT_THROW(s.Point(-1, 0, 0, 1), InputError);
}

}  // namespace
}  // namespace stationreg
