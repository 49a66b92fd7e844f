#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <limits>
#include <opencv2/imgcodecs.hpp>

#include "core/common/error.h"
#include "core/io/project_io.h"
#include "core/station/texture.h"
#include "tests/test_support.h"

namespace stationreg {
namespace {

PinholeCamera SmallCamera() {
  PinholeCamera c;
  c.id = "cam";
  c.width = 200;
  c.height = 150;
  c.fx = c.fy = 150;
  c.cx = 99.5;
  c.cy = 74.5;
  return c;
}

// The point -> image maps kept (the tests read each point's image and pixel).
TextureOptions PointMaps() {
  TextureOptions o;
  o.point_maps = true;
  return o;
}

// An image whose colour encodes the pixel: red = x, green = y, blue = 77 (BGR storage).
cv::Mat CoordinateImage(int w, int h) {
  cv::Mat m(h, w, CV_8UC3);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) m.at<cv::Vec3b>(y, x) = cv::Vec3b(77, uint8_t(y), uint8_t(x));
  return m;
}

// A 0.6 m square at z = 2 in front of a 3 m square at z = 4, both facing the camera at the origin.
struct Scene {
  Project project;
  Station station;
  size_t near_count = 0;
};

Scene MakeScene() {
  Scene s;
  s.project.cameras["cam"] = SmallCamera();
  Cloud& c = s.station.cloud;
  for (double y = -0.3; y <= 0.3 + 1e-9; y += 0.008)
    for (double x = -0.3; x <= 0.3 + 1e-9; x += 0.008) c.positions.emplace_back(float(x), float(y), 2.0f);
  s.near_count = c.size();
  for (double y = -1.5; y <= 1.5 + 1e-9; y += 0.015)
    for (double x = -1.5; x <= 1.5 + 1e-9; x += 0.015) c.positions.emplace_back(float(x), float(y), 4.0f);
  s.station.id = "S";
  StationImage im;
  im.path = "synthetic.png";
  im.camera = "cam";
  im.image = CoordinateImage(200, 150);
  s.station.images.push_back(im);
  return s;
}

// A scan around the camera (profiles of a sphere, in scan order, so blocks of consecutive points straddle the
// edges of the view): every point the distorted camera model puts inside the image is seen and coloured, every
// other point keeps no image, whatever blocks of points the colouring skips as out of view.
TEST(Texture, EveryPointInsideADistortedViewIsColouredWhenBlocksAreSkipped) {
  const std::array<double, 5> distortions[] = {
      {0, 0, 0, 0, 0}, {-0.06, 0.012, 0.0004, -0.0003, 0}, {0.2, 0.05, -0.002, 0.001, 0.01}};
  for (const auto& distortion : distortions) {
    const double k1 = distortion[0];
    Project project;
    PinholeCamera cam = SmallCamera();
    cam.distortion = distortion;
    project.cameras["cam"] = cam;
    Station st;
    st.id = "S";
    // A profile per azimuth step, each sweeping the elevation: a 6 m sphere about a camera 0.3 m off its centre.
    for (int a = 0; a < 720; ++a)
      for (int e = 0; e < 2048; ++e) {
        const double az = a * M_PI / 360, el = -M_PI / 2 + (e + 0.5) * M_PI / 2048;
        st.cloud.positions.emplace_back(float(6 * std::cos(el) * std::cos(az)), float(6 * std::cos(el) * std::sin(az)),
                                        float(6 * std::sin(el)));
      }
    StationImage im;
    im.path = "synthetic.png";
    im.camera = "cam";
    im.image = CoordinateImage(200, 150);
    // Looking along +x (camera z) from 0.3 m up, tilted a little.
    Eigen::Matrix3d R;
    R.col(0) = Eigen::Vector3d(0, -1, 0);
    R.col(1) = Eigen::Vector3d(std::sin(0.2), 0, -std::cos(0.2));
    R.col(2) = Eigen::Vector3d(std::cos(0.2), 0, std::sin(0.2));
    im.station_from_camera.topLeftCorner<3, 3>() = R;
    im.station_from_camera.topRightCorner<3, 1>() = Eigen::Vector3d(0, 0, 0.3);
    st.images.push_back(im);
    // Occlusion is not what this tests: every point of the sphere counts as in front.
    TextureOptions options = PointMaps();
    options.occlusion_abs_m = 1.0;
    const TextureMaps maps = ColourStation(project, st, options);
    const Mat4 camera_from_station = InverseRigid(im.station_from_camera);
    size_t inside = 0;
    for (size_t i = 0; i < st.cloud.size(); ++i) {
      const Eigen::Vector3d pc = camera_from_station.topLeftCorner<3, 3>() * st.cloud.positions[i].cast<double>() +
                                 camera_from_station.topRightCorner<3, 1>();
      Eigen::Vector2d px;
      const double x = pc.x() / pc.z(), y = pc.y() / pc.z();
      // The colouring's own field-of-view limit for a distorted camera (where the polynomial folds back).
      const double fov2 = 4.0 * ((200.0 * 200.0) / (150.0 * 150.0) + (150.0 * 150.0) / (150.0 * 150.0));
      const bool in = pc.z() > 0 && (!cam.HasDistortion() || x * x + y * y <= fov2) && cam.Project(pc, &px) &&
                      px.x() > -0.5 && px.y() > -0.5 && px.x() < 199.5 && px.y() < 149.5;
      inside += in ? 1 : 0;
      ASSERT_EQ(maps.point_image[i], in ? 0 : -1) << "k1 " << k1 << " point " << i;
    }
    EXPECT_GT(inside, 1000u);
    EXPECT_EQ(maps.visible_points[0], inside);
  }
}

TEST(Texture, OccludedPointsTakeNoColourAndVisibleOnesMatchTheImage) {
  Scene s = MakeScene();
  const TextureMaps maps = ColourStation(s.project, s.station, PointMaps());
  const Cloud& c = s.station.cloud;
  ASSERT_EQ(maps.point_image.size(), c.size());
  ASSERT_EQ(c.colors.size(), c.size());
  size_t occluded = 0, far_visible = 0;
  for (size_t i = 0; i < c.size(); ++i) {
    const Eigen::Vector3f& p = c.positions[i];
    if (i < s.near_count) {
      ASSERT_EQ(maps.point_image[i], 0) << "near point " << i << " must be visible";
    } else if (std::abs(p.x() / 4) < 0.3 / 2 - 0.02 && std::abs(p.y() / 4) < 0.3 / 2 - 0.02) {
      // Behind the near square (with a margin of a few pixels for the splats).
      ASSERT_EQ(maps.point_image[i], -1) << "far point " << i << " is hidden";
      EXPECT_EQ(c.colors[i], (Rgb{128, 128, 128}));
      ++occluded;
      continue;
    }
    if (maps.point_image[i] < 0) continue;
    if (i >= s.near_count) ++far_visible;
    // The colour encodes the pixel it came from.
    const float u = maps.point_u[i], v = maps.point_v[i];
    EXPECT_NEAR(c.colors[i][0], u, 1.01) << i;
    EXPECT_NEAR(c.colors[i][1], v, 1.01) << i;
    EXPECT_EQ(c.colors[i][2], 77);
    // point_u/v is the point's projection.
    EXPECT_NEAR(u, 150 * p.x() / p.z() + 99.5, 1e-3);
    EXPECT_NEAR(v, 150 * p.y() / p.z() + 74.5, 1e-3);
  }
  EXPECT_GT(occluded, 500u);
  EXPECT_GT(far_visible, 10000u);
  EXPECT_EQ(maps.visible_points[0], s.near_count + far_visible);
  EXPECT_EQ(maps.coloured_points, s.near_count + far_visible);
}

TEST(Texture, PixelToPointToPixelRoundTripIsExact) {
  Scene s = MakeScene();
  const TextureMaps maps = ColourStation(s.project, s.station, PointMaps());
  const PixelPointMap& m = maps.image_maps[0];
  ASSERT_EQ(m.width(), 200);
  ASSERT_EQ(m.height(), 150);
  const PinholeCamera cam = SmallCamera();
  size_t mapped = 0;
  for (int y = 0; y < m.height(); ++y) {
    for (int x = 0; x < m.width(); ++x) {
      const int32_t i = m.At(x, y);
      if (i < 0) continue;
      ++mapped;
      Eigen::Vector2d px;
      ASSERT_TRUE(cam.Project(s.station.cloud.positions[i].cast<double>(), &px));
      ASSERT_EQ(int(std::floor(px.x() + 0.5)), x);
      ASSERT_EQ(int(std::floor(px.y() + 0.5)), y);
      ASSERT_EQ(m.PointAt(x, y, 2.0), i);
      // The map holds only visible points: none from behind the near square.
      const float z = s.station.cloud.positions[i].z();
      EXPECT_LE(z, m.depth()[size_t(y) * m.width() + x] + 0.1f);
    }
  }
  EXPECT_GT(mapped, 10000u);
  // Depth of the visible surface: the near square in the centre, the far one beside it, none at the border.
  EXPECT_FLOAT_EQ(m.depth()[size_t(75) * 200 + 100], 2.0f);
  EXPECT_FLOAT_EQ(m.depth()[size_t(75) * 200 + 150], 4.0f);
  EXPECT_TRUE(std::isinf(m.depth()[size_t(75) * 200 + 5]));
  EXPECT_EQ(m.At(5, 75), -1);
  EXPECT_EQ(m.PointAt(5, 75, 2.0), -1);
  EXPECT_EQ(m.PointAt(-50, -50, 3.0), -1);
  // Off-grid queries find the nearest mapped pixel within the radius.
  const int32_t near = m.PointAt(100.3, 75.2, 2.0);
  EXPECT_GE(near, 0);
}

TEST(Texture, BestViewIsTheMostCentralImage) {
  Scene s = MakeScene();
  StationImage side = s.station.images[0];
  side.path = "side.png";
  side.station_from_camera(0, 3) = 0.4;  // camera moved 0.4 m to the right
  side.image = cv::Mat(150, 200, CV_8UC3, cv::Scalar(0, 0, 255));
  s.station.images.push_back(side);
  const TextureMaps maps = ColourStation(s.project, s.station, PointMaps());
  size_t centre = 0;  // the near point closest to the optical axis
  for (size_t i = 0; i < s.near_count; ++i) {
    if (s.station.cloud.positions[i].head<2>().norm() < s.station.cloud.positions[centre].head<2>().norm()) centre = i;
  }
  ASSERT_LT(s.station.cloud.positions[centre].head<2>().norm(), 0.01f);
  EXPECT_EQ(maps.point_image[centre], 0);
  EXPECT_GT(maps.visible_points[1], 0u);
  // A point right of the first image's centre is seen more centrally from the moved camera.
  bool found = false;
  for (size_t i = 0; i < s.near_count; ++i) {
    const auto& p = s.station.cloud.positions[i];
    if (std::abs(p.x() - 0.296f) < 0.005f && std::abs(p.y()) < 0.005f) {
      EXPECT_EQ(maps.point_image[i], 1);
      EXPECT_EQ(s.station.cloud.colors[i], (Rgb{255, 0, 0}));
      found = true;
    }
  }
  EXPECT_TRUE(found);
}

TEST(Texture, CameraThatSeesNothingIsNotAnError) {
  Scene s = MakeScene();
  StationImage back = s.station.images[0];
  back.path = "back.png";
  back.station_from_camera.topLeftCorner<3, 3>() = Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitY()).toRotationMatrix();
  s.station.images.push_back(back);
  const TextureMaps maps = ColourStation(s.project, s.station, PointMaps());
  ASSERT_EQ(maps.visible_points.size(), 2u);
  EXPECT_GT(maps.visible_points[0], 0u);
  EXPECT_EQ(maps.visible_points[1], 0u);
  for (int32_t k : maps.point_image) EXPECT_NE(k, 1);
}

