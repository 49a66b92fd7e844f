// End-to-end tests of the window under an X display (Xvfb on CI: `xvfb-run -a ctest`): a simulated
// site is opened, registered through a command script, and the whole window is compared with a
// baseline image. A missing baseline is written to tests/baselines and the test fails, so a new
// baseline is a deliberate act (look at it, then commit it).
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <opencv2/imgproc.hpp>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/io/project_io.h"
#include "tests/test_support.h"

namespace fs = std::filesystem;
using stationreg::test::RunStationreg;
using stationreg::test::ScratchDir;

namespace {

const std::string kBaselines = std::string(STATIONREG_TEST_DATA) + "/../baselines";

#define REQUIRE_DISPLAY()                                                                      \
  if (!std::getenv("DISPLAY") || !*std::getenv("DISPLAY"))                                      \
  GTEST_SKIP() << "no X display (DISPLAY unset): run the ui tests under xvfb-run -a ctest"

// A small simulated site, made once per test process.
const std::string& SmallSite() {
  static std::string project;
  if (project.empty()) {
    const std::string dir = ScratchDir("gui_site");
    std::string out;
    const int rc = RunStationreg("simulate --out " + dir + " --stations 2 --seed 3 --points-per-station 150000 "
                                 "--photos 3 --width 640 --height 480 --quiet", &out);
    if (rc != 0) ADD_FAILURE() << "simulate failed: " << out;
    project = dir + "/site.stationreg.json";
  }
  return project;
}

std::string WriteScript(const std::string& name, const std::string& text) {
  const std::string path = ScratchDir("gui_scripts") + "/" + name;
  std::ofstream(path) << text;
  return path;
}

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
    FAIL() << "screenshot differs from " << baseline << ": RMS " << rms << " > " << tolerance
           << " (sizes " << got.cols << "x" << got.rows << " vs " << want.cols << "x" << want.rows << "); this run's image: "
           << keep;
  }
}

// Mean colour of a rectangle, to check that a region shows something (not the empty background).
cv::Scalar MeanOf(const cv::Mat& img, cv::Rect r) { return cv::mean(img(r & cv::Rect(0, 0, img.cols, img.rows))); }

}  // namespace

TEST(GuiScript, RegistersTheSiteAndMatchesTheBaselineScreenshot) {
  REQUIRE_DISPLAY();
  const std::string project = SmallSite();
  const std::string dir = ScratchDir("gui_run");
  const std::string shot = dir + "/registered.png";
  const std::string script = WriteScript("register.txt",
                                         "# register the pair, show everything, take a picture\n"
                                         "select-pair S1 S2\n"
                                         "run all\n"
                                         "wait\n"
                                         "expect-status S2 fine\n"
                                         "show-matches on\n"
                                         "show-planes on\n"
                                         "camera fit\n"
                                         "screenshot " + shot + "\n"
                                         "export " + dir + "/result.json\n"
                                         "export " + dir + "/matches.csv\n"
                                         "save " + dir + "/saved.stationreg.json\n"
                                         "undo\n"
                                         "expect-status S2 not registered\n"
                                         "redo\n"
                                         "expect-status S2 fine\n"
                                         "quit\n");
  std::string out;
  const int rc = RunStationreg("gui " + project + " --width 1280 --height 800 --script " + script, &out);
  ASSERT_EQ(rc, 0) << out;
  EXPECT_NE(out.find("frames:"), std::string::npos) << "frame times are reported: " << out;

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
  const int rc = RunStationreg("gui " + SmallSite() + " --width 1024 --height 700 --script " + script, &out);
  EXPECT_EQ(rc, 3) << out;
  EXPECT_NE(out.find("is 'not registered'"), std::string::npos) << out;
}
