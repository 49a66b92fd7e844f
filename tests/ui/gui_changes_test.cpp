// The window's side of a changing site and of a refused pair, end to end under an X display: the site's
// changes drawn as their own layer, listed and framed; the pair's explanation as `register --explain` prints
// it; the alignment by hand from point pairs picked in the 3D view, or from the source placed by hand in the top
// view, giving what `stationreg align` gives with the same points or transform.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <optional>
#include <sstream>

#include "core/io/project_io.h"
#include "core/pipeline/pipeline.h"
#include "core/registration/planes.h"
#include "tests/test_support.h"
#include "tests/ui/gui_support.h"

namespace fs = std::filesystem;
using stationreg::test::LargestUpPlane;
using stationreg::test::RunStationreg;
using stationreg::test::ScratchDir;
using stationreg::test::SmallSimulatedSite;
using stationreg::test::WriteScript;

namespace {

std::vector<std::string> Lines(const std::string& text, const std::string& prefix) {
  std::vector<std::string> out;
  std::istringstream in(text);
  for (std::string l; std::getline(in, l);)
    if (l.rfind(prefix, 0) == 0) out.push_back(l);
  return out;
}

// `stationreg align` on the pair with `how` (`--points FILE` or `--transform "16 numbers"`) beside the window's
// result of the same alignment (dir/gui.json): both ok, both from the operator's coarse estimate, the same
// transform to 1e-9. Returns the command line's pair.
nlohmann::json ExpectWindowEqualsAlign(const std::string& project, const std::string& target, const std::string& source,
                                       const std::string& how, const std::string& dir) {
  std::string cli;
  EXPECT_EQ(
      RunStationreg(
          "align " + project + " " + target + " " + source + " " + how + " --json " + dir + "/cli.json --quiet", &cli),
      0)
      << cli;
  std::ifstream gf(dir + "/gui.json"), cf(dir + "/cli.json");
  const nlohmann::json gui = nlohmann::json::parse(gf), cli_json = nlohmann::json::parse(cf);
  const nlohmann::json& gp = gui.at("pairs")[0];
  const nlohmann::json& cp = cli_json.at("pairs")[0];
  EXPECT_EQ(gp.at("status"), "ok");
  EXPECT_EQ(cp.at("status"), "ok");
  EXPECT_EQ(gp.at("coarse_method"), "manual");
  EXPECT_EQ(cp.at("coarse_method"), "manual");
  for (int k = 0; k < 16; ++k)
    EXPECT_NEAR(gp.at("target_from_source")[k].get<double>(), cp.at("target_from_source")[k].get<double>(), 1e-9)
        << "element " << k;
  return cp;
}

// The value of `key=` in a `key=value key=value` line.
std::string Field(const std::string& line, const std::string& key) {
  const size_t at = line.find(" " + key + "=");
  if (at == std::string::npos) return "";
  const size_t from = at + key.size() + 2;
  return line.substr(from, line.find(' ', from) - from);
}

Eigen::Vector3d Triple(const std::string& s) {
  Eigen::Vector3d v = Eigen::Vector3d::Constant(NAN);
  char c1 = 0, c2 = 0;
  std::istringstream in(s);
  in >> v.x() >> c1 >> v.y() >> c2 >> v.z();
  return v;
}

std::string Xyz(const Eigen::Vector3d& p) {
  std::ostringstream os;
  os.precision(9);
  os << p.x() << " " << p.y() << " " << p.z();
  return os.str();
}

// Pixels of the 3D view (right of the 430-pixel panel, the top 60 %) within 40 of the colour (B, G, R).
int PixelsNear(const std::string& png, const cv::Vec3b& bgr) {
  const cv::Mat img = cv::imread(png, cv::IMREAD_COLOR);
  if (img.empty()) return -1;
  const cv::Rect view =
      cv::Rect(440, 30, img.cols - 450, int(img.rows * 0.6) - 40) & cv::Rect(0, 0, img.cols, img.rows);
  int n = 0;
  for (int y = view.y; y < view.y + view.height; ++y)
    for (int x = view.x; x < view.x + view.width; ++x) {
      const cv::Vec3b p = img.at<cv::Vec3b>(y, x);
      if (std::abs(p[0] - bgr[0]) < 40 && std::abs(p[1] - bgr[1]) < 40 && std::abs(p[2] - bgr[2]) < 40) ++n;
    }
  return n;
}

// A point of `cloud` on the up-facing `plane`, about `distance` from `origin` horizontally in the direction
// `angle_deg`, with no point of the cloud above it (the top view shows it unoccluded).
bool OpenGroundPoint(const stationreg::Cloud& cloud, const stationreg::Plane& plane, const Eigen::Vector3d& origin,
                     double distance, double angle_deg, Eigen::Vector3d* out) {
  const Eigen::Vector2d want =
      origin.head<2>() + distance * Eigen::Vector2d(std::cos(angle_deg * M_PI / 180), std::sin(angle_deg * M_PI / 180));
  std::vector<std::pair<double, uint32_t>> near;
  for (uint32_t i : plane.inliers) {
    const double d = (cloud.positions[i].head<2>().cast<double>() - want).norm();
    if (d < 1.0) near.push_back({d, i});
  }
  std::sort(near.begin(), near.end());
  for (size_t k = 0; k < near.size() && k < 200; ++k) {
    const Eigen::Vector3d p = cloud.positions[near[k].second].cast<double>();
    if (!stationreg::test::OpenToTheSky(cloud, p)) continue;
    *out = p;
    return true;
  }
  return false;
}

}  // namespace