TEST(Texture, WithoutPointMapsTheColoursAndImageMapsAreTheSame) {
  Scene a = MakeScene(), b = MakeScene();
  const TextureMaps with = ColourStation(a.project, a.station, PointMaps());
  const TextureMaps without = ColourStation(b.project, b.station);
  EXPECT_TRUE(without.point_image.empty());
  EXPECT_TRUE(without.point_u.empty());
  EXPECT_TRUE(without.point_v.empty());
  ASSERT_EQ(with.point_image.size(), a.station.cloud.size());
  EXPECT_EQ(a.station.cloud.colors, b.station.cloud.colors);
  EXPECT_EQ(with.visible_points, without.visible_points);
  size_t coloured = 0;
  for (int32_t k : with.point_image) coloured += k >= 0 ? 1 : 0;
  EXPECT_GT(coloured, a.near_count);
  EXPECT_EQ(with.coloured_points, coloured);
  EXPECT_EQ(without.coloured_points, coloured);
  for (int y = 0; y < 150; ++y)
    for (int x = 0; x < 200; ++x) ASSERT_EQ(with.image_maps[0].At(x, y), without.image_maps[0].At(x, y));
}

TEST(Texture, ResultDoesNotDependOnThreadCount) {
  Scene a = MakeScene(), b = MakeScene();
  StationImage second = a.station.images[0];
  second.station_from_camera =
      MakeRigid(Eigen::AngleAxisd(0.1, Eigen::Vector3d::UnitY()).toRotationMatrix(), Vec3(0.2, -0.1, 0.3));
  a.station.images.push_back(second);
  b.station.images.push_back(second);
  TextureOptions one = PointMaps(), three = PointMaps();
  one.threads = 1;
  three.threads = 3;
  const TextureMaps ma = ColourStation(a.project, a.station, one);
  const TextureMaps mb = ColourStation(b.project, b.station, three);
  EXPECT_EQ(ma.point_image, mb.point_image);
  EXPECT_EQ(ma.visible_points, mb.visible_points);
  EXPECT_EQ(a.station.cloud.colors, b.station.cloud.colors);
  for (size_t k = 0; k < 2; ++k) {
    for (int y = 0; y < 150; ++y)
      for (int x = 0; x < 200; ++x) ASSERT_EQ(ma.image_maps[k].At(x, y), mb.image_maps[k].At(x, y));
    EXPECT_EQ(ma.image_maps[k].depth(), mb.image_maps[k].depth());
  }
}

