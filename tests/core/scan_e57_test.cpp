// E57 in projects: import (one station per scan, images, grids), the `{ "path", "scan" }` entry with
// the file's pose, and `export --out FILE.e57` (per station and merged) read back by our reader.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>

#include "core/common/error.h"
#include "core/io/cloud_io.h"
#include "core/io/e57.h"
#include "core/io/project_io.h"
#include "core/io/scan_files.h"
#include "core/io/scan_files_import.h"
#include "core/pipeline/export_e57.h"
#include "core/pipeline/pipeline.h"
#include "tests/test_support.h"

namespace stationreg {
namespace {

Cloud SmallCloud(int n, const Vec3& at, unsigned seed) {
  Cloud c;
  for (int i = 0; i < n; ++i) {
    const double u = std::sin(seed + 0.37 * i), v = std::cos(seed * 3 + 0.91 * i), w = std::sin(0.13 * i * i);
    c.positions.emplace_back(float(at.x() + 3 * u), float(at.y() + 2 * v), float(at.z() + w));
    c.colors.push_back(Rgb{uint8_t(i % 256), uint8_t((i * 7) % 256), uint8_t((i * 13) % 256)});
    c.intensity.push_back(float(i % 100) / 100.0f);
  }
  return c;
}

Mat4 Pose(double yaw, const Vec3& t) { return MakeRigid(Eigen::AngleAxisd(yaw, Vec3::UnitZ()).toRotationMatrix(), t); }

TEST(E57Project, ScanEntryTakesTheFilesPoseAndImportMakesOneStationPerScan) {
  const std::string dir = test::ScratchDir("e57_project");
  const Cloud a = SmallCloud(300, Vec3(1, 2, 0), 1), b = SmallCloud(200, Vec3(-1, 0, 1), 2);
  const Mat4 pa = Pose(0.2, Vec3(10, 20, 1)), pb = Pose(-0.7, Vec3(-4, 3, 0.5));
  std::vector<E57WriteScan> scans(2);
  scans[0].name = "north";
  scans[0].cloud = &a;
  scans[0].world_from_station = pa;
  scans[1].name = "south";
  scans[1].cloud = &b;
  scans[1].world_from_station = pb;
  WriteE57(dir + "/job.e57", scans, {});

  // A project entry names the scan; the file's pose starts the station, marked as the file's.
  const std::string pj = R"({"format": "stationreg-project", "version": 1, "stations": [
      {"id": "S", "cloud": {"path": "job.e57", "scan": 1}},
      {"id": "T", "cloud": {"path": "job.e57"}, "world_from_station": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]}]})";
  { std::ofstream(dir + "/p.stationreg.json") << pj; }
  const Project p = LoadProject(dir + "/p.stationreg.json");
  Station s = p.stations[0];
  LoadStationData(p, s);
  EXPECT_EQ(s.cloud.size(), b.size());
  EXPECT_EQ(s.cloud.positions[5], b.positions[5]);
  ASSERT_TRUE(s.world_from_station);
  EXPECT_LT((*s.world_from_station - pb).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_TRUE(s.pose_from_file);
  Station t = p.stations[1];
  LoadStationData(p, t);
  EXPECT_EQ(t.cloud.size(), a.size());
  EXPECT_FALSE(t.pose_from_file);  // the project's own pose wins
  EXPECT_LT((*t.world_from_station - Mat4::Identity()).cwiseAbs().maxCoeff(), 1e-15);

  // A scan index past the file's scans names the file and the count.
  const std::string bad = R"({"format": "stationreg-project", "version": 1, "stations": [
      {"id": "S", "cloud": {"path": "job.e57", "scan": 2}}]})";
  { std::ofstream(dir + "/bad.stationreg.json") << bad; }
  const Project q = LoadProject(dir + "/bad.stationreg.json");
  Station u = q.stations[0];
  try {
    LoadStationData(q, u);
    ADD_FAILURE() << "scan 2 of a two-scan file loaded";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("job.e57"), std::string::npos) << e.what();
  }

  // Import: two stations named by their scans, poses from the file, the scan index kept.
  std::string out;
  ASSERT_EQ(test::RunStationreg("import " + dir + "/job.e57 --out " + dir + "/imported.stationreg.json", &out), 0)
      << out;
  const Project imp = LoadProject(dir + "/imported.stationreg.json");
  ASSERT_EQ(imp.stations.size(), 2u);
  EXPECT_EQ(imp.stations[0].id, "north");
  EXPECT_EQ(imp.stations[1].id, "south");
  EXPECT_EQ(imp.stations[1].source.scan, 1);
  ASSERT_TRUE(imp.stations[0].world_from_station);
  EXPECT_LT((*imp.stations[0].world_from_station - pa).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_TRUE(imp.stations[0].pose_from_file);
  // A broken E57 gives exit 2 naming the file.
  { std::ofstream(dir + "/broken.e57", std::ios::binary) << "ASTM-E57 this is not a whole file"; }
  EXPECT_EQ(test::RunStationreg("import " + dir + "/broken.e57 --out " + dir + "/x.stationreg.json", &out), 2);
  EXPECT_NE(out.find("broken.e57"), std::string::npos) << out;
  EXPECT_FALSE(std::filesystem::exists(dir + "/x.stationreg.json"));
}