TEST(GuiChanges, TheSitesChangesAreALayerListedFramedAndReportedAsRegisterFindsThem) {
  REQUIRE_DISPLAY();
  const std::string project = SmallSimulatedSite();
  const std::string dir = ScratchDir("gui_changes_layer");
  // What the command line finds for the pair.
  std::string cli;
  ASSERT_EQ(RunStationreg("register " + project + " --json " + dir + "/cli.json --explain --quiet", &cli), 0) << cli;
  std::ifstream cf(dir + "/cli.json");
  const nlohmann::json cli_result = nlohmann::json::parse(cf);
  ASSERT_EQ(cli_result.at("pairs").size(), 1u);
  const nlohmann::json& cli_pair = cli_result.at("pairs")[0];
  ASSERT_TRUE(cli_pair.contains("changes")) << cli_pair.dump();
  const nlohmann::json& cli_changes = cli_pair.at("changes");
  ASSERT_GE(cli_changes.size(), 1u) << "the simulated site changes between its stations: " << cli;
  const std::string t = cli_pair.at("target"), s = cli_pair.at("source");

  const std::string script = WriteScript("changes.txt", "select-pair " + t + " " + s +
                                                            "\nrun all\n"
                                                            "expect-link " +
                                                            t + " " + s +
                                                            " ok\n"
                                                            "print-changes\n"
                                                            "print-explain\n"
                                                            "colour-mode station\n"
                                                            "change-colour 255 0 255\n"
                                                            "camera top\n"
                                                            "show-changes off\n"
                                                            "screenshot " +
                                                            dir +
                                                            "/off.png\n"
                                                            "show-changes on\n"
                                                            "screenshot " +
                                                            dir +
                                                            "/on.png\n"
                                                            "frame-change 1\n"
                                                            "screenshot " +
                                                            dir +
                                                            "/framed.png\n"
                                                            "export " +
                                                            dir +
                                                            "/gui.json\n"
                                                            "export " +
                                                            dir +
                                                            "/report.html\n"
                                                            "quit\n");
  std::string out;
  ASSERT_EQ(RunStationreg("gui " + project + " --width 1280 --height 800 --script " + script, &out), 0) << out;

  // The list is the result's changes, in its order, with their points in the cloud drawn.
  const auto head = Lines(out, "changes ");
  ASSERT_EQ(head.size(), 1u) << out;
  const auto rows = Lines(out, "change ");
  ASSERT_EQ(rows.size(), cli_changes.size()) << out;
  size_t cloud_points = 0;
  for (size_t k = 0; k < rows.size(); ++k) {
    const nlohmann::json& c = cli_changes[k];
    EXPECT_EQ(Field(rows[k], "station"), c.at("station").get<std::string>()) << rows[k];
    EXPECT_EQ(std::stoi(Field(rows[k], "points")), c.at("points").get<int>()) << rows[k];
    const Eigen::Vector3d centre = Triple(Field(rows[k], "centre"));
    EXPECT_LT((centre - Eigen::Vector3d(c.at("centroid")[0], c.at("centroid")[1], c.at("centroid")[2])).norm(), 1e-3)
        << rows[k];
    const size_t n = std::stoul(Field(rows[k], "cloud_points"));
    EXPECT_GE(n, size_t(c.at("points").get<int>())) << "a change's box holds at least its own test points: " << rows[k];
    cloud_points += n;
  }
  EXPECT_EQ(std::stoul(Field(head[0], "drawn_points")), cloud_points) << head[0];

  // Framing a change centres the view on it.
  const auto centred = Lines(out, "log: 3D view centred on (");
  ASSERT_EQ(centred.size(), 1u) << out;
  const Eigen::Vector3d focal = Triple(centred[0].substr(std::string("log: 3D view centred on (").size()));
  EXPECT_LT((focal - Triple(Field(rows[0], "box_world"))).norm(), 1e-3) << centred[0] << " / " << rows[0];

  // The layer is drawn in its colour when on, not when off.
  const int on = PixelsNear(dir + "/on.png", cv::Vec3b(255, 0, 255));
  const int off = PixelsNear(dir + "/off.png", cv::Vec3b(255, 0, 255));
  const int framed = PixelsNear(dir + "/framed.png", cv::Vec3b(255, 0, 255));
  EXPECT_GT(on, off + 20) << "changes layer on: " << on << " magenta pixels, off: " << off;
  EXPECT_GT(framed, on) << "framed, the change fills more of the view: " << framed << " against " << on;

  // The window's export and report carry the same changes.
  std::ifstream gf(dir + "/gui.json");
  const nlohmann::json gui_result = nlohmann::json::parse(gf);
  EXPECT_EQ(gui_result.at("pairs")[0].at("changes"), cli_changes);
  std::ifstream hf(dir + "/report.html");
  std::stringstream html;
  html << hf.rdbuf();
  EXPECT_NE(html.str().find("Free space and changes of the site"), std::string::npos);
  for (size_t k = 0; k < cli_changes.size(); ++k)
    EXPECT_NE(html.str().find("<tr><td>" + std::to_string(k + 1) + "</td><td>" +
                              cli_changes[k].at("station").get<std::string>() + "</td>"),
              std::string::npos)
        << "change " << k + 1 << " is listed in the report";

  // The explanation is register --explain's, line for line.
  std::vector<std::string> want;
  bool in = false;
  std::istringstream cin_(cli);
  for (std::string l; std::getline(cin_, l);) {
    if (l.rfind(t + " <- " + s + ":", 0) == 0) in = true;
    else if (in && l.rfind("  ", 0) != 0) break;
    if (in) want.push_back(l);
  }
  ASSERT_GE(want.size(), 3u) << cli;
  const auto got = Lines(out, "explain: ");
  ASSERT_EQ(got.size(), want.size()) << out;
  for (size_t k = 0; k < want.size(); ++k) EXPECT_EQ(got[k].substr(9), want[k]);
}

