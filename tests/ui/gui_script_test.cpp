// End-to-end tests of the window under an X display (Xvfb on CI: `xvfb-run -a ctest`): a simulated
// site is opened, registered through a command script, and the whole window is compared with a
// baseline image. A missing baseline is written to tests/baselines and the test fails, so a new
// baseline is a deliberate act (look at it, then commit it).
#include <gtest/gtest.h>

#include <unistd.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>
#include <tuple>

#include "core/io/e57.h"
#include "core/io/project_io.h"
#include "core/pipeline/pipeline.h"
#include "core/registration/planes.h"
#include "tests/test_support.h"
#include "tests/ui/gui_support.h"

namespace fs = std::filesystem;
using stationreg::test::LargestUpPlane;
using stationreg::test::RunStationreg;
using stationreg::test::ScratchDir;
using stationreg::test::SimulatedSite;
using stationreg::test::SimulatedSiteSpec;
using stationreg::test::SmallSimulatedSite;
using stationreg::test::WriteScript;

namespace {

const std::string kBaselines = std::string(STATIONREG_TEST_DATA) + "/../baselines";

// Root-mean-square difference over all pixels and channels (0-255), or -1 when sizes differ.
double RmsDifference(const cv::Mat& a, const cv::Mat& b) {
  if (a.size() != b.size() || a.type() != b.type()) return -1;
  cv::Mat d;
  cv::absdiff(a, b, d);
  d.convertTo(d, CV_64F);
  const cv::Scalar s = cv::sum(d.mul(d));
  return std::sqrt((s[0] + s[1] + s[2]) / (double(a.total()) * a.channels()));
}

void CompareWithBaseline(const std::string& shot, const std::string& baseline_name, double tolerance) {
  const cv::Mat got = cv::imread(shot, cv::IMREAD_COLOR);
  ASSERT_FALSE(got.empty()) << "screenshot " << shot << " was not written";
  const std::string baseline = kBaselines + "/" + baseline_name;
  if (!fs::exists(baseline)) {
    fs::create_directories(kBaselines);
    fs::copy_file(shot, baseline, fs::copy_options::overwrite_existing);
    FAIL() << "no baseline " << baseline << ": wrote this run's screenshot there; look at it and commit it";
  }
  const cv::Mat want = cv::imread(baseline, cv::IMREAD_COLOR);
  const double rms = RmsDifference(got, want);
  if (rms < 0 || rms > tolerance) {
    const std::string keep = ScratchDir("gui_diff") + "/" + baseline_name;
    fs::copy_file(shot, keep, fs::copy_options::overwrite_existing);
    FAIL() << "screenshot differs from " << baseline << ": RMS " << rms << " > " << tolerance << " (sizes " << got.cols
           << "x" << got.rows << " vs " << want.cols << "x" << want.rows << "); this run's image: " << keep;
  }
}

// The lines of `text` that start with `prefix`.
std::vector<std::string> Lines(const std::string& text, const std::string& prefix) {
  std::vector<std::string> out;
  std::istringstream in(text);
  for (std::string l; std::getline(in, l);)
    if (l.rfind(prefix, 0) == 0) out.push_back(l);
  return out;
}

// Mean colour of a rectangle, to check that a region shows something (not the empty background).
cv::Scalar MeanOf(const cv::Mat& img, cv::Rect r) { return cv::mean(img(r & cv::Rect(0, 0, img.cols, img.rows))); }

}  // namespace

TEST(GuiScript, RegistersTheSiteAndMatchesTheBaselineScreenshot) {
  REQUIRE_DISPLAY();
  const std::string project = SmallSimulatedSite();
  const std::string dir = ScratchDir("gui_run");
  const std::string shot = dir + "/registered.png";
  const std::string script = WriteScript("register.txt",
                                         "# register the pair, show everything, take a picture\n"
                                         "select-pair S1 S2\n"
                                         "run all\n"
                                         "wait\n"
                                         "expect-status S2 fine\n"
                                         "colour-by-distance on\n"
                                         "pose original\n"
                                         "frames 1\n"
                                         "wait\n"
                                         "pose current\n"
                                         "colour-by-distance off\n"
                                         "show-matches on\n"
                                         "show-planes on\n"
                                         "camera fit\n"
                                         "screenshot " +
                                             shot +
                                             "\n"
                                             "export " +
                                             dir +
                                             "/result.json\n"
                                             "export " +
                                             dir +
                                             "/matches.csv\n"
                                             "save " +
                                             dir +
                                             "/saved.stationreg.json\n"
                                             "undo\n"
                                             "expect-status S2 not registered\n"
                                             "redo\n"
                                             "expect-status S2 fine\n"
                                             "quit\n");
  std::string out;
  const int rc = RunStationreg("gui " + project + " --width 1280 --height 800 --script " + script, &out);
  ASSERT_EQ(rc, 0) << out;
  EXPECT_NE(out.find("frames:"), std::string::npos) << "frame times are reported: " << out;
  // Colour by distance: at the registered pose far more of S2 lies near S1 than at its original
  // (unregistered) pose. The median is the clouds' point spacing at best, not the registration error.
  const auto distances = Lines(out, "log: distance of S2 to S1");
  ASSERT_EQ(distances.size(), 2u) << out;
  auto within = [](const std::string& l) {
    const size_t at = l.find("over the ");
    return at == std::string::npos ? -1.0 : std::stod(l.substr(at + 9));
  };
  EXPECT_GT(within(distances[0]), 50.0) << distances[0];
  EXPECT_GT(within(distances[0]), within(distances[1]) + 20.0) << distances[0] << " / " << distances[1];

  // The exports of the window are the pipeline's formats.
  std::ifstream rf(dir + "/result.json");
  ASSERT_TRUE(rf.good());
  const nlohmann::json result = nlohmann::json::parse(rf);
  EXPECT_EQ(result.at("format"), "stationreg-result");
  EXPECT_EQ(result.at("stations").at("S2").at("status"), "registered");
  ASSERT_EQ(result.at("pairs").size(), 1u);
  EXPECT_EQ(result.at("pairs")[0].at("status"), "ok");
  EXPECT_TRUE(fs::exists(dir + "/matches.csv"));
  const stationreg::Project saved = stationreg::LoadProject(dir + "/saved.stationreg.json");
  ASSERT_EQ(saved.stations.size(), 2u);
  ASSERT_TRUE(saved.stations[1].world_from_station.has_value());
  // Saved elsewhere: paths were rebased so the stations still resolve.
  EXPECT_TRUE(fs::exists(saved.Resolve(saved.stations[1].source.path)));
  ASSERT_FALSE(saved.stations[1].images.empty());
  EXPECT_TRUE(fs::exists(saved.Resolve(saved.stations[1].images[0].path)));

  // The 3D view (right of the 430-pixel panel, top 60 %) shows clouds, not only the background,
  // and the matches view below it shows the photos.
  const cv::Mat img = cv::imread(shot, cv::IMREAD_COLOR);
  ASSERT_EQ(img.cols, 1280);
  ASSERT_EQ(img.rows, 800);
  cv::Mat view = img(cv::Rect(440, 30, 830, 420)).clone(), grey;
  cv::cvtColor(view, grey, cv::COLOR_BGR2GRAY);
  cv::Mat edges;
  cv::Canny(grey, edges, 40, 120);
  EXPECT_GT(cv::countNonZero(edges), 2000) << "the 3D view looks empty";
  const cv::Scalar photos = MeanOf(img, cv::Rect(440, 540, 800, 250));
  EXPECT_GT(photos[0] + photos[1] + photos[2], 120.0) << "the matches view shows no photos";

  CompareWithBaseline(shot, "gui_small_site_registered.png", 6.0);
}

