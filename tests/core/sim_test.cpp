// The simulator: raw measurements reproduce the true hits through Eq. (1), photos agree with the
// colour mapping, output is deterministic, and bad options fail clearly. Tiny sites keep it fast.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include "core/common/error.h"
#include "core/geometry/transform.h"
#include "core/io/cloud_io.h"
#include "core/io/project_io.h"
#include "core/sim/simulator.h"
#include "core/station/texture.h"
#include "tests/test_support.h"

namespace stationreg::sim {
namespace {

namespace fs = std::filesystem;

SimulationOptions Tiny() {
  SimulationOptions o;
  o.stations = 2;
  o.seed = 11;
  o.points_per_station = 20000;
  o.photos = 0;
  o.width = 160;
  o.height = 120;
  return o;
}

std::string ReadAll(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

TEST(Simulator, RawMeasurementsThroughEq1ReproduceTheTrueHitsWithinTheNoise) {
  SimulationOptions o = Tiny();
  o.stations = 1;
  const Simulator sim(o);
  const SimStation st = sim.SimulateStation(0);
  ASSERT_EQ(st.measurements.size(), st.truth.size());
  // Close to the requested number of returns.
  EXPECT_GT(st.measurements.size(), size_t(0.8 * o.points_per_station));
  EXPECT_LT(st.measurements.size(), size_t(1.2 * o.points_per_station));
  double sum2 = 0;
  size_t clean = 0, mixed = 0;
  double worst = 0;
  double sigma_min = 1e9, sigma_max = 0;
  for (size_t i = 0; i < st.measurements.size(); ++i) {
    const SimMeasurement& m = st.measurements[i];
    const SimPoint& t = st.truth[i];
    ASSERT_GE(m.line, 0);
    ASSERT_LT(m.line, 4);
    EXPECT_GE(m.r4, o.min_range_m);
    EXPECT_LE(m.r4, o.max_range_m);
    const Eigen::Vector3d p = sim.scanner().Point(m.line, m.theta1, m.theta3, m.r4);
    // The true hit lies on the same Eq. (1) ray, at the true range.
    const Eigen::Vector3d at_true = sim.scanner().Point(m.line, m.theta1, m.theta3, t.true_range);
    ASSERT_LT((at_true - t.true_point).norm(), 1e-9);
    if (t.mixed) {
      ++mixed;
      continue;
    }
    // Each return's noise, in its own standard deviations (it grows with range, weak returns, grazing).
    ASSERT_GE(t.range_sigma, o.range_noise_m + o.range_noise_per_m * t.true_range - 1e-12);
    sigma_min = std::min(sigma_min, t.range_sigma);
    sigma_max = std::max(sigma_max, t.range_sigma);
    const double e = (p - t.true_point).norm() / t.range_sigma;
    worst = std::max(worst, e);
    sum2 += e * e;
    ++clean;
  }
  const double rms = std::sqrt(sum2 / clean);
  EXPECT_NEAR(rms, 1.0, 0.15);
  EXPECT_LT(worst, 6.0);
  EXPECT_GT(sigma_max, 2 * sigma_min) << "the noise grows with range, weak returns and incidence";
  // Edges give some mixed returns, but few.
  EXPECT_GT(mixed, size_t(0));
  EXPECT_LT(double(mixed) / st.measurements.size(), 0.08);
}

TEST(Simulator, RawCsvReadBackGivesTheSamePointsAsEq1) {
  SimulationOptions o = Tiny();
  o.stations = 1;
  o.points_per_station = 5000;
  const Simulator sim(o);
  const SimStation st = sim.SimulateStation(0);
  const std::string dir = test::ScratchDir("sim_csv");
  const std::string path = dir + "/s.csv";
  const std::string csv = sim.RawCsv(st);
  ASSERT_EQ(csv.rfind("line,theta1,theta3,r4,intensity\n", 0), 0u);
  { std::ofstream(path, std::ios::binary) << csv; }
  const Cloud cloud = ReadRawLineScan(path, sim.scanner());
  ASSERT_EQ(cloud.size(), st.measurements.size());
  ASSERT_TRUE(cloud.HasIntensity());
  for (size_t i = 0; i < cloud.size(); ++i) {
    const SimMeasurement& m = st.measurements[i];
    const Eigen::Vector3d p = sim.scanner().Point(m.line, m.theta1, m.theta3, m.r4);
    ASSERT_LT((cloud.positions[i].cast<double>() - p).norm(), 1e-4) << "row " << i;
    if (!st.truth[i].mixed) ASSERT_LT((p - st.truth[i].true_point).norm(), 6 * st.truth[i].range_sigma + 1e-6);
  }
}

TEST(Simulator, GroundAndBothFacadesAreLargePlanesInEveryStation) {
  SimulationOptions o = Tiny();
  o.stations = 3;
  const Simulator sim(o);
  for (int s = 0; s < sim.station_count(); ++s) {
    const SimStation st = sim.SimulateStation(s);
    const Eigen::Matrix3d R = st.world_from_station.topLeftCorner<3, 3>();
    const Eigen::Vector3d t = st.world_from_station.topRightCorner<3, 1>();
    size_t ground = 0, facade1 = 0, facade2 = 0;
    const Site& site = sim.layout().site;
    for (const SimPoint& p : st.truth) {
      const Eigen::Vector3d w = R * p.true_point + t;
      if (std::abs(w.z() - site.GroundZ(w.x(), w.y())) < 1e-6) ++ground;
      if (std::abs(w.y() + 0.25) < 1e-6 && w.x() > 0 && w.z() > 0.5) ++facade1;
      if (std::abs(w.x() + 0.25) < 1e-6 && w.y() > 0 && w.z() > 0.5) ++facade2;
    }
    const double n = double(st.truth.size());
    std::printf("%s: ground %.3f, facade 1 %.3f, facade 2 %.3f of %zu points\n", st.id.c_str(), ground / n, facade1 / n,
                facade2 / n, st.truth.size());
    EXPECT_GT(ground / n, 0.15) << st.id;
    EXPECT_GT(facade1 / n, 0.005) << st.id;
    EXPECT_GT(facade2 / n, 0.005) << st.id;
  }
}

TEST(Simulator, StationsAreAFewToFifteenMetresApartWithSmallTilt) {
  for (int trial = 0; trial < 20; ++trial) {
    const int n = 2 + trial % 9;
    const SiteLayout layout = BuildSite(uint64_t(500 + trial), n);
    const auto& st = layout.stations;
    ASSERT_EQ(st.size(), size_t(n));
    for (size_t i = 0; i < st.size(); ++i) {
      EXPECT_TRUE(IsRigid(st[i].world_from_station));
      const Eigen::Vector3d z = st[i].world_from_station.block<3, 1>(0, 2);
      const double tilt = std::acos(std::min(1.0, z.z())) * 180 / M_PI;
      EXPECT_LT(tilt, 4.5);
      if (i > 0) {
        const double d =
            (st[i].world_from_station.block<3, 1>(0, 3) - st[i - 1].world_from_station.block<3, 1>(0, 3)).norm();
        EXPECT_GT(d, 3.0) << "stations " << i << " and " << i + 1 << " of " << n;
        EXPECT_LT(d, 15.0) << "stations " << i << " and " << i + 1 << " of " << n;
      }
    }
  }
}

// The street site: the stations walk along both facades, neighbours a few metres apart, the walk spread
// over far more than a scanner's range, every station in the street (never inside the building) and
// facing a facade it sees.
TEST(Simulator, StreetSiteSpreadsTheStationsAlongBothFacades) {
  for (const int n : {10, 60}) {
    const SiteLayout layout = BuildSite(uint64_t(900 + n), n, SiteShape::kStreet);
    const auto& st = layout.stations;
    ASSERT_EQ(st.size(), size_t(n));
    double spread = 0;
    int facing = 0;
    for (int i = 0; i < n; ++i) {
      const Eigen::Vector3d p = st[i].world_from_station.block<3, 1>(0, 3);
      EXPECT_TRUE(IsRigid(st[i].world_from_station));
      EXPECT_FALSE(p.x() > -2.0 && p.y() > -2.0) << "station " << i << " inside the building";
      for (int j = 0; j < i; ++j) {
        const double d = (p - st[j].world_from_station.block<3, 1>(0, 3)).norm();
        EXPECT_GT(d, 2.4) << "stations " << j << " and " << i;
        spread = std::max(spread, d);
      }
      if (i > 0) {
        const double d = (p - st[i - 1].world_from_station.block<3, 1>(0, 3)).norm();
        EXPECT_LT(d, 9.0) << "stations " << i - 1 << " and " << i;
      }
      // The facade in front: facade 1 (y = -0.25) below the corner's diagonal, facade 2 (x = -0.25) above it
      // (a container of the street may stand in the way of a few).
      const bool on_1 = p.x() > p.y();
      const Eigen::Vector3d target =
          on_1 ? Eigen::Vector3d(std::max(1.0, p.x()), -0.25, 4.0) : Eigen::Vector3d(-0.25, std::max(1.0, p.y()), 4.0);
      const Eigen::Vector3d d = target - p;
      Hit hit;
      if (layout.site.Intersect({p, d.normalized()}, 0.0, 100.0, &hit) && std::abs(hit.t - d.norm()) < 0.5) ++facing;
    }
    EXPECT_GE(facing, 0.8 * n) << "stations that see the facade in front of them";
    if (n == 60) EXPECT_GT(spread, 150.0);
  }
  // The corner site keeps its limit; the street takes more.
  SimulationOptions o = Tiny();
  o.stations = 60;
  EXPECT_THROW(o.Check(), InputError);
  o.site_shape = SiteShape::kStreet;
  EXPECT_NO_THROW(o.Check());
  o.stations = 301;
  EXPECT_THROW(o.Check(), InputError);
}

TEST(Simulator, EveryStationSeesTheBuildingCornerOnBothFacades) {
  for (int trial = 0; trial < 30; ++trial) {
    const int n = 1 + trial % 6;
    SimulationOptions o = Tiny();
    o.stations = n;
    o.seed = 100 + trial;
    const Simulator sim(o);
    const Site& site = sim.layout().site;
    for (int s = 0; s < n; ++s) {
      const Eigen::Vector3d from = sim.layout().stations[s].world_from_station.block<3, 1>(0, 3);
      // Points on facade 1 (y = -0.25) and facade 2 (x = -0.25) half a metre from the corner, low and high.
      for (const Eigen::Vector3d& target : {Eigen::Vector3d(0.3, -0.25, 1.0), Eigen::Vector3d(0.3, -0.25, 7.0),
                                            Eigen::Vector3d(-0.25, 0.3, 1.0), Eigen::Vector3d(-0.25, 0.3, 7.0)}) {
        const Eigen::Vector3d d = target - from;
        Hit hit;
        ASSERT_TRUE(site.Intersect({from, d.normalized()}, 0.0, 100.0, &hit));
        EXPECT_NEAR(hit.t, d.norm(), 0.3)
            << "station " << s << " of " << n << " does not see the corner at " << target.transpose();
      }
    }
  }
}

TEST(Simulator, ProjectFileHasGroundTruthInTheReferenceFrameAndNoPoses) {
  SimulationOptions o = Tiny();
  o.stations = 3;
  o.photos = 2;
  const Simulator sim(o);
  const std::string dir = test::ScratchDir("sim_project");
  const Project p = ParseProject(sim.ProjectJson(), dir + "/site.stationreg.json");
  ASSERT_EQ(p.stations.size(), 3u);
  EXPECT_EQ(p.ReferenceId(), "S1");
  ASSERT_EQ(p.pairs.size(), 2u);
  EXPECT_EQ(p.pairs[1], std::make_pair(std::string("S2"), std::string("S3")));
  const Eigen::Matrix4d w1 = sim.layout().stations[0].world_from_station;
  for (size_t i = 0; i < p.stations.size(); ++i) {
    const Station& s = p.stations[i];
    EXPECT_FALSE(s.world_from_station.has_value());
    ASSERT_TRUE(s.ground_truth_world_from_station.has_value());
    const Eigen::Matrix4d expected = InverseRigid(w1) * sim.layout().stations[i].world_from_station;
    EXPECT_LT((*s.ground_truth_world_from_station - expected).norm(), 1e-9);
    EXPECT_EQ(s.source.kind, CloudSource::Kind::kRaw);
    ASSERT_EQ(s.images.size(), 2u);
    EXPECT_LT((s.images[1].station_from_camera - HybridScanner::BodyPose(M_PI) * sim.body_from_camera()).norm(), 1e-8);
  }
  EXPECT_LT((*p.stations[0].ground_truth_world_from_station - Eigen::Matrix4d::Identity()).norm(), 1e-12);
  const PinholeCamera& cam = *p.Camera("cam0").pinhole();
  EXPECT_EQ(cam.width, o.width);
  EXPECT_EQ(cam.distortion, sim.camera().distortion);
}

TEST(Simulator, MappedPhotoColoursMatchTheTextureAtTheTrueHitPoints) {
  SimulationOptions o = Tiny();
  o.stations = 1;
  o.points_per_station = 30000;
  o.photos = 4;
  o.width = 480;
  o.height = 360;
  o.truth_colours = true;
  const Simulator sim(o);
  const SimStation st = sim.SimulateStation(0);
  Project project;
  project.cameras["cam0"] = sim.camera();
  Station station;
  station.id = st.id;
  for (size_t i = 0; i < st.measurements.size(); ++i) {
    const SimMeasurement& m = st.measurements[i];
    station.cloud.positions.push_back(sim.scanner().Point(m.line, m.theta1, m.theta3, m.r4).cast<float>());
  }
  for (const SimPhoto& ph : st.photos) {
    StationImage im;
    im.camera = "cam0";
    im.station_from_camera = ph.station_from_camera;
    im.image = ph.image;
    station.images.push_back(im);
  }
  station.loaded = true;
  TextureOptions keep;
  keep.point_maps = true;
  const TextureMaps maps = ColourStation(project, station, keep);
  ASSERT_EQ(station.cloud.colors.size(), st.truth.size());
  std::vector<double> errors;
  for (size_t i = 0; i < st.truth.size(); ++i) {
    if (maps.point_image[i] < 0 || st.truth[i].mixed) continue;
    double e = 0;
    for (int c = 0; c < 3; ++c) e = std::max(e, std::abs(double(station.cloud.colors[i][c]) - st.truth[i].colour[c]));
    errors.push_back(e);
  }
  ASSERT_GT(errors.size(), st.truth.size() / 5);
  std::sort(errors.begin(), errors.end());
  const double median = errors[errors.size() / 2], p75 = errors[errors.size() * 3 / 4];
  EXPECT_LT(median, 12.0) << "median colour error (8-bit levels)";
  std::printf("colour error over %zu mapped points: median %.1f, 75th percentile %.1f, 95th %.1f\n", errors.size(),
              median, p75, errors[errors.size() * 95 / 100]);
  EXPECT_LT(p75, 25.0) << "75th percentile colour error";
}

TEST(Simulator, SameSeedGivesIdenticalFilesAndOtherSeedsDiffer) {
  SimulationOptions o = Tiny();
  o.points_per_station = 3000;
  o.photos = 2;
  o.width = 96;
  o.height = 72;
  o.seed = 5;
  const std::string a = test::ScratchDir("sim_det_a"), b = test::ScratchDir("sim_det_b"),
                    c = test::ScratchDir("sim_det_c");
  o.threads = 1;
  WriteSimulatedProject(o, a);
  o.threads = 3;
  WriteSimulatedProject(o, b);
  o.seed = 6;
  WriteSimulatedProject(o, c);
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(a)) names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  ASSERT_EQ(names.size(), 1u + 2u * (1u + 2u));
  for (const std::string& n : names) {
    ASSERT_TRUE(fs::exists(b + "/" + n)) << n;
    EXPECT_EQ(ReadAll(a + "/" + n), ReadAll(b + "/" + n)) << n << " differs between runs with one seed";
  }
  EXPECT_NE(ReadAll(a + "/S1.csv"), ReadAll(c + "/S1.csv"));
  EXPECT_NE(ReadAll(a + "/S1_0.jpg"), ReadAll(c + "/S1_0.jpg"));
  EXPECT_NE(ReadAll(a + "/site.stationreg.json"), ReadAll(c + "/site.stationreg.json"));
}

TEST(Simulator, WrittenProjectLoadsWithItsCloudsAndPhotos) {
  SimulationOptions o = Tiny();
  o.points_per_station = 4000;
  o.photos = 2;
  o.image_format = "png";
  const std::string dir = test::ScratchDir("sim_load");
  const std::string path = WriteSimulatedProject(o, dir);
  Project p = LoadProject(path);
  ASSERT_EQ(p.stations.size(), 2u);
  EXPECT_TRUE(ValidateProject(p).empty());
  for (Station& s : p.stations) {
    LoadStationData(p, s);
    EXPECT_GT(s.cloud.size(), 3000u);
    ASSERT_EQ(s.images.size(), 2u);
    EXPECT_EQ(s.images[0].image.cols, o.width);
    EXPECT_EQ(s.images[0].image.rows, o.height);
  }
}

// A seed makes one site whatever the compiler: every random draw is in a statement of its own, never two in
// one call's arguments (their order is unspecified: GCC and Clang take them in opposite orders). The figures
// are the site's as the project has always made it for this seed.
TEST(Simulator, ASeedMakesTheSameSiteWithEveryCompiler) {
  SimulationOptions o = Tiny();
  o.stations = 3;
  const Simulator sim(o);
  const SiteLayout& layout = sim.layout();
  double weighted = 0;
  for (size_t i = 0; i < layout.site.boxes.size(); ++i) {
    const Eigen::Vector3d& c = layout.site.boxes[i].centre;
    weighted += (i % 97 + 1) * (c.x() + 2 * c.y() + 3 * c.z());
  }
  for (const SiteChange& c : layout.changes)
    for (const Box& b : c.boxes) weighted += b.centre.x() + 2 * b.centre.y() + 3 * b.centre.z();
  EXPECT_EQ(layout.site.boxes.size(), 554u);
  EXPECT_EQ(layout.changes.size(), 8u);
  EXPECT_NEAR(weighted, -42805.706299, 1e-5);
}

TEST(Simulator, TheSiteChangesBetweenSetUpsAndKeepsItsVegetation) {
  SimulationOptions o = Tiny();
  o.stations = 3;
  const Simulator sim(o);
  const SiteLayout& layout = sim.layout();
  std::map<std::string, int> kinds;
  for (const SiteChange& c : layout.changes) {
    ++kinds[c.what];
    ASSERT_EQ(c.present.size(), 3u);
    // Clear of every station.
    for (const StationPlacement& st : layout.stations) {
      const Eigen::Vector3d s = st.world_from_station.topRightCorner<3, 1>();
      EXPECT_FALSE(s.x() > c.box_min.x() - 1 && s.x() < c.box_max.x() + 1 && s.y() > c.box_min.y() - 1 &&
                   s.y() < c.box_max.y() + 1)
          << c.what << " stands on a station";
    }
  }
  EXPECT_EQ(kinds["vehicle"], 2) << "parked, then moved";
  EXPECT_EQ(kinds["container"], 2);
  EXPECT_GE(kinds["person"], 1);
  EXPECT_EQ(kinds["materials"], 1);
  for (const SiteChange& c : layout.changes) {
    if (c.what == "person") EXPECT_TRUE(c.present[0] && !c.present[1] && !c.present[2]);
    if (c.what == "materials") EXPECT_TRUE(!c.present[0] && c.present[1] && c.present[2]);
  }
  // The stations see different sites; vegetation answers from within its crowns.
  const auto centres = [&](int station) {
    std::vector<std::array<double, 3>> c;
    for (const Box& b : StationSite(layout, station).boxes) c.push_back({b.centre.x(), b.centre.y(), b.centre.z()});
    std::sort(c.begin(), c.end());
    return c;
  };
  EXPECT_GT(StationSite(layout, 0).boxes.size(), layout.site.boxes.size());
  EXPECT_NE(centres(0), centres(1));
  EXPECT_EQ(centres(1), centres(2)) << "after the first set-up the site stays as it is";
  const SimStation st = sim.SimulateStation(0);
  size_t foliage = 0;
  for (const SimPoint& p : st.truth) foliage += p.foliage ? 1 : 0;
  EXPECT_GT(foliage, 0u);
  // Without changes the site is one.
  SimulationOptions still = o;
  still.site_changes = false;
  EXPECT_TRUE(Simulator(still).layout().changes.empty());
}

void ExpectInputError(const SimulationOptions& o, const std::string& needle) {
  try {
    o.Check();
    FAIL() << "no error for " << needle;
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
  }
}

TEST(Simulator, MalformedOptionsGiveClearErrors) {
  SimulationOptions o = Tiny();
  o.stations = 0;
  ExpectInputError(o, "--stations");
  o = Tiny();
  o.points_per_station = -5;
  ExpectInputError(o, "--points-per-station");
  o = Tiny();
  o.photos = -1;
  ExpectInputError(o, "--photos");
  o = Tiny();
  o.width = 0;
  ExpectInputError(o, "--width");
  o = Tiny();
  o.image_format = "gif";
  ExpectInputError(o, "--image-format");
  // A folder that cannot be created: under a plain file.
  const std::string dir = test::ScratchDir("sim_bad");
  { std::ofstream(dir + "/file") << "x"; }
  try {
    WriteSimulatedProject(Tiny(), dir + "/file/sub");
    FAIL() << "no error for an unwritable folder";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(dir + "/file/sub"), std::string::npos) << e.what();
  }
}

TEST(Simulator, CommandLineRejectsBadOptionsWithExitCode2) {
  const std::string dir = test::ScratchDir("sim_cli");
  std::string out;
  EXPECT_EQ(test::RunStationreg("simulate --out '" + dir + "/x' --stations 0", &out), 2);
  EXPECT_NE(out.find("--stations"), std::string::npos) << out;
  EXPECT_EQ(test::RunStationreg("simulate --out '" + dir + "/x' --points-per-station -3", &out), 2);
  EXPECT_NE(out.find("--points-per-station"), std::string::npos) << out;
  EXPECT_EQ(test::RunStationreg("simulate --stations 2", &out), 2);
  EXPECT_NE(out.find("--out"), std::string::npos) << out;
  EXPECT_EQ(test::RunStationreg("simulate --out '" + dir +
                                    "/ok' --stations 1 --points-per-station 500 --photos 1 "
                                    "--width 64 --height 48 --quiet",
                                &out),
            0)
      << out;
  EXPECT_TRUE(fs::exists(dir + "/ok/site.stationreg.json"));
  EXPECT_TRUE(fs::exists(dir + "/ok/S1_0.jpg"));
}

}  // namespace
}  // namespace stationreg::sim