TEST(GuiChanges, AlignmentByHandFromPointsPickedInTheViewEqualsStationregAlign) {
  REQUIRE_DISPLAY();
  const std::string project = SmallSimulatedSite();
  // Corresponding ground points of the two stations, from the simulation's ground truth: open to the sky
  // (the top view shows them), about 4 m from the first scanner in four directions.
  const auto prepared = stationreg::test::PreparedPairSession(project);
  stationreg::Session& session = *prepared;
  const auto& s1 = session.project().stations[0];
  const auto& s2 = session.project().stations[1];
  ASSERT_TRUE(s1.ground_truth_world_from_station && s2.ground_truth_world_from_station);
  const stationreg::Mat4 s2_from_s1 =
      stationreg::InverseRigid(*s2.ground_truth_world_from_station) * *s1.ground_truth_world_from_station;
  const stationreg::Plane* g1 = LargestUpPlane(session.Data(0).planes);
  const stationreg::Plane* g2 = LargestUpPlane(session.Data(1).planes);
  ASSERT_TRUE(g1 && g2);
  std::string picks;
  int pairs = 0;
  for (double angle : {0.0, 90.0, 180.0, 270.0, 45.0, 135.0}) {
    if (pairs == 4) break;
    Eigen::Vector3d p1, p2;
    if (!OpenGroundPoint(s1.cloud, *g1, session.Data(0).origin, 4.0, angle, &p1)) continue;
    const Eigen::Vector3d want = s2_from_s1.topLeftCorner<3, 3>() * p1 + s2_from_s1.topRightCorner<3, 1>();
    const Eigen::Vector3d o2 = session.Data(1).origin;
    if (!OpenGroundPoint(s2.cloud, *g2, want, 0.0, 0.0, &p2) || (p2 - want).norm() > 0.05 ||
        (p2 - o2).head<2>().norm() < 1.0)
      continue;
    picks += "visible " + s1.id + " on\nvisible " + s2.id + " off\nclick-point " + s1.id + " " + Xyz(p1) +
             "\nvisible " + s2.id + " on\nvisible " + s1.id + " off\nclick-point " + s2.id + " " + Xyz(p2) + "\n";
    ++pairs;
  }
  ASSERT_GE(pairs, 3) << "found " << pairs << " open ground points both stations see";
  const std::string dir = ScratchDir("gui_hand");
  const std::string points = dir + "/points.csv";
  const std::string script = WriteScript("hand.txt", "select-pair " + s1.id + " " + s2.id +
                                                         "\n"
                                                         "camera top\n"
                                                         "click-mode pick-points\n" +
                                                         picks + "visible " + s1.id +
                                                         " on\n"
                                                         "expect-hand-pairs " +
                                                         std::to_string(pairs) +
                                                         "\n"
                                                         "align-by-hand\n"
                                                         "wait\n"
                                                         "expect-link " +
                                                         s1.id + " " + s2.id +
                                                         " ok\n"
                                                         "print-hand-pairs\n"
                                                         "save-hand-points " +
                                                         points +
                                                         "\n"
                                                         "export " +
                                                         dir +
                                                         "/gui.json\n"
                                                         "quit\n");
  std::string out;
  ASSERT_EQ(RunStationreg("gui " + project + " --width 1280 --height 800 --script " + script, &out), 0) << out;
  const auto rows = Lines(out, "hand-pair ");
  ASSERT_EQ(rows.size(), size_t(pairs)) << out;

  // The command line from the window's points: the same result.
  const nlohmann::json cp = ExpectWindowEqualsAlign(project, s1.id, s2.id, "--points " + points, dir);
  stationreg::Mat4 T;
  for (int k = 0; k < 16; ++k) T(k / 4, k % 4) = cp.at("target_from_source")[k].get<double>();
  // The residuals the window shows are those of the result, pair by pair (the saved points in full precision).
  std::vector<std::pair<Eigen::Vector3d, Eigen::Vector3d>> saved;
  std::ifstream pf(points);
  for (std::string l; std::getline(pf, l);) {
    if (l.empty() || l[0] == '#' || l[0] == 't') continue;
    for (char& ch : l)
      if (ch == ',') ch = ' ';
    std::istringstream ls(l);
    Eigen::Vector3d t, q;
    ls >> t.x() >> t.y() >> t.z() >> q.x() >> q.y() >> q.z();
    saved.push_back({t, q});
  }
  ASSERT_EQ(saved.size(), rows.size());
  for (size_t k = 0; k < rows.size(); ++k) {
    const auto& [t, q] = saved[k];
    EXPECT_LT((t - Triple(Field(rows[k], "target"))).norm(), 1e-4) << rows[k];
    const double mm = 1000 * (T.topLeftCorner<3, 3>() * q + T.topRightCorner<3, 1>() - t).norm();
    EXPECT_NEAR(std::stod(Field(rows[k], "result_mm")), mm, 0.01) << rows[k];
    EXPECT_LT(mm, 250.0) << "a pick lies within a hand's reach of its counterpart: " << rows[k];
  }
  // And the result is the site's true pose between the stations.
  ASSERT_TRUE(cp.contains("evaluation")) << cp.dump();
  EXPECT_LT(cp.at("evaluation").at("rotation_error_deg").get<double>(), 0.05);
  EXPECT_LT(cp.at("evaluation").at("translation_error_m").get<double>(), 0.01);
}