TEST(GuiScript, ScriptErrorEndsWithNonZeroExitAndTheMessage) {
  REQUIRE_DISPLAY();
  const std::string script = WriteScript("bad.txt", "camera fit\nfly-to the moon\n");
  std::string out;
  const int rc = RunStationreg("gui --script " + script, &out);
  EXPECT_EQ(rc, 2);
  EXPECT_NE(out.find("bad.txt:2"), std::string::npos) << out;
  EXPECT_NE(out.find("fly-to"), std::string::npos) << out;
}

TEST(GuiScript, CommandNeedingAProjectFailsWithAMessage) {
  REQUIRE_DISPLAY();
  const std::string script = WriteScript("noproject.txt", "run all\nquit\n");
  std::string out;
  const int rc = RunStationreg("gui --script " + script, &out);
  EXPECT_NE(rc, 0);
  EXPECT_NE(out.find("needs an open project"), std::string::npos) << out;
}

TEST(GuiScript, BrokenProjectFileIsReportedNotACrash) {
  REQUIRE_DISPLAY();
  const std::string dir = ScratchDir("gui_broken");
  std::ofstream(dir + "/broken.stationreg.json") << "{ \"format\": \"stationreg-project\", ";
  const std::string script = WriteScript("open_broken.txt", "quit\n");
  std::string out;
  const int rc = RunStationreg("gui " + dir + "/broken.stationreg.json --script " + script, &out);
  EXPECT_EQ(rc, 2);
  EXPECT_NE(out.find("broken.stationreg.json"), std::string::npos) << out;
}

TEST(GuiScript, FailedExpectationEndsWithExitThreeNamingTheStatus) {
  REQUIRE_DISPLAY();
  const std::string script = WriteScript("expect.txt", "expect-status S2 fine\nquit\n");
  std::string out;
  const int rc = RunStationreg("gui " + SmallSimulatedSite() + " --width 1024 --height 700 --script " + script, &out);
  EXPECT_EQ(rc, 3) << out;
  EXPECT_NE(out.find("is 'not registered'"), std::string::npos) << out;
}

namespace {

// A point of `station` on the plane `plane` about `distance` from the scanner (horizontally), with
// no point of the station above it, so the top view shows it unoccluded.
bool OpenPointOnPlane(const stationreg::Cloud& cloud, const stationreg::Plane& plane, const Eigen::Vector3d& origin,
                      double distance, Eigen::Vector3d* out) {
  double best = 1e9;
  for (uint32_t i : plane.inliers) {
    const Eigen::Vector3d p = cloud.positions[i].cast<double>();
    const double d = std::abs((p - origin).head<2>().norm() - distance);
    if (d >= best) continue;
    if (!stationreg::test::OpenToTheSky(cloud, p)) continue;
    best = d;
    *out = p;
    if (d < 0.2) break;
  }
  return best < 1e9;
}

// A seed for a new plane: a point of an up-facing surface on none of `planes`, open to the sky.
bool SeedOffThePlanes(const stationreg::Cloud& cloud, const std::vector<stationreg::Plane>& planes,
                      const Eigen::Vector3d& origin, const stationreg::PipelineOptions& options,
                      Eigen::Vector3d* seed) {
  using stationreg::Plane;
  std::vector<char> on_plane(cloud.size(), 0);
  for (const auto& pl : planes)
    for (uint32_t i : pl.inliers) on_plane[i] = 1;
  int tries = 0;
  for (size_t i = 0; i < cloud.size() && tries < 400; i += 97) {
    if (on_plane[i] || !cloud.positions[i].allFinite()) continue;
    ++tries;
    try {
      const Plane grown = stationreg::GrowPlane(cloud, i, origin, 999, options.planes);
      if (grown.normal.z() < 0.9) continue;
      size_t shared = 0;
      for (uint32_t k : grown.inliers) shared += on_plane[k];
      if (shared * 2 > grown.inliers.size()) continue;
      Plane only;
      only.inliers = grown.inliers;
      if (OpenPointOnPlane(cloud, only, cloud.positions[i].cast<double>(), 0.0, seed)) return true;
    } catch (const stationreg::InputError&) {
    }
  }
  return false;
}

std::string Xyz(const Eigen::Vector3d& p) {
  std::ostringstream os;
  os.precision(9);
  os << p.x() << " " << p.y() << " " << p.z();
  return os.str();
}

}  // namespace

TEST(GuiScript, PicksPlanesInTheViewPairsThemByHandAndGrowsAPlaneFromAPoint) {
  REQUIRE_DISPLAY();
  using stationreg::Plane;
  const std::string project = SmallSimulatedSite();
  // What the window will compute for the two stations (the same Session code, default options).
  const auto prepared = stationreg::test::PreparedPairSession(project);
  stationreg::Session& session = *prepared;
  const stationreg::PipelineOptions options;
  const auto& s1 = session.project().stations[0];
  const auto& s2 = session.project().stations[1];
  const auto& d1 = session.Data(0);
  const auto& d2 = session.Data(1);
  const Plane* g1 = LargestUpPlane(d1.planes);
  const Plane* g2 = LargestUpPlane(d2.planes);
  ASSERT_TRUE(g1 && g2) << "the simulated site has ground under both scanners";
  Eigen::Vector3d p1, p2;
  ASSERT_TRUE(OpenPointOnPlane(s1.cloud, *g1, d1.origin, 3.0, &p1));
  ASSERT_TRUE(OpenPointOnPlane(s2.cloud, *g2, d2.origin, 3.0, &p2));

  // A seed for a new plane: an up-facing surface on none of S1's planes, open to the sky.
  Eigen::Vector3d seed;
  ASSERT_TRUE(SeedOffThePlanes(s1.cloud, d1.planes, d1.origin, options, &seed));
  const int n1 = int(d1.planes.size());

  const std::string dir = ScratchDir("gui_picks");
  const std::string script = WriteScript("picks.txt",
                                         "select-pair S1 S2\n"
                                         "run all\n"
                                         "expect-status S2 fine\n"
                                         "camera top\n"
                                         "click-mode select-plane\n"
                                         "visible S2 off\n"
                                         "click-point S1 " +
                                             Xyz(p1) +
                                             "\n"
                                             "expect-picked-planes " +
                                             std::to_string(g1->id) +
                                             " -1\n"
                                             "visible S2 on\nvisible S1 off\n"
                                             "click-point S2 " +
                                             Xyz(p2) +
                                             "\n"
                                             "expect-picked-planes " +
                                             std::to_string(g1->id) + " " + std::to_string(g2->id) +
                                             "\n"
                                             "pair-picked-planes\n"
                                             "visible S1 on\n"
                                             "screenshot " +
                                             dir +
                                             "/picked.png\n"
                                             "run fine\n"
                                             "expect-status S2 fine\n"
                                             "export " +
                                             dir +
                                             "/hand.json\n"
                                             "visible S2 off\n"
                                             "click-mode seed-plane\n"
                                             "click-point S1 " +
                                             Xyz(seed) +
                                             "\n"
                                             "wait\n"
                                             "expect-planes S1 " +
                                             std::to_string(n1 + 1) +
                                             "\n"
                                             "expect-picked-planes " +
                                             std::to_string(n1) + " " + std::to_string(g2->id) +
                                             "\n"
                                             "colour-mode plane\nstation-colour S2 station\n"
                                             "screenshot " +
                                             dir +
                                             "/seeded.png\n"
                                             "click-point S1 " +
                                             Xyz(p1) +
                                             "\n"  // seeding on an extracted plane adds nothing
                                             "wait\n"
                                             "expect-planes S1 " +
                                             std::to_string(n1 + 1) +
                                             "\n"
                                             "expect-picked-planes " +
                                             std::to_string(g1->id) + " " + std::to_string(g2->id) +
                                             "\n"
                                             "quit\n");
  std::string out;
  const int rc = RunStationreg("gui " + project + " --width 1280 --height 800 --script " + script, &out);
  ASSERT_EQ(rc, 0) << out;
  // The hand pair went into the fine step.
  std::ifstream rf(dir + "/hand.json");
  ASSERT_TRUE(rf.good());
  const nlohmann::json result = nlohmann::json::parse(rf);
  bool found = false;
  for (const auto& pp : result.at("pairs")[0].at("fine").at("plane_pair_list"))
    if (pp.at("target_plane") == g1->id && pp.at("source_plane") == g2->id) found = pp.at("used").get<bool>();
  EXPECT_TRUE(found) << "the hand-picked ground pair T" << g1->id << "/S" << g2->id << " was used";
  EXPECT_TRUE(fs::exists(dir + "/picked.png"));
  EXPECT_TRUE(fs::exists(dir + "/seeded.png"));
}