TEST(Texture, DistortedCameraProjectsLikeTheCameraModel) {
  Scene s = MakeScene();
  PinholeCamera cam = SmallCamera();
  cam.distortion = {-0.25, 0.08, 0.001, -0.002, 0.0};
  s.project.cameras["cam"] = cam;
  const TextureMaps maps = ColourStation(s.project, s.station, PointMaps());
  size_t checked = 0;
  for (size_t i = 0; i < s.station.cloud.size(); i += 7) {
    if (maps.point_image[i] != 0) continue;
    Eigen::Vector2d px;
    ASSERT_TRUE(cam.Project(s.station.cloud.positions[i].cast<double>(), &px));
    EXPECT_NEAR(maps.point_u[i], px.x(), 1e-3);
    EXPECT_NEAR(maps.point_v[i], px.y(), 1e-3);
    ++checked;
  }
  EXPECT_GT(checked, 1000u);
}

TEST(Texture, ImageOfTheWrongSizeNamesImageAndStation) {
  Scene s = MakeScene();
  s.station.images[0].image = CoordinateImage(100, 100);
  try {
    ColourStation(s.project, s.station, PointMaps());
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("synthetic.png"), std::string::npos) << msg;
    EXPECT_NE(msg.find("station 'S'"), std::string::npos) << msg;
    EXPECT_NE(msg.find("100x100"), std::string::npos) << msg;
  }
}