TEST(GuiChanges, AlignmentByHandWithTwoPairsSaysItNeedsThree) {
  REQUIRE_DISPLAY();
  const std::string script = WriteScript("hand2.txt",
                                         "select-pair S1 S2\n"
                                         "hand-point target 1 0 0\nhand-point source 1 0 0\n"
                                         "hand-point target 0 2 0\nhand-point source 0 2 0\n"
                                         "expect-hand-pairs 2\n"
                                         "align-by-hand\n"
                                         "quit\n");
  std::string out;
  EXPECT_EQ(RunStationreg("gui " + SmallSimulatedSite() + " --width 1024 --height 700 --script " + script, &out), 2)
      << out;
  EXPECT_NE(out.find("at least three point pairs (2 picked"), std::string::npos) << out;
}

namespace {

// The 16 numbers after `key` in the run's output (commas or spaces between them).
std::optional<stationreg::Mat4> MatrixAfter(const std::string& out, const std::string& key) {
  const size_t at = out.rfind(key);
  if (at == std::string::npos) return std::nullopt;
  std::string rest = out.substr(at + key.size(), out.find('\n', at) - at - key.size());
  for (char& c : rest)
    if (c == ',') c = ' ';
  std::istringstream in(rest);
  stationreg::Mat4 m;
  for (int k = 0; k < 16; ++k)
    if (!(in >> m(k / 4, k % 4))) return std::nullopt;
  return m;
}

}  // namespace