TEST(GuiScript, ClickInNavigateModeIsAScriptError) {
  REQUIRE_DISPLAY();
  const std::string script = WriteScript("navclick.txt", "camera top\nclick 300 200\nquit\n");
  std::string out;
  const int rc = RunStationreg("gui " + SmallSimulatedSite() + " --width 1024 --height 700 --script " + script, &out);
  EXPECT_EQ(rc, 2) << out;
  EXPECT_NE(out.find("navigate mode"), std::string::npos) << out;
}

TEST(GuiScript, DroppedCloudFilesBecomeStationsAndABrokenOneIsNamed) {
  REQUIRE_DISPLAY();
  const std::string dir = ScratchDir("gui_drop");
  // Two walls and a floor, as PCD and as XYZ.
  std::ostringstream pts;
  int n = 0;
  for (int a = 0; a < 40; ++a)
    for (int b = 0; b < 40; ++b) {
      const double u = a * 0.1, v = b * 0.1;
      pts << u << " " << v << " 0\n"
          << u << " 0 " << v << "\n"
          << "0 " << u << " " << v << "\n";
      n += 3;
    }
  {
    std::ofstream f(dir + "/corner.pcd");
    f << "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\n"
         "COUNT 1 1 1\nWIDTH "
      << n << "\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS " << n << "\nDATA ascii\n"
      << pts.str();
  }
  std::ofstream(dir + "/corner.xyz") << pts.str();
  std::ofstream(dir + "/cut.ply") << "ply\nformat binary_little_endian 1.0\nelement vertex 1000\nproperty float x\n"
                                     "property float y\nproperty float z\nend_header\n\x01\x02";
  const std::string script = WriteScript("drop.txt",
                                         "select-pair S1 S2\nrun all\nexpect-status S2 fine\n"
                                         "drop " +
                                             dir + "/corner.pcd " + dir + "/corner.xyz " + dir +
                                             "/cut.ply\n"
                                             "station-colour S3 intensity\n"
                                             "expect-status S3 not registered\n"
                                             "expect-status S4 not registered\n"
                                             "expect-status S5 failed\n"
                                             "expect-status S2 fine\n"  // the registration is kept
                                             "save " +
                                             dir +
                                             "/grown.stationreg.json\n"
                                             "quit\n");
  std::string out;
  const int rc = RunStationreg("gui " + SmallSimulatedSite() + " --width 1024 --height 700 --script " + script, &out);
  ASSERT_EQ(rc, 0) << out;
  const stationreg::Project saved = stationreg::LoadProject(dir + "/grown.stationreg.json");
  ASSERT_EQ(saved.stations.size(), 5u);
  EXPECT_EQ(fs::path(saved.stations[2].source.path).filename(), "corner.pcd");
  EXPECT_EQ(fs::path(saved.stations[4].source.path).filename(), "cut.ply");
}

TEST(GuiScript, CoarseFromTheCloudsGeometryAlone) {
  REQUIRE_DISPLAY();
  const std::string dir = ScratchDir("gui_geometry");
  const std::string script = WriteScript("geometry.txt",
                                         "select-pair S1 S2\ncoarse-from geometry\nrun all\n"
                                         "expect-status S2 fine\npose coarse\nexport " +
                                             dir + "/result.json\nquit\n");
  std::string out;
  const int rc = RunStationreg("gui " + SmallSimulatedSite() + " --width 1024 --height 700 --script " + script, &out);
  ASSERT_EQ(rc, 0) << out;
  std::ifstream rf(dir + "/result.json");
  ASSERT_TRUE(rf.good());
  const nlohmann::json pair = nlohmann::json::parse(rf).at("pairs").at(0);
  EXPECT_EQ(pair.at("status"), "ok");
  EXPECT_EQ(pair.at("coarse_method"), "geometry") << pair.dump();
}

namespace {

// A four-station simulated site (the chain S1-S2-S3-S4 of the simulator), made once per test process.
const std::string& FourStationSite() {
  SimulatedSiteSpec spec;
  spec.stations = 4;
  spec.seed = 5;
  spec.points_per_station = 120000;
  return SimulatedSite(spec);
}

// Every station's pose relative to the reference against the ground truth's: the largest rotation
// (degrees) and translation (metres) error.
void WorstAgainstGroundTruth(const stationreg::Project& project, const stationreg::ProjectResult& result,
                             double* rot_deg, double* trans_m, std::string* worst) {
  using stationreg::Mat4;
  *rot_deg = *trans_m = 0;
  const std::string ref = result.reference;
  const int r = project.FindStation(ref);
  ASSERT_GE(r, 0);
  ASSERT_TRUE(project.stations[r].ground_truth_world_from_station.has_value());
  const Mat4 gt_ref = *project.stations[r].ground_truth_world_from_station;
  const Mat4 est_ref = *result.stations.at(ref).world_from_station;
  for (const auto& st : project.stations) {
    const auto& sr = result.stations.at(st.id);
    ASSERT_EQ(sr.status == stationreg::StationStatus::kRegistered || sr.status == stationreg::StationStatus::kReference,
              true)
        << st.id << ": " << ToString(sr.status) << " " << sr.reason;
    ASSERT_TRUE(sr.world_from_station && st.ground_truth_world_from_station) << st.id;
    const Mat4 est = stationreg::InverseRigid(est_ref) * *sr.world_from_station;
    const Mat4 gt = stationreg::InverseRigid(gt_ref) * *st.ground_truth_world_from_station;
    const stationreg::PoseError e = stationreg::ComparePoses(est, gt);
    if (e.rotation_error_deg > *rot_deg || e.translation_error_m > *trans_m) *worst = st.id;
    *rot_deg = std::max(*rot_deg, e.rotation_error_deg);
    *trans_m = std::max(*trans_m, e.translation_error_m);
  }
}

}  // namespace