TEST(Texture, PointsNoImageSeesKeepTheirColour) {
  Scene s = MakeScene();
  s.station.cloud.colors.assign(s.station.cloud.size(), Rgb{1, 2, 3});
  const TextureMaps maps = ColourStation(s.project, s.station, PointMaps());
  for (size_t i = 0; i < s.station.cloud.size(); ++i) {
    if (maps.point_image[i] < 0) {
      ASSERT_EQ(s.station.cloud.colors[i], (Rgb{1, 2, 3}));
    }
  }
}

TEST(Texture, EmptyCloudAndStationWithoutImages) {
  Scene s = MakeScene();
  s.station.cloud = Cloud();
  TextureMaps maps = ColourStation(s.project, s.station, PointMaps());
  EXPECT_EQ(maps.coloured_points, 0u);
  EXPECT_EQ(maps.visible_points, std::vector<size_t>{0});
  Scene t = MakeScene();
  t.station.images.clear();
  maps = ColourStation(t.project, t.station, PointMaps());
  EXPECT_TRUE(maps.image_maps.empty());
  EXPECT_EQ(maps.coloured_points, 0u);
  ASSERT_EQ(t.station.cloud.colors.size(), t.station.cloud.size());
  EXPECT_EQ(t.station.cloud.colors[0], (Rgb{128, 128, 128}));
}