TEST(E57Project, ImportOfTheRealPumpScanKeepsItsGridAndItsVisualReference) {
  STATIONREG_REQUIRE_SHARED("e57-ptx-samples/pye57-pump", data);
  const std::string dir = test::ScratchDir("e57_pump");
  ImportReport rep;
  const Project p = ImportScanFiles({data + "/pumpAVisualReferenceImage.e57"}, dir + "/pump.stationreg.json", &rep);
  SaveProject(p, dir + "/pump.stationreg.json");
  ASSERT_EQ(p.stations.size(), 1u);
  EXPECT_FALSE(p.stations[0].world_from_station);  // the file gives no pose
  EXPECT_TRUE(rep.stations[0].grid_image);
  // The visual reference image is written beside the project for display, not attached.
  ASSERT_EQ(rep.written.size(), 1u);
  EXPECT_TRUE(std::filesystem::exists(rep.written[0]));
  bool noted = false;
  for (const std::string& n : rep.notes) noted = noted || n.find("no calibration") != std::string::npos;
  EXPECT_TRUE(noted);
  const Project back = LoadProject(dir + "/pump.stationreg.json");
  Station s = back.stations[0];
  LoadStationData(back, s);
  EXPECT_GT(s.cloud.size(), 150000u);
  ASSERT_FALSE(s.grid.empty());
  ASSERT_EQ(s.images.size(), 1u);
  ASSERT_TRUE(s.images[0].scan_grid);
  EXPECT_EQ(s.images[0].image.rows, s.grid.rows);
  // Every grid pixel is exactly its point.
  size_t cells = 0;
  for (int r = 0; r < s.grid.rows; ++r)
    for (int c = 0; c < s.grid.columns; ++c) cells += s.grid.At(r, c) >= 0 ? 1 : 0;
  EXPECT_EQ(cells, s.cloud.size());
}