// Registered out of order (S3 to S2 before S2 is tied to S1), the chain's tail is stale, never
// "fine"; Register all ties every station of the chain within 0.05 deg and 1 cm of the ground truth, with the
// poses of `stationreg register` to the last digit. Saved and reopened, the registration, statuses and grown
// planes come back and the merged cloud has every station; a link added by hand (S1-S3, closing the loop
// S1-S2-S3) and Register all again give `stationreg register`'s poses for the project with that pair.
TEST(GuiScript, OutOfOrderChainIsStaleUntilRegisterAllThenSavedWorkReopensAndExportsEveryStation) {
  REQUIRE_DISPLAY();
  // The simulator's chain S1-S2-S3-S4.
  const std::string project = FourStationSite();
  // The same with a link S1-S3 closing the loop S1-S2-S3, beside the site's files (for the CLI's run).
  const std::string loop_project = fs::path(FourStationSite()).parent_path() / "loop.stationreg.json";
  {
    std::ifstream in(FourStationSite());
    nlohmann::json j = nlohmann::json::parse(in);
    j["pairs"].push_back({"S1", "S3"});
    std::ofstream(loop_project) << j.dump(1);
  }
  const stationreg::Project truth = stationreg::LoadProject(project);
  const std::string dir = ScratchDir("gui_chain");
  // A point of S4 off its planes, to grow one there before saving.
  stationreg::Session session(stationreg::LoadProject(project));
  const stationreg::PipelineOptions options;
  session.PrepareStationFor(3, options, false, true);
  Eigen::Vector3d seed;
  ASSERT_TRUE(SeedOffThePlanes(session.project().stations[3].cloud, session.Data(3).planes, session.Data(3).origin,
                               options, &seed));
  const size_t s4_planes = session.Data(3).planes.size();
  const std::string saved = dir + "/saved.stationreg.json";
  const std::string script = WriteScript("chain.txt",
                                         "select-pair S2 S3\n"
                                         "run all\n"
                                         "expect-status S3 stale\n"
                                         "expect-status S2 not registered\n"
                                         "expect-link S2 S3 ok\n"
                                         "expect-link S1 S2 not run\n"
                                         "register-all\n"
                                         "expect-status S1 reference\n"
                                         "expect-status S2 fine\n"
                                         "expect-status S3 fine\n"
                                         "expect-status S4 fine\n"
                                         "expect-link S1 S2 ok\n"
                                         "expect-link S3 S4 ok\n"
                                         "print-links\n"
                                         "seed-plane S4 " +
                                             Xyz(seed) +
                                             "\n"
                                             "wait\n"
                                             "expect-planes S4 " +
                                             std::to_string(s4_planes + 1) +
                                             "\n"
                                             "reject-plane-pair 0 1\n"
                                             "export " +
                                             dir +
                                             "/result.json\n"
                                             "save " +
                                             saved +
                                             "\n"
                                             "quit\n");
  std::string out;
  int rc = RunStationreg("gui " + project + " --width 1280 --height 720 --script " + script, &out);
  ASSERT_EQ(rc, 0) << out;
  // The links table: every project pair, ok, with its figures; a chain has no loop.
  const auto links = Lines(out, "link ");
  ASSERT_EQ(links.size(), 3u) << out;
  for (const auto& l : links) {
    EXPECT_NE(l.find("loop_deg=-1"), std::string::npos) << l;
    EXPECT_NE(l.find(" ok "), std::string::npos) << l;
    // Inliers where the coarse step counts them (photos, geometry), none from planes.
    const bool counted = l.find("method=photos") != std::string::npos || l.find("method=geometry") != std::string::npos;
    EXPECT_EQ(l.find("inliers=-1") == std::string::npos, counted) << l;
    EXPECT_EQ(l.find("rmse_mm=-1"), std::string::npos) << l;
    EXPECT_EQ(l.find("overlap_pct=-1"), std::string::npos) << l;
    EXPECT_EQ(l.find("weakest=-"), std::string::npos) << l;
  }
  // Register all is `stationreg register`: the same poses to the last digit.
  auto same_as_cli = [&](const std::string& project_file, const stationreg::ProjectResult& window,
                         const std::string& name) {
    std::string cli_out;
    ASSERT_EQ(RunStationreg("register " + project_file + " --json " + dir + "/" + name + " --quiet", &cli_out), 0)
        << cli_out;
    const stationreg::ProjectResult cli = stationreg::ReadResultJson(dir + "/" + name);
    for (const auto& st : truth.stations) {
      ASSERT_TRUE(cli.stations.at(st.id).world_from_station && window.stations.at(st.id).world_from_station) << st.id;
      EXPECT_LT((*cli.stations.at(st.id).world_from_station - *window.stations.at(st.id).world_from_station)
                    .cwiseAbs()
                    .maxCoeff(),
                1e-9)
          << name << " " << st.id;
    }
    double cli_rot = 0, cli_trans = 0;
    std::string cli_worst;
    WorstAgainstGroundTruth(truth, cli, &cli_rot, &cli_trans, &cli_worst);
    std::cout << "stationreg register " << fs::path(project_file).filename().string() << ": worst station " << cli_worst
              << " " << cli_rot << " deg, " << cli_trans * 1000 << " mm\n";
  };
  double rot = 0, trans = 0;
  std::string worst;
  const stationreg::ProjectResult result = stationreg::ReadResultJson(dir + "/result.json");
  WorstAgainstGroundTruth(truth, result, &rot, &trans, &worst);
  std::cout << "register-all (chain): worst station " << worst << " " << rot << " deg, " << trans * 1000 << " mm\n";
  same_as_cli(project, result, "cli.json");
  // Against the ground truth: within 0.05 deg and 1 cm (the figures), every station of the chain.
  EXPECT_LT(rot, 0.05) << worst;
  EXPECT_LT(trans, 0.01) << worst;
  ASSERT_TRUE(fs::exists(dir + "/saved.stationreg.result.json")) << "the registration is saved beside the project";

  // Reopened: the same statuses, links and poses, the grown plane and the plane choice, and an export
  // that leaves nobody out.
  const std::string script2 = WriteScript("reopen.txt",
                                          "expect-status S2 fine\n"
                                          "expect-status S3 fine\n"
                                          "expect-status S4 fine\n"
                                          "expect-link S2 S3 ok\n"
                                          "expect-planes S4 " +
                                              std::to_string(s4_planes + 1) +
                                              "\n"
                                              "export " +
                                              dir +
                                              "/reopened.json\n"
                                              "export " +
                                              dir +
                                              "/merged.ply\n"
                                              "wait\n"
                                              "save " +
                                              dir +
                                              "/again.stationreg.json\n"
                                              "add-link S1 S3\n"
                                              "expect-link S1 S3 not run\n"
                                              "register-all\n"
                                              "expect-link S1 S3 ok\n"
                                              "expect-status S4 fine\n"
                                              "print-links\n"
                                              "export " +
                                              dir +
                                              "/loop.json\n"
                                              "quit\n");
  rc = RunStationreg("gui " + saved + " --width 1280 --height 720 --script " + script2, &out);
  ASSERT_EQ(rc, 0) << out;
  // The loop's misclosure on its three links, none on S3-S4; the poses are `stationreg register`'s for the
  // project with that pair.
  const auto loop_links = Lines(out, "link ");
  ASSERT_EQ(loop_links.size(), 4u) << out;
  for (const auto& l : loop_links) {
    const bool in_loop = l.rfind("link S3 S4 ", 0) != 0;
    EXPECT_EQ(l.find("loop_deg=-1") == std::string::npos, in_loop) << l;
    EXPECT_NE(l.find(" ok "), std::string::npos) << l;
  }
  const stationreg::ProjectResult loop = stationreg::ReadResultJson(dir + "/loop.json");
  ASSERT_EQ(loop.loops.size(), 1u);
  double loop_rot = 0, loop_trans = 0;
  std::string loop_worst;
  WorstAgainstGroundTruth(truth, loop, &loop_rot, &loop_trans, &loop_worst);
  std::cout << "register-all (chain + S1-S3): worst station " << loop_worst << " " << loop_rot << " deg, "
            << loop_trans * 1000 << " mm\n";
  same_as_cli(loop_project, loop, "cli_loop.json");
  // The loop averages S3 between its two paths; S4 hangs on S3-S4 alone and carries both errors (about
  // 0.04 deg each on this site): within 0.1 deg and 1 cm.
  EXPECT_LT(loop_rot, 0.1) << loop_worst;
  EXPECT_LT(loop_trans, 0.01) << loop_worst;
  EXPECT_NE(out.find("registration read back"), std::string::npos) << out;
  EXPECT_EQ(out.find("left out"), std::string::npos) << out;
  EXPECT_EQ(out.find("leaves out"), std::string::npos) << out;
  const stationreg::ProjectResult reopened = stationreg::ReadResultJson(dir + "/reopened.json");
  for (const auto& st : truth.stations) {
    const auto& a = result.stations.at(st.id);
    const auto& b = reopened.stations.at(st.id);
    EXPECT_EQ(a.status, b.status) << st.id;
    ASSERT_TRUE(a.world_from_station && b.world_from_station) << st.id;
    EXPECT_LT((*a.world_from_station - *b.world_from_station).cwiseAbs().maxCoeff(), 1e-9) << st.id;
  }
  EXPECT_EQ(reopened.pairs.size(), result.pairs.size());
  // The merged cloud holds points of all four stations (its header's vertex count).
  std::ifstream ply(dir + "/merged.ply", std::ios::binary);
  ASSERT_TRUE(ply.good());
  std::string line;
  size_t vertices = 0;
  while (std::getline(ply, line) && line != "end_header")
    if (line.rfind("element vertex ", 0) == 0) vertices = std::stoul(line.substr(15));
  EXPECT_GT(vertices, 3u * 120000u) << "four stations' points, less voxel duplicates";
  // The saved work's window block survives a second save unchanged.
  auto window_block = [](const std::string& path) {
    std::ifstream f(path);
    return nlohmann::json::parse(f).at("window");
  };
  const nlohmann::json w1 = window_block(dir + "/saved.stationreg.result.json");
  const nlohmann::json w2 = window_block(dir + "/again.stationreg.result.json");
  EXPECT_EQ(w1.at("plane_choices"), w2.at("plane_choices"));
  EXPECT_EQ(w1.at("grown_planes"), w2.at("grown_planes"));
  EXPECT_EQ(w1.at("plane_choices").size(), 1u) << w1.dump();

  // A saved seed that no longer fits the cloud is named; the station and the registration stay.
  {
    std::ifstream in(dir + "/again.stationreg.result.json");
    nlohmann::json j = nlohmann::json::parse(in);
    ASSERT_EQ(j.at("window").at("grown_planes").size(), 1u);
    j["window"]["grown_planes"][0]["point"] = 4000000000u;
    std::ofstream(dir + "/again.stationreg.result.json") << j.dump(1);
  }
  const std::string script3 = WriteScript("reopen_bad_seed.txt",
                                          "expect-status S4 fine\n"
                                          "expect-planes S4 " +
                                              std::to_string(s4_planes) +
                                              "\n"
                                              "quit\n");
  rc = RunStationreg("gui " + dir + "/again.stationreg.json --width 1024 --height 700 --script " + script3, &out);
  ASSERT_EQ(rc, 0) << out;
  EXPECT_NE(out.find("the saved plane grown from point 4000000000 is not grown again"), std::string::npos) << out;
}

