#include <gtest/gtest.h>

#include "core/common/error.h"
#include "core/sensor/camera.h"

namespace stationreg {
namespace {

PinholeCamera Camera(std::array<double, 5> d) {
  PinholeCamera c;
  c.id = "c";
  c.width = 1280;
  c.height = 960;
  c.fx = 1000;
  c.fy = 990;
  c.cx = 642.3;
  c.cy = 477.9;
  c.distortion = d;
  return c;
}

// Strong barrel distortion with tangential terms, like a wide-angle lens, still monotonic over the
// image.
const std::array<double, 5> kStrong = {-0.32, 0.12, 0.0015, -0.0012, -0.02};

TEST(Camera, ProjectUnprojectRoundTripOverTheWholeImage) {
  for (const auto& d : {std::array<double, 5>{0, 0, 0, 0, 0}, kStrong}) {
    const PinholeCamera c = Camera(d);
    double worst = 0;
    for (double v = -0.49; v <= c.height - 0.51; v += c.height / 24.0) {
      for (double u = -0.49; u <= c.width - 0.51; u += c.width / 32.0) {
        const Eigen::Vector3d ray = c.Unproject({u, v});
        ASSERT_NEAR(ray.norm(), 1.0, 1e-12);
        for (double depth : {0.5, 7.0}) {
          Eigen::Vector2d px;
          ASSERT_TRUE(c.Project(ray * depth / ray.z(), &px));
          worst = std::max(worst, (px - Eigen::Vector2d(u, v)).norm());
        }
      }
    }
    EXPECT_LT(worst, 1e-9) << "distortion k1 = " << d[0];
  }
}

TEST(Camera, UndistortPixelInvertsTheDistortion) {
  const PinholeCamera c = Camera(kStrong);
  double worst = 0;
  for (double v = 0; v < c.height; v += 40) {
    for (double u = 0; u < c.width; u += 40) {
      const Eigen::Vector2d ideal = c.UndistortPixel({u, v});
      // Back through the model: normalised coordinates of the ideal pixel, then distort.
      const Eigen::Vector2d xy((ideal.x() - c.cx) / c.fx, (ideal.y() - c.cy) / c.fy);
      worst = std::max(worst, (c.NormalizedToPixel(xy) - Eigen::Vector2d(u, v)).norm());
    }
  }
  EXPECT_LT(worst, 1e-9);
  // The principal point is a fixed point; barrel distortion pulls the corner in, so undistorting
  // moves it outwards.
  EXPECT_LT((c.UndistortPixel({c.cx, c.cy}) - Eigen::Vector2d(c.cx, c.cy)).norm(), 1e-9);
  const Eigen::Vector2d corner = c.UndistortPixel({0, 0});
  EXPECT_LT(corner.x(), 0);
  EXPECT_LT(corner.y(), 0);
}

TEST(Camera, ProjectionMatchesHandComputedValues) {
  PinholeCamera c = Camera({0, 0, 0, 0, 0});
  Eigen::Vector2d px;
  ASSERT_TRUE(c.Project({0.2, -0.1, 2.0}, &px));
  EXPECT_NEAR(px.x(), 1000 * 0.1 + 642.3, 1e-12);
  EXPECT_NEAR(px.y(), 990 * -0.05 + 477.9, 1e-12);
  // OpenCV's model: x' = 0.1, y' = -0.05, r2 = 0.0125.
  c.distortion = {0.1, 0.01, 0.001, 0.002, 0.0001};
  const double x = 0.1, y = -0.05, r2 = x * x + y * y;
  const double radial = 1 + 0.1 * r2 + 0.01 * r2 * r2 + 0.0001 * r2 * r2 * r2;
  const double xd = x * radial + 2 * 0.001 * x * y + 0.002 * (r2 + 2 * x * x);
  const double yd = y * radial + 0.001 * (r2 + 2 * y * y) + 2 * 0.002 * x * y;
  ASSERT_TRUE(c.Project({0.2, -0.1, 2.0}, &px));
  EXPECT_NEAR(px.x(), 1000 * xd + 642.3, 1e-12);
  EXPECT_NEAR(px.y(), 990 * yd + 477.9, 1e-12);
  EXPECT_FALSE(c.Project({0, 0, -1}, &px));
  EXPECT_FALSE(c.Project({1, 0, 0}, &px));
}

TEST(Camera, InImageUsesPixelCentres) {
  const PinholeCamera c = Camera({0, 0, 0, 0, 0});
  EXPECT_TRUE(c.InImage({0, 0}));
  EXPECT_TRUE(c.InImage({-0.49, -0.49}));
  EXPECT_FALSE(c.InImage({-0.5, 0}));
  EXPECT_TRUE(c.InImage({1279.49, 959.49}));
  EXPECT_FALSE(c.InImage({1279.5, 0}));
}

TEST(Camera, CheckRejectsUnusableIntrinsics) {
  PinholeCamera c = Camera({0, 0, 0, 0, 0});
  EXPECT_NO_THROW(c.Check());
  c.fx = 0;
  EXPECT_THROW(c.Check(), InputError);
  c = Camera({0, 0, 0, 0, 0});
  c.width = 0;
  EXPECT_THROW(c.Check(), InputError);
  c = Camera({0, std::nan(""), 0, 0, 0});
  try {
    c.Check();
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("camera 'c'"), std::string::npos);
  }
}

}  // namespace
}  // namespace stationreg