// The other way out for a refused pair (Cyclone's visual alignment): the source dragged and turned in the top
// view, placed by numbers near its true place, then the fine stage from there. The result equals `stationreg
// align --transform` with the transform the window logs, and the site's true pose.
TEST(GuiChanges, TheSourcePlacedByHandInTheTopViewAlignsAsStationregAlignTransform) {
  REQUIRE_DISPLAY();
  using stationreg::Mat4;
  using stationreg::Vec3;
  const std::string project = SmallSimulatedSite();
  const stationreg::Project p = stationreg::LoadProject(project);
  ASSERT_GE(p.stations.size(), 2u);
  const auto& s1 = p.stations[0];
  const auto& s2 = p.stations[1];
  ASSERT_TRUE(s1.ground_truth_world_from_station && s2.ground_truth_world_from_station);
  const Mat4 truth =
      stationreg::InverseRigid(*s1.ground_truth_world_from_station) * *s2.ground_truth_world_from_station;
  const Mat4 w1 = s1.world_from_station.value_or(Mat4::Identity());
  const Mat4 w2 = s2.world_from_station.value_or(Mat4::Identity());
  // Where the source belongs in the window's world: mostly a turn about the vertical (the simulated scanners stand
  // within a few degrees of level, which the top view cannot show and the fine stage takes back) and a shift.
  const Mat4 want = w1 * truth;
  const Eigen::Matrix3d turn = want.topLeftCorner<3, 3>() * w2.topLeftCorner<3, 3>().transpose();
  ASSERT_GT(turn(2, 2), std::cos(5 * M_PI / 180)) << "the stations' tilts differ by more than a top view can leave";
  const double yaw = std::atan2(turn(1, 0), turn(0, 0)) * 180 / M_PI;
  const Vec3 shift = want.topRightCorner<3, 1>() - w2.topRightCorner<3, 1>();
  // The operator's placement: 2 deg and 15 cm off.
  const double placed_yaw = yaw + 2.0;
  const Vec3 placed = shift + Vec3(0.12, -0.09, 0.0);
  std::ostringstream move;
  move.precision(12);
  move << "move-source " << placed.x() << " " << placed.y() << " " << placed.z() << " " << placed_yaw << "\n";

  const std::string dir = ScratchDir("gui_moved");
  const std::string script = WriteScript("moved.txt", "select-pair " + s1.id + " " + s2.id +
                                                          "\ncamera top\nclick-mode move-source\n"
                                                          "drag-source 640 400 760 340\nprint-moved\n"
                                                          "drag-source 1100 150 1100 650 turn\nprint-moved\n"
                                                          "reset-moved\nprint-moved\n" +
                                                          move.str() + "align-moved\nwait\nexpect-link " + s1.id + " " +
                                                          s2.id + " ok\nexport " + dir + "/gui.json\nquit\n");
  std::string out;
  ASSERT_EQ(RunStationreg("gui " + project + " --width 1280 --height 800 --script " + script, &out), 0) << out;

  // The drags: a move over the ground keeps the heading and the height; a turn keeps the set-up point.
  std::vector<Mat4> drawn;
  std::istringstream lines(out);
  for (std::string l; std::getline(lines, l);)
    if (l.rfind("moved-source", 0) == 0) {
      if (l == "moved-source none") drawn.push_back(Mat4::Zero());
      else drawn.push_back(*MatrixAfter(l, "target_from_source="));
    }
  ASSERT_EQ(drawn.size(), 3u) << out;
  const Mat4 t0 = stationreg::InverseRigid(w1) * w2, dragged = drawn[0], turned = drawn[1];
  EXPECT_LT((dragged.topLeftCorner<3, 3>() - t0.topLeftCorner<3, 3>()).cwiseAbs().maxCoeff(), 1e-9);
  const Vec3 moved_by = w1.topLeftCorner<3, 3>() * (dragged.topRightCorner<3, 1>() - t0.topRightCorner<3, 1>());
  EXPECT_GT(moved_by.head<2>().norm(), 0.1) << "the drag moved the source over the ground";
  EXPECT_NEAR(moved_by.z(), 0.0, 1e-9);
  EXPECT_LT((turned.topRightCorner<3, 1>() - dragged.topRightCorner<3, 1>()).norm(), 1e-9);
  const Eigen::Matrix3d swept = turned.topLeftCorner<3, 3>() * dragged.topLeftCorner<3, 3>().transpose();
  EXPECT_GT(std::abs(std::atan2(swept(1, 0), swept(0, 0))), 0.1) << "the shift drag turned the source";
  EXPECT_TRUE(drawn[2].isZero()) << "reset-moved draws it at its pose again";

  // The command line from the transform the window logged: the same result, at the site's true pose.
  const std::optional<Mat4> logged = MatrixAfter(out, "placed by hand: target_from_source ");
  ASSERT_TRUE(logged) << out;
  std::ostringstream numbers;
  numbers.precision(17);
  for (int k = 0; k < 16; ++k) numbers << (k ? " " : "") << (*logged)(k / 4, k % 4);
  const nlohmann::json cp =
      ExpectWindowEqualsAlign(project, s1.id, s2.id, "--transform \"" + numbers.str() + "\"", dir);
  ASSERT_TRUE(cp.contains("evaluation")) << cp.dump();
  EXPECT_LT(cp.at("evaluation").at("rotation_error_deg").get<double>(), 0.05);
  EXPECT_LT(cp.at("evaluation").at("translation_error_m").get<double>(), 0.01);
}