// A link re-run that fails leaves the stations resting on it stale (amber), at the earlier pose; an
// export that would include them asks first, and one that leaves stations out says which and why.
TEST(GuiScript, AFailedReRunMakesItsDependantsStaleAndTheExportAsksFirst) {
  REQUIRE_DISPLAY();
  const std::string project = FourStationSite();
  const std::string dir = ScratchDir("gui_stale");
  const std::string script = WriteScript("stale.txt",
                                         "register-all\n"
                                         "expect-status S4 fine\n"
                                         "select-pair S2 S3\n"
                                         "coarse-from photos\n"
                                         "set coarse.min_matches 1000000\n"
                                         "run coarse\n"
                                         "expect-link S2 S3 stale\n"
                                         "expect-status S2 fine\n"
                                         "expect-status S3 stale\n"
                                         "expect-status S4 stale\n"
                                         "screenshot " +
                                             dir +
                                             "/stale.png\n"
                                             "answer leave\n"
                                             "export " +
                                             dir +
                                             "/without.json\n"
                                             "answer include\n"
                                             "export " +
                                             dir +
                                             "/with.json\n"
                                             "undo\n"
                                             "expect-status S4 fine\n"
                                             "quit\n");
  std::string out;
  const int rc = RunStationreg("gui " + project + " --width 1280 --height 720 --script " + script, &out);
  ASSERT_EQ(rc, 0) << out;
  EXPECT_NE(out.find("Stale (their poses rest on a link that no longer holds): S3"), std::string::npos) << out;
  const stationreg::ProjectResult without = stationreg::ReadResultJson(dir + "/without.json");
  EXPECT_EQ(without.stations.at("S2").status, stationreg::StationStatus::kRegistered);
  EXPECT_EQ(without.stations.at("S3").status, stationreg::StationStatus::kUnregistered);
  EXPECT_NE(without.stations.at("S3").reason.find("stale"), std::string::npos) << without.stations.at("S3").reason;
  const stationreg::ProjectResult with = stationreg::ReadResultJson(dir + "/with.json");
  EXPECT_EQ(with.stations.at("S4").status, stationreg::StationStatus::kRegistered);
  // The status is drawn amber in the stations list and the links table.
  const cv::Mat img = cv::imread(dir + "/stale.png", cv::IMREAD_COLOR);
  ASSERT_FALSE(img.empty());
  cv::Mat amber;
  cv::inRange(img(cv::Rect(0, 0, 420, img.rows)), cv::Scalar(20, 140, 235), cv::Scalar(60, 180, 255), amber);
  EXPECT_GT(cv::countNonZero(amber), 30) << "amber text in the left panel";
}