TEST(Texture, OptionsCheckRejectsBadValues) {
  TextureOptions o;
  EXPECT_NO_THROW(o.Check());
  o.splat_radius_px = -1;
  EXPECT_THROW(o.Check(), InputError);
  o = TextureOptions();
  o.occlusion_abs_m = std::nan("");
  EXPECT_THROW(o.Check(), InputError);
  o = TextureOptions();
  o.threads = -2;
  EXPECT_THROW(o.Check(), InputError);
}

// A real RGB-D station: depth back-projected with the depth camera (fx 585), coloured from its
// own photo with the colour camera (fx 525), as the shared rgbd_projects.py lays it out.
TEST(Texture, RealSevenScenesStationColoursFromItsOwnPhoto) {
  STATIONREG_REQUIRE_SHARED("7scenes-redkitchen", dir);
  const std::string frames = dir + "/frames/frame-000000";
  const std::string json = R"({"format": "stationreg-project", "version": 1,
    "cameras": {"cam": {"model": "pinhole", "width": 640, "height": 480, "fx": 585, "fy": 585, "cx": 320, "cy": 240,
                        "distortion": [0, 0, 0, 0, 0]},
                "color": {"model": "pinhole", "width": 640, "height": 480, "fx": 525, "fy": 525, "cx": 320, "cy": 240,
                          "distortion": [0, 0, 0, 0, 0]}},
    "stations": [{"id": "a", "cloud": {"depth": ")" +
                           frames + R"(.depth.png", "camera": "cam", "depth_scale": 1000, "max_depth": 5.0},
                  "images": [{"path": ")" +
                           frames + R"(.color.jpg", "camera": "color",
                              "station_from_camera": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]}]}]})";
  Project p = ParseProject(json, test::ScratchDir("seven") + "/p.stationreg.json");
  Station& s = p.stations[0];
  LoadStationData(p, s);
  ASSERT_GT(s.cloud.size(), 200000u);
  const TextureMaps maps = ColourStation(p, s, PointMaps());
  EXPECT_GT(maps.coloured_points, s.cloud.size() * 9 / 10);
  EXPECT_GT(maps.visible_points[0], s.cloud.size() * 9 / 10);
  const PinholeCamera& cam = *p.cameras.at("color").pinhole();
  const PixelPointMap& m = maps.image_maps[0];
  size_t mapped = 0;
  for (int y = 0; y < m.height(); ++y) {
    for (int x = 0; x < m.width(); ++x) {
      const int32_t i = m.At(x, y);
      if (i < 0) continue;
      ++mapped;
      Eigen::Vector2d px;
      ASSERT_TRUE(cam.Project(s.cloud.positions[i].cast<double>(), &px));
      ASSERT_EQ(int(std::floor(px.x() + 0.5)), x);
      ASSERT_EQ(int(std::floor(px.y() + 0.5)), y);
    }
  }
  // The depth camera's wider focal length puts its points on most colour pixels.
  EXPECT_GT(mapped, size_t(640 * 480) * 7 / 10);
  // Colours are the photo's, sampled where each point projects.
  const cv::Mat& img = s.images[0].image;
  double diff = 0;
  size_t n = 0;
  for (size_t i = 0; i < s.cloud.size(); i += 97) {
    if (maps.point_image[i] != 0) continue;
    const int x = int(std::floor(maps.point_u[i] + 0.5)), y = int(std::floor(maps.point_v[i] + 0.5));
    const cv::Vec3b bgr = img.at<cv::Vec3b>(y, x);
    diff += std::abs(int(s.cloud.colors[i][0]) - bgr[2]) + std::abs(int(s.cloud.colors[i][1]) - bgr[1]) +
            std::abs(int(s.cloud.colors[i][2]) - bgr[0]);
    ++n;
  }
  ASSERT_GT(n, 1000u);
  EXPECT_LT(diff / (3 * n), 10.0);
}

}  // namespace
}  // namespace stationreg
