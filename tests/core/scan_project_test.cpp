// Scanner files in projects: camera models, scan entries, the scan's grid as a panorama, `import`,
// and full precision from import through registration to every export format.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "core/common/error.h"
#include "core/io/cloud_io.h"
#include "core/io/las_read.h"
#include "core/io/project_io.h"
#include "core/io/scan_files.h"
#include "core/io/scan_files_import.h"
#include "core/pipeline/export.h"
#include "core/pipeline/pipeline.h"
#include "core/station/texture.h"
#include "tests/core/plane_scenes.h"
#include "tests/test_support.h"

namespace stationreg {
namespace {

constexpr double kPi = 3.14159265358979323846;

void WriteText(const std::string& path, const std::string& text) { std::ofstream(path, std::ios::binary) << text; }

std::string ReadText(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

TEST(CameraModels, SphericalAndCylindricalProjectAndUnprojectBothWays) {
  SphericalCamera s;
  s.width = 720;
  s.height = 360;
  s.pixel_width = 2 * kPi / 720;
  s.pixel_height = kPi / 360;
  const Camera sph(s, "pano");
  CylindricalCamera c;
  c.width = 720;
  c.height = 300;
  c.pixel_width = 2 * kPi / 720;
  c.pixel_height = 0.01;
  c.radius = 1.0;
  c.principal_point_y = 150;
  const Camera cyl(c, "cyl");
  for (const Camera* cam : {&sph, &cyl}) {
    cam->Check();
    for (const Vec3 p : {Vec3(3, 1, 0.5), Vec3(-2, -4, -1), Vec3(0.5, -0.1, 0.2), Vec3(-5, 0.01, 0.3)}) {
      Eigen::Vector2d px;
      double depth = 0;
      ASSERT_TRUE(cam->Project(p, &px, &depth)) << cam->id;
      EXPECT_TRUE(cam->InImage(px)) << cam->id << " " << px.transpose();
      EXPECT_NEAR(depth, p.norm(), 1e-12);
      const Vec3 ray = cam->Unproject(px);
      EXPECT_NEAR(ray.dot(p.normalized()), 1.0, 1e-12) << cam->id;
    }
  }
  // Conventions: the image centre looks along +x, azimuth grows to the left, up is up.
  Eigen::Vector2d px;
  ASSERT_TRUE(sph.Project(Vec3(1, 0, 0), &px));
  EXPECT_NEAR(px.x(), 359.5, 1e-9);
  EXPECT_NEAR(px.y(), 179.5, 1e-9);
  ASSERT_TRUE(sph.Project(Vec3(0, 1, 0), &px));
  EXPECT_NEAR(px.x(), 179.5, 1e-9);
  ASSERT_TRUE(sph.Project(Vec3(1, 0, 1), &px));
  EXPECT_NEAR(px.y(), 89.5, 1e-9);
  // Behind (-x) wraps across the seam into the image.
  ASSERT_TRUE(sph.Project(Vec3(-1, -1e-9, 0), &px));
  EXPECT_TRUE(sph.InImage(px));
  EXPECT_EQ(std::string(sph.ModelName()), "spherical");
  SphericalCamera bad = s;
  bad.pixel_width = 1;
  EXPECT_THROW(Camera(bad, "bad").Check(), InputError);
}

TEST(CameraModels, ProjectFileKeepsEveryModelAndTheScanEntry) {
  const std::string json = R"({
    "format": "stationreg-project", "version": 1,
    "cameras": {
      "pano": { "model": "spherical", "width": 720, "height": 360, "pixel_width": 0.008726646, "pixel_height": 0.008726646 },
      "cyl": { "model": "cylindrical", "width": 100, "height": 50, "pixel_width": 0.01, "pixel_height": 0.005,
               "radius": 1.5, "principal_point_y": 25 },
      "cam0": { "model": "pinhole", "width": 64, "height": 48, "fx": 50, "fy": 50, "cx": 32, "cy": 24 } },
    "stations": [
      { "id": "A", "cloud": { "path": "job.ptx", "scan": 1 }, "images": [ { "scan_grid": true },
        { "path": "a.jpg", "camera": "pano" } ] },
      { "id": "B", "cloud": { "path": "b.e57" } } ] })";
  const Project p = ParseProject(json, "/tmp/x.stationreg.json");
  ASSERT_EQ(p.cameras.size(), 3u);
  EXPECT_EQ(p.cameras.at("pano").model(), CameraModel::kSpherical);
  EXPECT_EQ(p.cameras.at("cyl").model(), CameraModel::kCylindrical);
  EXPECT_NEAR(p.cameras.at("cyl").cylindrical()->radius, 1.5, 1e-12);
  EXPECT_EQ(p.stations[0].source.scan, 1);
  EXPECT_EQ(p.stations[1].source.scan, 0);
  ASSERT_EQ(p.stations[0].images.size(), 2u);
  EXPECT_TRUE(p.stations[0].images[0].scan_grid);
  const Project back = ParseProject(ProjectToJson(p), "/tmp/x.stationreg.json");
  EXPECT_EQ(back.cameras.at("pano").spherical()->width, 720);
  EXPECT_NEAR(back.cameras.at("pano").spherical()->pixel_height, 0.008726646, 1e-15);
  EXPECT_NEAR(back.cameras.at("cyl").cylindrical()->principal_point_y, 25, 1e-12);
  EXPECT_EQ(back.stations[0].source.scan, 1);
  EXPECT_TRUE(back.stations[0].images[0].scan_grid);
  EXPECT_EQ(back.stations[0].images[1].camera, "pano");