TEST(E57Export, RegisteredJobReadsBackPerStationAndMergedWithFullPrecision) {
  const std::string dir = test::ScratchDir("e57_export");
  // Two stations at UTM magnitudes (held minus a shift), one with a photo.
  const Vec3 site(5000000.0, 5000000.0, 100.0);
  std::vector<Vec3> triple = {site + Vec3(1, 1, 0), site + Vec3(1.001, 1, 0), site + Vec3(1.002, 1, 0)};
  {
    std::ofstream o(dir + "/a.pts");
    o << 3 + 100 << "\n";
    o.precision(12);
    for (const Vec3& p : triple) o << std::fixed << p.x() << " " << p.y() << " " << p.z() << " 0.5\n";
    for (int i = 0; i < 100; ++i)
      o << site.x() + 0.05 * i << " " << site.y() + std::sin(i) << " " << site.z() << " 0.25\n";
  }
  const Cloud b = SmallCloud(150, Vec3(0, 0, 1), 3);
  WritePly(dir + "/b.ply", b);
  cv::Mat photo(48, 64, CV_8UC3, cv::Scalar(30, 60, 90));
  cv::imwrite(dir + "/b.jpg", photo);
  const std::string pj = R"({"format": "stationreg-project", "version": 1, "name": "job",
      "cameras": {"cam": {"model": "pinhole", "width": 64, "height": 48, "fx": 50, "fy": 55, "cx": 32, "cy": 24}},
      "stations": [
        {"id": "A", "cloud": {"path": "a.pts"}},
        {"id": "B", "cloud": {"path": "b.ply"}, "images": [{"path": "b.jpg", "camera": "cam",
          "station_from_camera": [1,0,0,0.1, 0,1,0,0, 0,0,1,0.2, 0,0,0,1]}]},
        {"id": "C", "cloud": {"path": "b.ply"}}]})";
  { std::ofstream(dir + "/p.stationreg.json") << pj; }
  const Project p = LoadProject(dir + "/p.stationreg.json");
  ProjectResult result;
  result.reference = "A";
  result.stations["A"].status = StationStatus::kReference;
  result.stations["A"].world_from_station = Mat4::Identity();
  const Mat4 wb = Pose(0.5, site + Vec3(3, -2, 1));
  result.stations["B"].status = StationStatus::kRegistered;
  result.stations["B"].world_from_station = wb;
  result.stations["C"].status = StationStatus::kUnregistered;

  const std::string out = dir + "/job.e57";
  const E57ExportStats st = ExportE57(p, result, out);
  EXPECT_EQ(st.scans_written, 2u);
  EXPECT_EQ(st.images_written, 1u);
  ASSERT_EQ(st.skipped.size(), 1u);
  EXPECT_NE(st.skipped[0].find("C"), std::string::npos);
  const E57Summary sum = InspectE57(out);
  ASSERT_EQ(sum.scans.size(), 2u);
  EXPECT_EQ(sum.scans[0].name, "A");
  EXPECT_EQ(sum.scans[1].name, "B");
  ASSERT_TRUE(sum.scans[1].world_from_station);
  EXPECT_LT((*sum.scans[1].world_from_station - wb).cwiseAbs().maxCoeff(), 1e-9);
  ASSERT_EQ(sum.images.size(), 1u);
  EXPECT_EQ(sum.images[0].kind, E57ImageInfo::Kind::kPinhole);
  EXPECT_EQ(sum.images[0].associated_scan_guid, sum.scans[1].guid);
  EXPECT_NEAR(sum.images[0].focal_length / sum.images[0].pixel_width, 50, 1e-9);
  EXPECT_NEAR(sum.images[0].focal_length / sum.images[0].pixel_height, 55, 1e-9);
  ASSERT_TRUE(sum.images[0].world_from_camera);
  Mat4 sfc = Mat4::Identity();
  sfc(0, 3) = 0.1;
  sfc(2, 3) = 0.2;
  // The pose is E57's pinhole frame (x right, y up, looking along -z), half a turn about x from ours.
  EXPECT_LT((*sum.images[0].world_from_camera - wb * sfc * E57CameraFromOurCamera()).cwiseAbs().maxCoeff(), 1e-9);
  {
    // A point our camera sees at pixel (u, v) lands on the same pixel through the E57 pose as a reader of the
    // E57 frame projects it: depth -z, u = cx + f x / depth, v = cy - f y / depth.
    const Vec3 in_ours(0.3, -0.2, 2.0);
    const Vec3 world = (wb * sfc * in_ours.homogeneous()).head<3>();
    const double u = 50 * in_ours.x() / in_ours.z() + 32, v = 55 * in_ours.y() / in_ours.z() + 24;
    const Vec3 e = (InverseRigid(*sum.images[0].world_from_camera) * world.homogeneous()).head<3>();
    const E57ImageInfo& im = sum.images[0];
    const double depth = -e.z();
    ASSERT_GT(depth, 0);
    EXPECT_NEAR(im.principal_point_x + im.focal_length / im.pixel_width * e.x() / depth, u, 1e-6);
    EXPECT_NEAR(im.principal_point_y - im.focal_length / im.pixel_height * e.y() / depth, v, 1e-6);
  }
  {
    // Imported back, the photo sits where it was on its station, in our camera frame.
    std::string log;
    ASSERT_EQ(test::RunStationreg("import " + out + " --out " + dir + "/back.stationreg.json", &log), 0) << log;
    const Project back = LoadProject(dir + "/back.stationreg.json");
    ASSERT_EQ(back.stations.size(), 2u);
    ASSERT_EQ(back.stations[1].images.size(), 1u);
    EXPECT_LT((back.stations[1].images[0].station_from_camera - sfc).cwiseAbs().maxCoeff(), 1e-9);
  }
  // Station A's points are its file's, millimetres kept at 5,000 km.
  const E57Scan ra = ReadE57Scan(out, 0);
  ASSERT_EQ(ra.cloud.size(), 103u);
  for (int k = 0; k < 3; ++k) {
    const Vec3 q = ra.cloud.positions[size_t(k)].cast<double>() + ra.cloud.shift;
    EXPECT_LT((q - triple[size_t(k)]).norm(), 1e-4) << k;
  }
  const Vec3 d = (ra.cloud.positions[1].cast<double>() - ra.cloud.positions[0].cast<double>());
  EXPECT_NEAR(d.norm(), 0.001, 2e-5);
  const E57Scan rb = ReadE57Scan(out, 1);
  ASSERT_EQ(rb.cloud.size(), b.size());
  EXPECT_LT((rb.cloud.positions[7] - b.positions[7]).norm(), 1e-6);
  EXPECT_TRUE(rb.cloud.HasColors());

  // Merged: one scan in world coordinates.
  E57ExportOptions mo;
  mo.merged = true;
  const std::string mout = dir + "/merged.e57";
  const E57ExportStats ms = ExportE57(p, result, mout, mo);
  EXPECT_EQ(ms.scans_written, 1u);
  EXPECT_EQ(ms.points_written, 103u + b.size());
  const E57Scan m = ReadE57Scan(mout, 0);
  ASSERT_EQ(m.cloud.size(), 103u + b.size());
  for (int k = 0; k < 3; ++k) {
    const Vec3 q = m.cloud.positions[size_t(k)].cast<double>() + m.cloud.shift;
    EXPECT_LT((q - triple[size_t(k)]).norm(), 1e-4) << k;
  }
  const Vec3 wb7 = (wb * b.positions[7].cast<double>().homogeneous()).head<3>();
  EXPECT_LT((m.cloud.positions[103 + 7].cast<double>() + m.cloud.shift - wb7).norm(), 1e-3);

  // Never over an input; the command names the problem.
  EXPECT_THROW(ExportE57(p, result, dir + "/b.ply"), InputError);
  WriteResultJson(dir + "/result.json", result);
  std::string log;
  EXPECT_EQ(
      test::RunStationreg(
          "export " + dir + "/p.stationreg.json " + dir + "/result.json --out " + dir + "/cli.e57 --merged", &log),
      0)
      << log;
  EXPECT_EQ(InspectE57(dir + "/cli.e57").scans.size(), 1u);
  EXPECT_EQ(test::RunStationreg(
                "export " + dir + "/p.stationreg.json " + dir + "/result.json --out " + dir + "/cli2.e57", &log),
            0)
      << log;
  EXPECT_EQ(InspectE57(dir + "/cli2.e57").scans.size(), 2u);
}

}  // namespace
}  // namespace stationreg