// Find pairs (whole sites) in the window: on the site's stations listed in a shuffled order with no pairs,
// the links, candidates and poses of `stationreg register --pairs auto`; the link graph drawn with its loops;
// a link dropped by hand leaves the poses and the project's pairs at once, and Register all and `stationreg
// register` on the saved project agree without it; added back, its earlier run is in effect again.
TEST(GuiScript, FindPairsGivesTheLinksOfRegisterPairsAutoAndTheOperatorDropsAndAddsLinks) {
  REQUIRE_DISPLAY();
  const std::string dir = ScratchDir("gui_find");
  const std::string project = fs::path(FourStationSite()).parent_path() / "shuffled.stationreg.json";
  {
    std::ifstream in(FourStationSite());
    nlohmann::json j = nlohmann::json::parse(in);
    nlohmann::json shuffled = nlohmann::json::array();
    for (int k : {2, 0, 3, 1}) shuffled.push_back(j["stations"][k]);
    j["stations"] = shuffled;
    j.erase("pairs");
    j["reference"] = "S1";
    std::ofstream(project) << j.dump(1);
  }
  const stationreg::Project truth = stationreg::LoadProject(project);
  std::string out;
  ASSERT_EQ(RunStationreg("register " + project + " --pairs auto --json " + dir + "/cli_auto.json --quiet", &out), 0)
      << out;
  const stationreg::ProjectResult cli = stationreg::ReadResultJson(dir + "/cli_auto.json");
  ASSERT_GE(cli.pairs.size(), 3u) << "the site's four stations join by at least three links";
  // The link to drop: one in a loop when there is one (its stations stay registered), else the last.
  std::pair<std::string, std::string> drop{cli.pairs.back().target, cli.pairs.back().source};
  bool drop_in_loop = false;
  for (const auto& p : cli.pairs) {
    for (const auto& l : cli.loops)
      for (size_t k = 0; k < l.stations.size() && !drop_in_loop; ++k) {
        const std::string& a = l.stations[k];
        const std::string& b = l.stations[(k + 1) % l.stations.size()];
        if ((a == p.target && b == p.source) || (a == p.source && b == p.target)) {
          drop = {p.target, p.source};
          drop_in_loop = true;
        }
      }
  }
  const std::string link = drop.first + " " + drop.second;
  const std::string shot = dir + "/graph.png";
  const std::string script = WriteScript("find.txt",
                                         "find-pairs\n"
                                         "frames 3\n"
                                         "cancel\n"
                                         "wait\n"
                                         "print-candidates\n"
                                         "find-pairs\n"
                                         "print-candidates\n"
                                         "print-graph\n"
                                         "export " +
                                             dir +
                                             "/found.json\n"
                                             "show-graph on\n"
                                             "screenshot " +
                                             shot +
                                             "\n"
                                             "drop-link " +
                                             link +
                                             "\n"
                                             "expect-link " +
                                             link +
                                             " dropped\n"
                                             "print-graph\n"
                                             "register-all\n"
                                             "export " +
                                             dir +
                                             "/dropped.json\n"
                                             "save " +
                                             dir +
                                             "/edited.stationreg.json\n"
                                             "add-link " +
                                             link +
                                             "\n"
                                             "expect-link " +
                                             link +
                                             " ok\n"
                                             "register-all\n"
                                             "expect-link " +
                                             link +
                                             " ok\n"
                                             "export " +
                                             dir +
                                             "/readded.json\n"
                                             "quit\n");
  const int rc = RunStationreg("gui " + project + " --width 1280 --height 720 --script " + script, &out);
  ASSERT_EQ(rc, 0) << out;

  // Cancelled, it left nothing behind (no candidates printed before the second run); then the candidates and
  // their verdicts are the command line's.
  EXPECT_NE(out.find("find pairs cancelled"), std::string::npos) << out;
  const auto candidates = Lines(out, "candidate ");
  ASSERT_EQ(candidates.size(), cli.candidates.size()) << out;
  for (const auto& c : cli.candidates) {
    const std::string head =
        "candidate " + c.candidate.target + " " + c.candidate.source + " " + (c.accepted ? "accepted" : "rejected");
    bool found = false;
    for (const auto& l : candidates) found |= l.rfind(head, 0) == 0;
    EXPECT_TRUE(found) << head << "\n" << out;
  }
  // The links and the poses too, to the last digit.
  const stationreg::ProjectResult found = stationreg::ReadResultJson(dir + "/found.json");
  ASSERT_EQ(found.pairs.size(), cli.pairs.size());
  for (size_t k = 0; k < cli.pairs.size(); ++k) {
    EXPECT_EQ(found.pairs[k].target, cli.pairs[k].target);
    EXPECT_EQ(found.pairs[k].source, cli.pairs[k].source);
    EXPECT_EQ(found.pairs[k].ok, cli.pairs[k].ok);
  }
  EXPECT_EQ(found.candidates.size(), cli.candidates.size());
  auto same_poses = [&](const stationreg::ProjectResult& a, const stationreg::ProjectResult& b, double tol,
                        const std::string& what) {
    for (const auto& st : truth.stations) {
      const auto& x = a.stations.at(st.id);
      const auto& y = b.stations.at(st.id);
      EXPECT_EQ(x.status, y.status) << what << " " << st.id;
      if (!x.world_from_station || !y.world_from_station) continue;
      EXPECT_LT((*x.world_from_station - *y.world_from_station).cwiseAbs().maxCoeff(), tol) << what << " " << st.id;
    }
  };
  same_poses(found, cli, 1e-9, "find pairs vs register --pairs auto");
  double rot = 0, trans = 0;
  std::string worst;
  WorstAgainstGroundTruth(truth, found, &rot, &trans, &worst);
  std::cout << "find pairs: " << cli.candidates.size() << " candidates, " << cli.pairs.size() << " links, "
            << cli.loops.size() << " loop(s); worst station " << worst << " " << rot << " deg, " << trans * 1000
            << " mm\n";

  // The graph: every station, every link ok, the loops counted; after the drop the link is dashed and,
  // when it was in a loop, one loop fewer.
  const auto graphs = Lines(out, "graph ");
  ASSERT_EQ(graphs.size(), 2u) << out;
  EXPECT_EQ(graphs[0], "graph stations=4 links=" + std::to_string(cli.pairs.size()) +
                           " loops=" + std::to_string(cli.loops.size()));
  const size_t loops_after = drop_in_loop ? cli.loops.size() - 1 : cli.loops.size();
  EXPECT_EQ(graphs[1],
            "graph stations=4 links=" + std::to_string(cli.pairs.size() - 1) + " loops=" + std::to_string(loops_after));
  const auto edges = Lines(out, "edge ");
  ASSERT_EQ(edges.size(), 2 * cli.pairs.size()) << out;
  for (size_t k = 0; k < cli.pairs.size(); ++k) EXPECT_NE(edges[k].find(" ok loop="), std::string::npos) << edges[k];
  EXPECT_EQ(edges.back(), "edge " + link + " dropped loop=0");
  const auto nodes = Lines(out, "node ");
  ASSERT_EQ(nodes.size(), 8u) << out;
  EXPECT_EQ(nodes[1].rfind("node S1 reference", 0), 0u) << nodes[1];  // S1, second in the file, is the reference
  // The graph tab is drawn: its ok links green in the bottom panel.
  const cv::Mat img = cv::imread(shot, cv::IMREAD_COLOR);
  ASSERT_FALSE(img.empty());
  cv::Mat green;
  cv::inRange(img(cv::Rect(440, img.rows * 6 / 10, img.cols - 440, img.rows * 4 / 10)), cv::Scalar(90, 240, 90),
              cv::Scalar(115, 255, 115), green);
  EXPECT_GT(cv::countNonZero(green), 100) << "green link lines in the link graph";

  // Dropped: the saved project's pairs leave it out, and `stationreg register` on it gives the window's poses.
  const stationreg::Project edited = stationreg::LoadProject(dir + "/edited.stationreg.json");
  EXPECT_FALSE(edited.auto_pairs);
  EXPECT_EQ(edited.pairs.size(), cli.pairs.size() - 1);
  for (const auto& p : edited.pairs) EXPECT_FALSE(p == drop) << "the dropped link is not a pair of the project";
  // The candidates are saved with the work, to be read back on open.
  EXPECT_EQ(stationreg::ReadResultJson(dir + "/edited.stationreg.result.json").candidates.size(),
            cli.candidates.size());
  ASSERT_EQ(
      RunStationreg("register " + dir + "/edited.stationreg.json --json " + dir + "/cli_edited.json --quiet", &out), 0)
      << out;
  same_poses(stationreg::ReadResultJson(dir + "/dropped.json"), stationreg::ReadResultJson(dir + "/cli_edited.json"),
             1e-9, "after the drop vs register of the saved project");
  // Added back and registered: ok, the poses as found (the pose graph over the same links in another order).
  const stationreg::ProjectResult readded = stationreg::ReadResultJson(dir + "/readded.json");
  same_poses(readded, found, 1e-6, "added back vs found");
}