  auto error = [&](const std::string& j) {
    try {
      ParseProject(j, "p.stationreg.json");
    } catch (const InputError& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  const std::string head = R"({"format": "stationreg-project", "version": 1, "cameras": {)";
  EXPECT_NE(error(head + R"("c": {"model": "fisheye", "width": 2, "height": 2}}, "stations": []})")
                .find("unknown camera model 'fisheye' (supported: pinhole, spherical, cylindrical)"),
            std::string::npos);
  EXPECT_NE(error(head + R"("c": {"model": "spherical", "width": 2, "height": 2, "pixel_width": 0}}, "stations": []})")
                .find("cameras.c.pixel_width: must be positive"),
            std::string::npos);
  EXPECT_NE(error(R"({"format": "stationreg-project", "version": 1, "stations": [
                       {"id": "A", "cloud": {"path": "a.ptx", "scan": -1}}]})")
                .find("stations[0].cloud.scan: must be 0 or more"),
            std::string::npos);
}

// A synthetic structured scan: a full turn of `columns` directions by `rows` elevations from the
// scanner at the origin inside a box room, column 0 at azimuth -pi, row 0 at the bottom (PTX-like).
void StructuredRoom(int columns, int rows, Cloud* cloud, ScanGrid* grid) {
  grid->Reset(rows, columns);
  for (int c = 0; c < columns; ++c) {
    for (int r = 0; r < rows; ++r) {
      const double az = -kPi + (c + 0.5) * 2 * kPi / columns;
      const double el = -0.8 + 1.6 * (r + 0.5) / rows;
      const Vec3 d(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
      // Room walls at x = +-4, y = +-3, floor z = -1.5, ceiling z = 2.
      double t = 1e9;
      for (int k = 0; k < 3; ++k) {
        const double lim[3] = {4, 3, d.z() < 0 ? 1.5 : 2.0};
        if (std::abs(d[k]) > 1e-9) t = std::min(t, lim[k] / std::abs(d[k]));
      }
      if (r == rows - 1 && c % 7 == 0) continue;  // a few no-returns
      (*grid).point[size_t(r) * columns + c] = int32_t(cloud->positions.size());
      cloud->positions.push_back((d * t).cast<float>());
      cloud->intensity.push_back(float(0.2 + 0.6 * std::abs(std::sin(3 * az)) * (0.5 + 0.5 * std::cos(5 * el))));
    }
  }
}

TEST(ScanPanorama, GridPixelsAreTheirPointsOrientedUpAndAroundWithTheSeamRepeated) {
  Cloud cloud;
  ScanGrid grid;
  StructuredRoom(360, 90, &cloud, &grid);
  const ScanPanorama pano = MakeScanPanorama(cloud, grid);
  ASSERT_GT(pano.wrap_columns, 0);  // a full turn
  EXPECT_EQ(pano.image.cols, 360 + pano.wrap_columns);
  EXPECT_EQ(pano.image.rows, 90);
  // Up is up: the top row holds the highest elevations; azimuth falls to the right.
  int checked = 0;
  for (int x = 0; x < 360; x += 17) {
    const int32_t top = pano.map.At(x, 1), bottom = pano.map.At(x, 88);
    ASSERT_GE(top, 0);
    ASSERT_GE(bottom, 0);
    const auto& pt = cloud.positions[top];
    const auto& pb = cloud.positions[bottom];
    EXPECT_GT(std::atan2(pt.z(), std::hypot(pt.x(), pt.y())), std::atan2(pb.z(), std::hypot(pb.x(), pb.y())));
    const int32_t next = pano.map.At(x + 1, 45);
    const auto& a = cloud.positions[pano.map.At(x, 45)];
    const auto& b = cloud.positions[next];
    double d = std::atan2(b.y(), b.x()) - std::atan2(a.y(), a.x());
    if (d > kPi) d -= 2 * kPi;
    if (d < -kPi) d += 2 * kPi;
    EXPECT_LT(d, 0);
    ++checked;
  }
  EXPECT_GT(checked, 10);
  // Every measured point is exactly one pixel of the first turn; the repeated columns map to the
  // same points as the first columns.
  std::vector<int> seen(cloud.size(), 0);
  for (int y = 0; y < 90; ++y)
    for (int x = 0; x < 360; ++x)
      if (pano.map.At(x, y) >= 0) ++seen[pano.map.At(x, y)];
  for (int v : seen) EXPECT_EQ(v, 1);
  for (int y = 0; y < 90; ++y)
    for (int x = 0; x < pano.wrap_columns; ++x) EXPECT_EQ(pano.map.At(360 + x, y), pano.map.At(x, y));
  EXPECT_NEAR(pano.map.depth()[size_t(45) * pano.image.cols + 10], cloud.positions[pano.map.At(10, 45)].norm(), 1e-4);
}

TEST(ScanPanorama, ColouringWithTheGridImageMapsEveryPointAndKeepsItsColour) {
  Cloud cloud;
  ScanGrid grid;
  StructuredRoom(180, 45, &cloud, &grid);
  cloud.colors.assign(cloud.size(), Rgb{1, 2, 3});
  Project p;
  Station s;
  s.id = "S";
  s.cloud = cloud;
  s.grid = grid;
  StationImage im;
  im.scan_grid = true;
  const ScanPanorama pano = MakeScanPanorama(cloud, grid);
  im.image = pano.image;
  im.wrap_columns = pano.wrap_columns;
  s.images.push_back(im);
  const TextureMaps maps = ColourStation(p, s, {});
  ASSERT_EQ(maps.image_maps.size(), 1u);
  EXPECT_EQ(maps.visible_points[0], cloud.size());
  EXPECT_EQ(s.cloud.colors[5], (Rgb{1, 2, 3}));
}

TEST(ScanPanorama, SphericalPhotoColoursTheCloudWithOcclusion) {
  // A panorama at the origin sees the near wall point and not the one behind it.
  Cloud c;
  c.positions.emplace_back(2, 0, 0);
  c.positions.emplace_back(4, 0, 0);  // hidden behind the first
  c.positions.emplace_back(0, 3, 0);
  for (int i = -5; i <= 5; ++i)
    for (int j = -5; j <= 5; ++j) c.positions.emplace_back(2, 0.01f * i, 0.01f * j);
  SphericalCamera sc;
  sc.width = 720;
  sc.height = 360;
  sc.pixel_width = sc.pixel_height = 2 * kPi / 720;
  Project p;
  p.cameras["pano"] = Camera(sc, "pano");
  Station s;
  s.id = "S";
  s.cloud = c;
  StationImage im;
  im.camera = "pano";
  im.image = cv::Mat(360, 720, CV_8UC3, cv::Scalar(200, 100, 50));
  s.images.push_back(im);
  TextureOptions o;
  o.threads = 1;
  o.point_maps = true;
  const TextureMaps maps = ColourStation(p, s, o);
  EXPECT_EQ(maps.point_image[0], 0);
  EXPECT_EQ(maps.point_image[1], -1);
  EXPECT_EQ(maps.point_image[2], 0);
  EXPECT_EQ(s.cloud.colors[0], (Rgb{50, 100, 200}));
  // pixel -> point lifts the image centre to the near point.
  EXPECT_EQ(maps.image_maps[0].PointAt(359.5, 179.5, 1.0) >= 0, true);
}

// Writes a PTS of `pts` with four decimals (what survey software writes for millimetres).
void WritePts(const std::string& path, const std::vector<Vec3>& pts) {
  std::ofstream o(path);
  o << pts.size() << "\n";
  char b[128];
  for (const Vec3& p : pts) {
    std::snprintf(b, sizeof(b), "%.4f %.4f %.4f 0\n", p.x(), p.y(), p.z());
    o << b;
  }
}

// Reads a merged PCD written in binary with double x y z (the export's layout when far from the origin).
std::vector<Vec3> ReadPcdDoubles(const std::string& path) {
  const std::string s = ReadText(path);
  const size_t at = s.find("DATA binary\n");
  EXPECT_NE(s.find("SIZE 8 8 8 4 2"), std::string::npos) << "the PCD must hold doubles";
  std::vector<Vec3> out;
  if (at == std::string::npos || s.find("SIZE 8 8 8 4 2") == std::string::npos) return out;
  for (size_t o = at + 12; o + 30 <= s.size(); o += 30) {
    double v[3];
    std::memcpy(v, s.data() + o, 24);
    out.emplace_back(v[0], v[1], v[2]);
  }
  return out;
}

// The points of `pts` nearest to each of `want` (within 5 mm), or NaN.
std::vector<Vec3> Nearest(const std::vector<Vec3>& pts, const std::vector<Vec3>& want) {
  std::vector<Vec3> out;
  for (const Vec3& w : want) {
    double best = 0.005;
    Vec3 found = Vec3::Constant(std::nan(""));
    for (const Vec3& p : pts) {
      const double d = (p - w).norm();
      if (d < best) {
        best = d;
        found = p;
      }
    }
    out.push_back(found);
  }
  return out;
}

void ExpectMillimetreApart(const std::vector<Vec3>& t, double tol, const std::string& what) {
  ASSERT_EQ(t.size(), 3u);
  for (const Vec3& p : t) ASSERT_TRUE(p.allFinite()) << what << ": a point of the triple is missing";
  EXPECT_NEAR((t[1] - t[0]).norm(), 0.001, tol) << what;
  EXPECT_NEAR((t[2] - t[1]).norm(), 0.001, tol) << what;
}

std::vector<Vec3> CloudWorld(const Cloud& c) {
  std::vector<Vec3> out;
  for (const auto& p : c.positions) out.push_back(p.cast<double>() + c.shift);
  return out;
}

TEST(FullPrecision, MillimetresAtUtmSurviveImportRegistrationAndEveryExport) {
  const std::string dir = test::ScratchDir("full_precision");
  const Vec3 site(5000000.0, 5000000.0, 100.0);
  // The room in the site's coordinates, and three points 1 mm apart on the floor.
  const Cloud room = test::RoomCloud(8, 6, 3, 0.05, 0.0, 7);
  const std::vector<Vec3> triple = {site + Vec3(2.02, 2.02, 0), site + Vec3(2.021, 2.02, 0),
                                    site + Vec3(2.022, 2.02, 0)};
  std::vector<Vec3> a_pts, b_pts;
  for (const auto& p : room.positions) a_pts.push_back(site + p.cast<double>());
  a_pts.insert(a_pts.end(), triple.begin(), triple.end());
  // Station B saw the same site displaced by a small motion about the room's centre.
  const Vec3 centre = site + Vec3(4, 3, 1.5);
  const Mat3 R = Eigen::AngleAxisd(0.4 * kPi / 180, Vec3(0.2, 0.1, 1).normalized()).toRotationMatrix();
  const Vec3 move(0.03, -0.02, 0.01);
  auto b_from_world = [&](const Vec3& w) { return Vec3(R * (w - centre) + centre + move); };
  for (const Vec3& w : a_pts) b_pts.push_back(b_from_world(w));
  WritePts(dir + "/a.pts", a_pts);
  WritePts(dir + "/b.pts", b_pts);

  // Import: the shift is chosen and the triple keeps its millimetres.
  ImportReport rep;
  Project project = ImportScanFiles({dir + "/a.pts", dir + "/b.pts"}, dir + "/site.stationreg.json", &rep);
  ASSERT_EQ(project.stations.size(), 2u);
  EXPECT_NE(rep.stations[0].shift, Vec3::Zero());
  {
    const Cloud a = LoadScan(dir + "/a.pts", 0).cloud;
    const std::vector<Vec3> w = CloudWorld(a);
    ExpectMillimetreApart(std::vector<Vec3>(w.end() - 3, w.end()), 2e-5, "import");
  }
  // Both stations start from the identity (the files are in the site's frame); the fine step finds B.
  for (Station& s : project.stations) s.world_from_station = Mat4::Identity();
  SaveProject(project, dir + "/site.stationreg.json");
  project = LoadProject(dir + "/site.stationreg.json");
  Session session(project);
  PipelineOptions o;
  o.stage = Stage::kFine;
  const ProjectResult result = session.RegisterProject(o);
  ASSERT_TRUE(result.AllOk()) << result.pairs[0].reason;
  ASSERT_TRUE(result.stations.at("b").world_from_station);
  const Mat4 W = *result.stations.at("b").world_from_station;  // world_from_station in B's file frame
  // B's file points go back to the site within the registration's accuracy, and its triple keeps 1 mm.
  std::vector<Vec3> b_triple;
  for (size_t k = b_pts.size() - 3; k < b_pts.size(); ++k) {
    const Vec3 w = W.topLeftCorner<3, 3>() * b_pts[k] + W.topRightCorner<3, 1>();
    EXPECT_LT((w - a_pts[k]).norm(), 0.005) << "registered point " << k;
    b_triple.push_back(w);
  }
  ExpectMillimetreApart(b_triple, 2e-6, "registration");
  // The result JSON holds world_from_station in the file's frame, in full precision.
  WriteResultJson(dir + "/result.json", result);
  const ProjectResult back = ReadResultJson(dir + "/result.json");
  EXPECT_LT((*back.stations.at("b").world_from_station - W).cwiseAbs().maxCoeff(), 1e-9);
  EXPECT_LT((back.pairs[0].target_from_source - result.pairs[0].target_from_source).cwiseAbs().maxCoeff(), 1e-9);

  // Every export format keeps both triples 1 mm apart (LAS within its 1 mm scale).
  for (const std::string ext : {".ply", ".pcd", ".xyz", ".las"}) {
    const std::string out = dir + "/merged" + ext;
    ExportOptions eo;
    eo.write_matrices = false;
    ExportMergedCloud(project, result, out, eo);
    std::vector<Vec3> pts;
    if (ext == ".pcd") {
      pts = ReadPcdDoubles(out);
    } else if (ext == ".las") {
      pts = CloudWorld(ReadLas(out));
    } else {
      pts = CloudWorld(ReadCloudFile(out));
    }
    ASSERT_FALSE(pts.empty()) << ext;
    std::vector<Vec3> a_found = Nearest(pts, triple);
    ExpectMillimetreApart(a_found, ext == ".las" ? 1e-6 : 2e-5, "export " + ext + " (reference station)");
    for (int k = 0; k < 3; ++k) EXPECT_LT((a_found[k] - triple[k]).norm(), ext == ".las" ? 6e-4 : 1e-4) << ext;
    if (ext != ".las") ExpectMillimetreApart(Nearest(pts, b_triple), 2e-5, "export " + ext + " (registered station)");
  }
  // A cloud written by WritePly and WriteXyz keeps the file's coordinates too.
  Cloud a = LoadScan(dir + "/a.pts", 0).cloud;
  WritePly(dir + "/a_again.ply", a);
  WriteXyz(dir + "/a_again.xyz", a);
  for (const std::string f : {"/a_again.ply", "/a_again.xyz"}) {
    const std::vector<Vec3> w = CloudWorld(ReadCloudFile(dir + f));
    ExpectMillimetreApart(std::vector<Vec3>(w.end() - 3, w.end()), 2e-5, f);
    EXPECT_LT((w.back() - triple.back()).norm(), 1e-4) << f;
  }
}

// Stations held with different shifts (two files at UTM magnitudes whose shifts, rounded to 1 km, differ;
// one cloud in small local coordinates placed there by its pose) merged by `export --out X.e57 --merged`
// and `--out X.ply`: every station's triple of points 1 mm apart stays 1 mm apart and where its pose puts
// it. The files are read back by our readers, which hold the merged cloud in floats about one shift: the
// stations lie within 700 m of each other, where a float keeps 0.03 mm.
TEST(FullPrecision, MergedExportOfStationsWithDifferentShiftsKeepsMillimetres) {
  const std::string dir = test::ScratchDir("full_precision_shifts");
  const Vec3 site_a(5000000.0, 5000000.0, 100.0), site_b(5000600.4, 4999800.7, 130.0);
  const Vec3 step(0.001, 0, 0);
  auto triple_at = [&](const Vec3& p) { return std::vector<Vec3>{p, p + step, p + 2 * step}; };
  std::vector<Vec3> a_pts, b_pts;
  for (int i = 0; i < 200; ++i) {
    const Vec3 d(0.05 * i, std::sin(0.3 * i), 0.1 * std::cos(0.7 * i));
    a_pts.push_back(site_a + d);
    b_pts.push_back(site_b + d);
  }
  const std::vector<Vec3> a_triple = triple_at(site_a + Vec3(2.5, 1.5, 0)),
                          b_triple = triple_at(site_b + Vec3(-1, 2, 0));
  a_pts.insert(a_pts.end(), a_triple.begin(), a_triple.end());
  b_pts.insert(b_pts.end(), b_triple.begin(), b_triple.end());
  WritePts(dir + "/a.pts", a_pts);
  WritePts(dir + "/b.pts", b_pts);
  Cloud c;
  for (int i = 0; i < 200; ++i) c.positions.emplace_back(float(0.04 * i), float(std::cos(0.2 * i)), 0.5f);
  const std::vector<Vec3> c_local = triple_at(Vec3(1, 1, 0));
  for (const Vec3& p : c_local) c.positions.push_back(p.cast<float>());
  WritePly(dir + "/c.ply", c);
  // The shifts differ: A's and B's are their sites rounded to 1 km, C's is zero.
  const Cloud a_loaded = LoadScan(dir + "/a.pts", 0).cloud, b_loaded = LoadScan(dir + "/b.pts", 0).cloud;
  ASSERT_NE(a_loaded.shift, Vec3::Zero());
  ASSERT_NE(b_loaded.shift, Vec3::Zero());
  ASSERT_NE(a_loaded.shift, b_loaded.shift);
  WriteText(dir + "/p.stationreg.json", R"({"format": "stationreg-project", "version": 1,
      "stations": [{"id": "A", "cloud": {"path": "a.pts"}}, {"id": "B", "cloud": {"path": "b.pts"}},
                   {"id": "C", "cloud": {"path": "c.ply"}}], "reference": "A"})");
  const Project project = LoadProject(dir + "/p.stationreg.json");
  ProjectResult result;
  result.reference = "A";
  result.stations["A"].status = StationStatus::kReference;
  result.stations["A"].world_from_station = Mat4::Identity();
  // B: a small rotation about its own site (in its file's frame), as a registration would give.
  const Mat3 Rb = Eigen::AngleAxisd(0.3 * kPi / 180, Vec3(0.1, 0.2, 1).normalized()).toRotationMatrix();
  Mat4 wb = MakeRigid(Rb, site_b - Rb * site_b + Vec3(0.012, -0.007, 0.003));
  result.stations["B"].status = StationStatus::kRegistered;
  result.stations["B"].world_from_station = wb;
  const Mat4 wc =
      MakeRigid(Eigen::AngleAxisd(0.52, Vec3::UnitZ()).toRotationMatrix(), Vec3(5000300.25, 4999600.5, 120));
  result.stations["C"].status = StationStatus::kRegistered;
  result.stations["C"].world_from_station = wc;
  WriteResultJson(dir + "/result.json", result);
  auto placed = [](const Mat4& w, const std::vector<Vec3>& pts) {
    std::vector<Vec3> out;
    for (const Vec3& p : pts) out.push_back(w.topLeftCorner<3, 3>() * p + w.topRightCorner<3, 1>());
    return out;
  };
  const std::vector<std::vector<Vec3>> want = {a_triple, placed(wb, b_triple), placed(wc, c_local)};
  for (const std::string ext : {".e57", ".ply"}) {
    const std::string out = dir + "/merged" + ext;
    std::string log;
    ASSERT_EQ(test::RunStationreg("export " + dir + "/p.stationreg.json " + dir + "/result.json --out " + out +
                                      (ext == ".e57" ? " --merged" : ""),
                                  &log),
              0)
        << log;
    const Cloud m = LoadScan(out, 0).cloud;
    ASSERT_EQ(m.size(), a_pts.size() + b_pts.size() + c.size()) << ext;
    const std::vector<Vec3> pts = CloudWorld(m);
    const char* names[3] = {"A", "B", "C"};
    for (int s = 0; s < 3; ++s) {
      const std::vector<Vec3> found = Nearest(pts, want[size_t(s)]);
      ExpectMillimetreApart(found, 7e-5, "merged " + ext + " station " + names[s]);
      for (int k = 0; k < 3; ++k)
        EXPECT_LT((found[size_t(k)] - want[size_t(s)][size_t(k)]).norm(), 1e-4) << ext << " " << names[s] << " " << k;
    }
  }
}

TEST(ImportCommand, WritesOneStationPerScanWithPosesAndRefusesBadInput) {
  const std::string dir = test::ScratchDir("import_cli");
  std::ostringstream f;
  auto header = [&](int cols, int rows, const Vec3& t) {
    f << cols << "\n" << rows << "\n" << t.x() << " " << t.y() << " " << t.z() << "\n1 0 0\n0 1 0\n0 0 1\n";
    f << "1 0 0 0\n0 1 0 0\n0 0 1 0\n" << t.x() << " " << t.y() << " " << t.z() << " 1\n";
  };
  header(2, 2, Vec3(10, 20, 1));
  f << "1 0 0 0.5\n1 0 1 0.5\n1 1 0 0.5\n1 1 1 0.5\n";
  header(1, 2, Vec3(-5, 0, 0));
  f << "2 0 0 0.5\n2 0 1 0.5\n";
  WriteText(dir + "/job.ptx", f.str());
  WriteText(dir + "/extra.pts", "2\n1 2 3 0\n4 5 6 0\n");
  std::string out;
  ASSERT_EQ(
      test::RunStationreg("import " + dir + "/job.ptx " + dir + "/extra.pts --out " + dir + "/p.stationreg.json", &out),
      0)
      << out;
  const Project p = LoadProject(dir + "/p.stationreg.json");
  ASSERT_EQ(p.stations.size(), 3u);
  EXPECT_EQ(p.stations[0].source.path, "job.ptx");
  EXPECT_EQ(p.stations[1].source.scan, 1);
  ASSERT_TRUE(p.stations[1].world_from_station);
  EXPECT_NEAR((*p.stations[1].world_from_station)(0, 3), -5, 1e-12);
  EXPECT_FALSE(p.stations[2].world_from_station);
  ASSERT_EQ(p.stations[0].images.size(), 1u);
  EXPECT_TRUE(p.stations[0].images[0].scan_grid);
  // The project loads: the scan and its panorama.
  Station s = p.stations[0];
  LoadStationData(p, s);
  EXPECT_EQ(s.cloud.size(), 4u);
  EXPECT_EQ(s.images[0].image.rows, 2);

  // Bad input: exit 2 naming the file; the output is never an input.
  WriteText(dir + "/broken.ptx", "3\n3\n0 0 0\n");
  EXPECT_EQ(test::RunStationreg("import " + dir + "/broken.ptx --out " + dir + "/q.stationreg.json", &out), 2);
  EXPECT_NE(out.find("broken.ptx"), std::string::npos) << out;
  EXPECT_FALSE(std::filesystem::exists(dir + "/q.stationreg.json"));
  const std::string before = ReadText(dir + "/extra.pts");
  EXPECT_EQ(test::RunStationreg("import " + dir + "/extra.pts --out " + dir + "/extra.pts", &out), 2);
  EXPECT_NE(out.find("write over the input"), std::string::npos) << out;
  EXPECT_EQ(ReadText(dir + "/extra.pts"), before);
  EXPECT_EQ(test::RunStationreg("import " + dir + "/missing.e57 --out " + dir + "/r.stationreg.json", &out), 2);
  EXPECT_NE(out.find("missing.e57"), std::string::npos) << out;
  // --help lists the command.
  test::RunStationreg("--help", &out);
  EXPECT_NE(out.find("import"), std::string::npos) << out;
}

TEST(ImportCommand, InfoSaysWhenCoordinatesAreBeyondSinglePrecision) {
  const std::string dir = test::ScratchDir("import_info");
  WritePts(dir + "/utm.pts",
           {Vec3(5000000, 5000000, 100), Vec3(5000000.001, 5000000, 100), Vec3(5000001, 5000001, 101)});
  std::string out;
  ASSERT_EQ(test::RunStationreg("import " + dir + "/utm.pts --out " + dir + "/p.stationreg.json", &out), 0) << out;
  test::RunStationreg("info " + dir + "/p.stationreg.json", &out);
  EXPECT_NE(out.find("too large for single precision"), std::string::npos) << out;
  EXPECT_NE(out.find("shift of (5000000, 5000000, 0)"), std::string::npos) << out;
}

}  // namespace
}  // namespace stationreg