std::string Xy(const Eigen::Vector2d& p) { return std::to_string(p.x()) + " " + std::to_string(p.y()); }

// Picking on the photos, linked both ways: a click on a photo takes the point that photo sees at the pixel (the
// colour mapping's map), and a point picked in 3D shows at its pixel on the photos that see it.
TEST(GuiChanges, PointsPickedOnThePhotosAndIn3DShowOnBoth) {
  REQUIRE_DISPLAY();
  const std::string project = SmallSimulatedSite();
  stationreg::Session session(stationreg::LoadProject(project));
  const stationreg::PipelineOptions options;
  session.PrepareStationFor(0, options, false, false);
  session.PrepareStationFor(1, options, false, false);
  const auto& s1 = session.project().stations[0];
  const auto& s2 = session.project().stations[1];
  ASSERT_FALSE(session.Data(0).maps.image_maps.empty());
  // A point of the target that its photo 0 sees near pixel (200, 300), picked in 3D by its coordinates.
  const int32_t seen = session.Data(0).maps.image_maps[0].PointAt(200, 300, 3);
  ASSERT_GE(seen, 0);
  const Eigen::Vector3d p = s1.cloud.positions[size_t(seen)].cast<double>();
  // Pixels the photos see something at, for the clicks: the first from the image's centre downwards.
  auto seen_pixel = [&](int station) {
    const auto& map = session.Data(station).maps.image_maps.at(0);
    for (int v = map.height() / 2; v < map.height(); v += 10)
      if (map.PointAt(map.width() / 2, v, 1) >= 0) return Eigen::Vector2d(map.width() / 2, v);
    return Eigen::Vector2d(-1, -1);
  };
  const Eigen::Vector2d ct = seen_pixel(0), cs = seen_pixel(1);
  ASSERT_TRUE(ct.x() >= 0 && cs.x() >= 0);
  const std::string script = WriteScript("photo_pick.txt", "select-pair " + s1.id + " " + s2.id +
                                                               "\nclick-mode pick-points\n"
                                                               "photo-point target 0 " +
                                                               Xy(ct) + "\nphoto-point source 0 " + Xy(cs) +
                                                               "\nprint-hand-pairs\n"
                                                               "hand-point target " +
                                                               Xyz(p) + "\nprint-photo-marks\nquit\n");
  std::string out;
  ASSERT_EQ(RunStationreg("gui " + project + " --width 1280 --height 800 --script " + script, &out), 0) << out;
  ASSERT_EQ(Lines(out, "hand-pair ").size(), 1u) << out;
  std::map<std::string, Eigen::Vector2d> marks;  // photo 0's pixel of each point
  for (const std::string& l : Lines(out, "photo-mark ")) {
    std::istringstream in(l);
    std::string word, name;
    in >> word >> name;
    if (Field(l, "photo") != "0") continue;
    marks[name] = Eigen::Vector2d(std::stod(Field(l, "u")), std::stod(Field(l, "v")));
  }
  // The photos' picks show where they were clicked (within the map's lookup radius), the 3D pick at its pixel.
  ASSERT_TRUE(marks.count("T1") && marks.count("S1") && marks.count("T?")) << out;
  EXPECT_LT((marks["T1"] - ct).norm(), options.texture.lookup_radius_px + 1) << out;
  EXPECT_LT((marks["S1"] - cs).norm(), options.texture.lookup_radius_px + 1) << out;
  EXPECT_LT((marks["T?"] - Eigen::Vector2d(200, 300)).norm(), options.texture.lookup_radius_px + 1) << out;
  // A pixel that sees nothing of the station picks nothing and says so.
  const std::string sky = WriteScript("photo_sky.txt", "select-pair " + s1.id + " " + s2.id +
                                                           "\nphoto-point target 0 320 1\nexpect-hand-pairs 0\nquit\n");
  EXPECT_EQ(RunStationreg("gui " + project + " --width 1280 --height 800 --script " + sky, &out), 0) << out;
}