// Register all is cancelled from the script and leaves nothing behind; an export that leaves
// unregistered stations out names them and why before it writes.
TEST(GuiScript, RegisterAllCancelsAndAnExportLeavingStationsOutSaysWhichAndWhy) {
  REQUIRE_DISPLAY();
  const std::string dir = ScratchDir("gui_leftout");
  const std::string script = WriteScript("leftout.txt",
                                         "register-all\n"
                                         "frames 3\n"
                                         "cancel\n"
                                         "wait\n"
                                         "expect-status S2 not registered\n"
                                         "expect-link S1 S2 not run\n"
                                         "select-pair S1 S2\n"
                                         "run all\n"
                                         "export " +
                                             dir +
                                             "/partial.json\n"
                                             "quit\n");
  std::string out;
  const int rc = RunStationreg("gui " + FourStationSite() + " --width 1280 --height 720 --script " + script, &out);
  ASSERT_EQ(rc, 0) << out;
  EXPECT_NE(out.find("register all pairs cancelled"), std::string::npos) << out;
  EXPECT_NE(out.find("leaves out S3 (not registered"), std::string::npos) << out;
  EXPECT_NE(out.find("S4 (not registered"), std::string::npos) << out;
  EXPECT_TRUE(fs::exists(dir + "/partial.json"));
}

namespace {

// The names in a folder, sorted.
std::vector<std::string> FolderNames(const std::string& dir) {
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(dir)) names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  return names;
}

std::string FileText(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// A pair large enough that writing its merged cloud takes hundreds of frames' time (about 0.6 s for the
// 3 million points on the build machine): the script's `quit` comes one frame after `export` starts, and a
// small site's export can finish within that frame.
const std::string& LargeSimulatedPair() {
  SimulatedSiteSpec spec;
  spec.points_per_station = 1500000;
  spec.photos = 1;
  spec.width = 320;
  spec.height = 240;
  return SimulatedSite(spec);
}

}  // namespace

// Quitting while an export or a registration runs (the script's `quit`, as closing the window does:
// both end the frame loop and cancel the job) leaves the earlier outputs as they were and no temporary
// file beside them. The earlier files hold text no export writes, so a finished export would show.
TEST(GuiScript, QuitDuringAnExportOrARegistrationLeavesTheEarlierOutputsAndNoTemporaryFile) {
  REQUIRE_DISPLAY();
  const std::string dir = ScratchDir("gui_quit");
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string earlier = "earlier output, not written by an export\n";
  for (const std::string name : {"merged.ply", "merged.e57"}) std::ofstream(dir + "/" + name) << earlier;
  const std::vector<std::string> before = FolderNames(dir);
  for (const std::string name : {"merged.ply", "merged.e57"}) {
    const std::string out_path = dir + "/" + name;
    const std::string script = WriteScript("quit_export.txt",
                                           "register-all\n"
                                           "wait\n"
                                           "export " +
                                               out_path +
                                               "\n"
                                               "quit\n");
    std::string out;
    const int rc = RunStationreg("gui " + LargeSimulatedPair() + " --width 1024 --height 700 --script " + script, &out);
    EXPECT_EQ(rc, 0) << out;
    EXPECT_NE(out.find("export " + out_path + " started"), std::string::npos) << out;
    EXPECT_EQ(FileText(out_path), earlier) << name << ": the quit export replaced the earlier file\n" << out;
    EXPECT_EQ(FolderNames(dir), before) << name << ": a file was left beside the outputs";
  }
  // Quit during a registration: the project and result saved earlier stay as they were.
  const std::string saved = dir + "/saved.stationreg.json";
  {
    const std::string script = WriteScript("quit_save.txt", "save " + saved + "\nquit\n");
    std::string out;
    ASSERT_EQ(RunStationreg("gui " + SmallSimulatedSite() + " --width 1024 --height 700 --script " + script, &out), 0)
        << out;
  }
  const std::vector<std::string> saved_files = FolderNames(dir);
  std::map<std::string, std::string> texts;
  for (const std::string& n : saved_files) texts[n] = FileText(dir + "/" + n);
  {
    const std::string script = WriteScript("quit_register.txt", "register-all\nframes 2\nquit\n");
    std::string out;
    const int rc = RunStationreg("gui " + saved + " --width 1024 --height 700 --script " + script, &out);
    EXPECT_EQ(rc, 0) << out;
    EXPECT_NE(out.find("register all pairs started"), std::string::npos) << out;
  }
  EXPECT_EQ(FolderNames(dir), saved_files) << "a file was left or removed by the quit registration";
  for (const std::string& n : saved_files) EXPECT_EQ(FileText(dir + "/" + n), texts[n]) << n << " changed";
}

// The Export panel's E57 choices through the script: the registered job (one scan per station, its pose the
// window's result) and, with `merged`, one merged scan of every station's points.
TEST(GuiScript, ExportsTheRegisteredJobAndOneMergedScanAsE57) {
  REQUIRE_DISPLAY();
  const std::string dir = ScratchDir("gui_e57");
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string script =
      WriteScript("e57_export.txt", "register-all\nwait\nexport " + dir + "/result.json\nexport " + dir +
                                        "/job.e57\nwait\nexport " + dir + "/merged.e57 merged\nwait\nquit\n");
  std::string out;
  ASSERT_EQ(RunStationreg("gui " + SmallSimulatedSite() + " --width 1024 --height 700 --script " + script, &out), 0)
      << out;
  using namespace stationreg;
  const ProjectResult result = ReadResultJson(dir + "/result.json");
  const E57Summary job = InspectE57(dir + "/job.e57");
  ASSERT_EQ(job.scans.size(), 2u) << out;
  uint64_t points = 0;
  for (const E57ScanInfo& scan : job.scans) {
    const auto it = result.stations.find(scan.name);
    ASSERT_NE(it, result.stations.end()) << scan.name;
    ASSERT_TRUE(scan.world_from_station && it->second.world_from_station) << scan.name;
    EXPECT_LT((*scan.world_from_station - *it->second.world_from_station).cwiseAbs().maxCoeff(), 1e-9) << scan.name;
    points += scan.points;
  }
  EXPECT_GT(job.images.size(), 0u) << "the stations' photos go with their scans";
  const E57Summary merged = InspectE57(dir + "/merged.e57");
  ASSERT_EQ(merged.scans.size(), 1u) << out;
  EXPECT_EQ(merged.scans[0].points, points);
  EXPECT_TRUE(merged.images.empty());
  // Any other second word is refused when the script is read, before the window does anything.
  const std::string bad = WriteScript("e57_bad.txt", "export " + dir + "/x.e57 twice\nquit\n");
  EXPECT_NE(RunStationreg("gui " + SmallSimulatedSite() + " --width 1024 --height 700 --script " + bad, &out), 0);
  EXPECT_NE(out.find("expects merged, got 'twice'"), std::string::npos) << out;
  EXPECT_FALSE(fs::exists(dir + "/x.e57"));
}

// An X display of our own (Xvfb) whose X resources say Xft.dpi 192, as a HiDPI desktop's do: GLFW reports
// a content scale of 2 for windows on it. Empty when Xvfb or xprop (x11-utils) cannot be run; `why` says so.
class HiDpiDisplay {
 public:
  HiDpiDisplay() {
    if (std::system("command -v Xvfb >/dev/null 2>&1 && command -v xprop >/dev/null 2>&1") != 0) {
      why = "Xvfb or xprop (x11-utils) is not installed";
      return;
    }
    const std::string dir = ScratchDir("gui_hidpi");
    for (int n = 70 + int(::getpid() % 50), tries = 0; tries < 20; ++n, ++tries) {
      if (fs::exists("/tmp/.X11-unix/X" + std::to_string(n)) || fs::exists("/tmp/.X" + std::to_string(n) + "-lock"))
        continue;
      const std::string pid_file = dir + "/xvfb.pid";
      // -noreset: the resources set below stay when xprop disconnects.
      const std::string start = "Xvfb :" + std::to_string(n) + " -noreset -nolisten tcp -screen 0 2600x1500x24 >" +
                                dir + "/xvfb.log 2>&1 & echo $! >" + pid_file;
      if (std::system(start.c_str()) != 0) continue;
      std::ifstream(pid_file) >> pid_;
      const std::string d = ":" + std::to_string(n);
      bool up = false;
      for (int k = 0; k < 50 && !up; ++k) {
        up = std::system(("xprop -display " + d + " -root >/dev/null 2>&1").c_str()) == 0;
        if (!up) std::system("sleep 0.1");
      }
      if (up && std::system(("xprop -display " + d +
                             " -root -f RESOURCE_MANAGER 8s -set RESOURCE_MANAGER 'Xft.dpi: 192' >/dev/null 2>&1")
                                .c_str()) == 0) {
        display = d;
        return;
      }
      Stop();
    }
    why = "no Xvfb display could be started (see " + dir + "/xvfb.log)";
  }
  ~HiDpiDisplay() { Stop(); }
  std::string display, why;

 private:
  void Stop() {
    if (pid_ > 0) std::system(("kill " + std::to_string(pid_) + " 2>/dev/null").c_str());
    pid_ = -1;
  }
  long pid_ = -1;
};

// Runs stationreg with DISPLAY set to `display` (then restored).
int RunOnDisplay(const std::string& display, const std::string& args, std::string* out) {
  const char* was = std::getenv("DISPLAY");
  const std::string saved = was ? was : "";
  ::setenv("DISPLAY", display.c_str(), 1);
  const int rc = RunStationreg(args, out);
  if (was) ::setenv("DISPLAY", saved.c_str(), 1);
  else ::unsetenv("DISPLAY");
  return rc;
}

// The interface at 1280x720 on a 96 dpi display (scale 1) and at 2560x1440 on a display whose desktop says
// 192 dpi (content scale 2, picked up by the window without --ui-scale): DejaVu Sans sized by the scale,
// every section of the panel reachable, compared with baselines.
TEST(GuiScript, FontAndLayoutAt1280x720And2560x1440MatchTheBaselines) {
  REQUIRE_DISPLAY();
  HiDpiDisplay hidpi;
  const std::string dir = ScratchDir("gui_layout");
  for (const auto& [w, h, scale] : {std::tuple{1280, 720, 1}, std::tuple{2560, 1440, 2}}) {
    if (scale == 2 && hidpi.display.empty()) GTEST_SKIP() << "no HiDPI display for the 2560x1440 layout: " << hidpi.why;
    const std::string name = "gui_layout_" + std::to_string(w) + "x" + std::to_string(h) + ".png";
    const std::string shot = dir + "/" + name;
    const std::string script = WriteScript("layout.txt",
                                           "select-pair S1 S2\n"
                                           "run all\n"
                                           "camera top\n"
                                           "screenshot " +
                                               shot +
                                               "\n"
                                               "quit\n");
    std::string out;
    const std::string args = "gui " + SmallSimulatedSite() + " --width " + std::to_string(w) + " --height " +
                             std::to_string(h) + " --script " + script;
    const int rc = scale == 1 ? RunStationreg(args, &out) : RunOnDisplay(hidpi.display, args, &out);
    ASSERT_EQ(rc, 0) << out;
    EXPECT_NE(out.find("DejaVuSans.ttf at " + std::to_string(15 * scale) + " px (scale " + std::to_string(scale) +
                       ".00 from the content scale"),
              std::string::npos)
        << out;
    const cv::Mat img = cv::imread(shot, cv::IMREAD_COLOR);
    ASSERT_EQ(img.cols, w);
    ASSERT_EQ(img.rows, h);
    CompareWithBaseline(shot, name, 6.0);
  }
  // --ui-scale still overrides the display's scale.
  const std::string script = WriteScript("override.txt", "quit\n");
  std::string out;
  ASSERT_EQ(
      RunOnDisplay(hidpi.display,
                   "gui " + SmallSimulatedSite() + " --width 1280 --height 720 --ui-scale 1 --script " + script, &out),
      0)
      << out;
  EXPECT_NE(out.find("DejaVuSans.ttf at 15 px (scale 1.00 from the --ui-scale"), std::string::npos) << out;
}

// Fine before coarse names the real cause instead of running from no pose at all.
TEST(GuiScript, FineBeforeCoarseSaysThereIsNoCoarseAlignmentYet) {
  REQUIRE_DISPLAY();
  const std::string script = WriteScript("fine_first.txt", "select-pair S1 S2\nrun fine\nquit\n");
  std::string out;
  const int rc = RunStationreg("gui " + SmallSimulatedSite() + " --width 1024 --height 700 --script " + script, &out);
  EXPECT_EQ(rc, 2) << out;
  EXPECT_NE(out.find("no coarse alignment yet for S2 -> S1"), std::string::npos) << out;
}

// The script commands' help comes from the same table the parser and the runner read.
TEST(GuiScript, ScriptHelpListsTheContractsCommands) {
  std::string out;
  ASSERT_EQ(RunStationreg("gui --script-help", &out), 0) << out;
  for (const char* c : {"open PROJECT", "select-pair TARGET SOURCE", "run coarse|fine|all", "register-all", "wait",
                        "frames N", "orbit DEGREES", "camera top|front|side|fit", "screenshot FILE.png", "save PROJECT",
                        "export FILE", "expect-status STATION STATUS", "quit", "colour-by-distance on|off"})
    EXPECT_NE(out.find(std::string("  ") + c), std::string::npos) << c << "\n" << out;
}
