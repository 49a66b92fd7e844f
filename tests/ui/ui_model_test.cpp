// The window's state without a display: script parsing, pair selection, undo/redo of registration
// steps, plane choices, match filters, recent projects, saving a project elsewhere.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "core/common/error.h"
#include "tests/test_support.h"
#include "ui/file_browser.h"
#include "ui/model.h"
#include "ui/script.h"

namespace fs = std::filesystem;
using namespace stationreg;
using namespace stationreg::ui;

namespace {

Project TwoStations() {
  Project p;
  p.name = "two";
  p.path = "/data/site/site.stationreg.json";
  for (const char* id : {"S1", "S2", "S3"}) {
    Station s;
    s.id = id;
    s.source.path = std::string(id) + ".ply";
    StationImage im;
    im.path = std::string(id) + "_cam0.jpg";
    im.camera = "cam0";
    s.images.push_back(im);
    p.stations.push_back(s);
  }
  p.stations[1].world_from_station = MakeRigid(Mat3::Identity(), Vec3(1, 2, 3));
  return p;
}

RegistrationStep Step(const std::string& t, const std::string& s, double x) {
  RegistrationStep st;
  st.target = t;
  st.source = s;
  st.result.target = t;
  st.result.source = s;
  st.result.ok = true;
  st.result.target_from_source = MakeRigid(Mat3::Identity(), Vec3(x, 0, 0));
  return st;
}

}  // namespace

TEST(UiScript, ParsesCommandsSkippingCommentsAndBlankLines) {
  const auto cmds =
      ParseScript("# demo\n\nselect-pair S1 S2  # the first pair\nrun all\nwait\nscreenshot a.png\nquit\n");
  ASSERT_EQ(cmds.size(), 5u);
  EXPECT_EQ(cmds[0].name, "select-pair");
  EXPECT_EQ(cmds[0].args, (std::vector<std::string>{"S1", "S2"}));
  EXPECT_EQ(cmds[0].line, 3);
  EXPECT_EQ(cmds[1].args[0], "all");
  EXPECT_EQ(cmds[4].name, "quit");
}

TEST(UiScript, RejectsUnknownCommandNamingTheLine) {
  try {
    ParseScript("wait\nfly-away now\n", "steps.txt");
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("steps.txt:2"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("fly-away"), std::string::npos) << e.what();
  }
}

TEST(UiScript, RejectsBadArguments) {
  EXPECT_THROW(ParseScript("run sideways\n"), InputError);
  EXPECT_THROW(ParseScript("camera under\n"), InputError);
  EXPECT_THROW(ParseScript("show-planes maybe\n"), InputError);
  EXPECT_THROW(ParseScript("colour-mode rainbow\n"), InputError);
  EXPECT_THROW(ParseScript("select-pair S1\n"), InputError);
  EXPECT_THROW(ParseScript("point-size -2\n"), InputError);
  EXPECT_THROW(ParseScript("lod-target -5\n"), InputError);
  EXPECT_THROW(ParseScript("lod-target fast\n"), InputError);
  EXPECT_EQ(ParseScript("lod-target 80\n").size(), 1u);
  EXPECT_THROW(ParseScript("reject-plane-pair a b\n"), InputError);
  EXPECT_NO_THROW(ParseScript("camera top\ncolour-mode plane\nshow-planes on\norbit 90 10\npose original\n"));
  EXPECT_THROW(ParseScript("click-mode lasso\n"), InputError);
  EXPECT_THROW(ParseScript("coarse-from guesswork\n"), InputError);
  EXPECT_NO_THROW(ParseScript("coarse-from geometry\n"));
  EXPECT_THROW(ParseScript("click 10\n"), InputError);
  EXPECT_THROW(ParseScript("click-point S1 1 two 3\n"), InputError);
  EXPECT_THROW(ParseScript("seed-plane S1 1 2\n"), InputError);
  EXPECT_THROW(ParseScript("expect-planes S1 many\n"), InputError);
  EXPECT_THROW(ParseScript("select-plane-pair first\n"), InputError);
  EXPECT_NO_THROW(
      ParseScript("click-mode select-plane\nclick 120 80.5\nclick-point S1 1 -2 0.5\n"
                  "seed-plane S2 0 0 -1.5\nselect-plane-pair 2\npair-picked-planes\n"
                  "expect-planes S1 12\nexpect-picked-planes 3 -1\nexpect-selected-plane-pair -1\n"));
}

TEST(UiScript, MissingScriptFileIsAnInputError) { EXPECT_THROW(LoadScript("/nonexistent/steps.txt"), InputError); }

TEST(UiModel, SelectPairChecksStations) {
  Model m;
  m.SetProject(TwoStations());
  EXPECT_EQ(m.target(), "S1");  // the chain in file order when no pairs are listed
  EXPECT_EQ(m.source(), "S2");
  EXPECT_THROW(m.SelectPair("S1", "S1"), InputError);
  EXPECT_THROW(m.SelectPair("S1", "S9"), InputError);
  m.SelectPair("S2", "S3");
  EXPECT_EQ(m.target(), "S2");
  EXPECT_EQ(m.source(), "S3");
}

TEST(UiModel, KeepsOriginalPosesFromTheProject) {
  Model m;
  m.SetProject(TwoStations());
  ASSERT_EQ(m.stations().size(), 3u);
  EXPECT_FALSE(m.stations()[0].had_pose);
  EXPECT_TRUE(m.stations()[1].had_pose);
  EXPECT_NEAR(m.stations()[1].original_world_from_station(1, 3), 2.0, 1e-12);
  EXPECT_EQ(m.stations()[0].status, "not loaded");
}

TEST(UiModel, UndoRedoWalksTheHistoryAndANewStepDropsTheRedoTail) {
  Model m;
  m.SetProject(TwoStations());
  EXPECT_FALSE(m.CanUndo());
  m.PushStep(Step("S1", "S2", 1));
  m.PushStep(Step("S1", "S2", 2));
  ASSERT_NE(m.LatestStep("S1", "S2"), nullptr);
  EXPECT_NEAR(m.LatestStep("S1", "S2")->result.target_from_source(0, 3), 2.0, 1e-12);
  const RegistrationStep* u = m.Undo();
  ASSERT_NE(u, nullptr);
  EXPECT_NEAR(u->result.target_from_source(0, 3), 2.0, 1e-12);  // the step whose effect is undone
  EXPECT_NEAR(m.LatestStep("S1", "S2")->result.target_from_source(0, 3), 1.0, 1e-12);
  EXPECT_TRUE(m.CanRedo());
  m.PushStep(Step("S1", "S2", 3));
  EXPECT_FALSE(m.CanRedo());
  EXPECT_EQ(m.history_size(), 2u);
  EXPECT_NE(m.Undo(), nullptr);
  EXPECT_NE(m.Undo(), nullptr);
  EXPECT_EQ(m.Undo(), nullptr);
  EXPECT_EQ(m.LatestStep("S1", "S2"), nullptr);
  const RegistrationStep* r = m.Redo();
  ASSERT_NE(r, nullptr);
  EXPECT_NEAR(r->result.target_from_source(0, 3), 1.0, 1e-12);
}

TEST(UiModel, LatestCoarseAndFineFollowTheSelectedPair) {
  Model m;
  m.SetProject(TwoStations());
  RegistrationStep coarse = Step("S1", "S2", 1);
  coarse.result.coarse = CoarseResult{};
  RegistrationStep fine = Step("S1", "S2", 2);
  fine.result.fine = FineResult{};
  RegistrationStep other = Step("S2", "S3", 5);
  other.result.fine = FineResult{};
  m.PushStep(coarse);
  m.PushStep(fine);
  m.PushStep(other);
  ASSERT_NE(m.LatestCoarse(), nullptr);
  EXPECT_NEAR(m.LatestCoarse()->target_from_source(0, 3), 1.0, 1e-12);
  ASSERT_NE(m.LatestFine(), nullptr);
  EXPECT_NEAR(m.LatestFine()->target_from_source(0, 3), 2.0, 1e-12);
  m.SelectPair("S2", "S3");
  EXPECT_EQ(m.LatestCoarse(), nullptr);
  EXPECT_NEAR(m.LatestFine()->target_from_source(0, 3), 5.0, 1e-12);
}

TEST(UiModel, PlaneChoicesRejectAndForceAreExclusive) {
  Model m;
  m.SetProject(TwoStations());
  m.RejectPlanePair(3, 4);
  m.RejectPlanePair(3, 4);
  EXPECT_EQ(m.choices().rejected.size(), 1u);
  EXPECT_TRUE(m.IsRejected(3, 4));
  m.ForcePlanePair(3, 4);
  EXPECT_FALSE(m.IsRejected(3, 4));
  EXPECT_EQ(m.choices().forced.size(), 1u);
  m.RejectPlanePair(3, 4);
  EXPECT_TRUE(m.choices().forced.empty());
  // Choices belong to a pair: another pair starts clean, and coming back finds them again.
  m.SelectPair("S2", "S3");
  EXPECT_TRUE(m.choices().rejected.empty());
  m.SelectPair("S1", "S2");
  EXPECT_TRUE(m.IsRejected(3, 4));
  m.RestorePlanePair(3, 4);
  EXPECT_FALSE(m.IsRejected(3, 4));
}

TEST(UiModel, UndoAndRedoTakeABatchAsOneStep) {
  Model m;
  m.SetProject(TwoStations());
  m.PushStep(Step("S1", "S2", 1));
  const int batch = m.NewBatch();
  RegistrationStep a = Step("S1", "S2", 2), b = Step("S2", "S3", 3);
  a.batch = b.batch = batch;
  m.PushStep(a);
  m.PushStep(b);
  ASSERT_NE(m.Undo(), nullptr);
  EXPECT_EQ(m.history_position(), 1u);
  EXPECT_EQ(m.LatestStep("S2", "S3"), nullptr);
  EXPECT_NEAR(m.LatestStep("S1", "S2")->result.target_from_source(0, 3), 1.0, 1e-12);
  const RegistrationStep* r = m.Redo();
  ASSERT_NE(r, nullptr);
  EXPECT_EQ(r->source, "S2");  // the batch's first step
  EXPECT_EQ(m.history_position(), 3u);
}

TEST(UiModel, PickingAPlaneSelectsItsPairAndPairsPicksByHand) {
  Model m;
  m.SetProject(TwoStations());
  RegistrationStep fine = Step("S1", "S2", 1);
  FineResult f;
  auto pair = [&](int t, int s, bool used) {
    PlanePair p;
    p.target_plane = t;
    p.source_plane = s;
    p.used = used;
    f.plane_pairs.push_back(p);
  };
  pair(0, 0, true);   // #0
  pair(1, 3, false);  // #1
  pair(1, 2, true);   // #2
  pair(4, 3, true);   // #3
  fine.result.fine = f;
  m.PushStep(fine);
  // A target plane in two pairs: the used one is selected.
  EXPECT_EQ(m.PickPlane(true, 1), 2);
  EXPECT_EQ(m.selected_plane_pair, 2);
  EXPECT_EQ(m.hand_target_plane, 1);
  EXPECT_EQ(m.hand_source_plane, -1);
  // Picking the source side of another pair with the target pick: the pair holding both wins.
  EXPECT_EQ(m.PickPlane(false, 3), 1);
  EXPECT_EQ(m.hand_source_plane, 3);
  // A plane in no pair: nothing selected, still picked for pairing by hand.
  EXPECT_EQ(m.PickPlane(false, 9), -1);
  EXPECT_EQ(m.selected_plane_pair, -1);
  m.PairPickedPlanes();
  ASSERT_EQ(m.choices().forced.size(), 1u);
  EXPECT_EQ(m.choices().forced[0], std::make_pair(1, 9));
  // Another pair starts without picks, and pairing then names the missing side.
  m.SelectPair("S2", "S3");
  EXPECT_EQ(m.hand_target_plane, -1);
  m.PickPlane(true, 5);
  try {
    m.PairPickedPlanes();
    FAIL() << "pairing without a source plane must throw";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("source S3"), std::string::npos) << e.what();
  }
}

TEST(UiModel, ClickModesParse) {
  EXPECT_EQ(ParseClickMode("seed-plane"), ClickMode::kSeedPlane);
  EXPECT_STREQ(ClickModeName(ClickMode::kSelectPlane), "select-plane");
  EXPECT_THROW(ParseClickMode("lasso"), InputError);
}

TEST(UiModel, FilterMatchesByInlierAndImagePair) {
  CoarseResult c;
  auto add = [&](int ti, int si, bool in) {
    ImageMatch m;
    m.target_image = ti;
    m.source_image = si;
    m.inlier = in;
    c.image_matches.push_back(m);
  };
  add(0, 0, true);
  add(0, 0, false);
  add(0, 1, true);
  add(1, 1, false);
  EXPECT_EQ(ImagePairs(c), (std::vector<std::pair<int, int>>{{0, 0}, {0, 1}, {1, 1}}));
  EXPECT_EQ(FilterMatches(c, {}), (std::vector<int>{0, 1, 2, 3}));
  EXPECT_EQ(FilterMatches(c, {true, -1}), (std::vector<int>{0, 2}));
  EXPECT_EQ(FilterMatches(c, {false, 0}), (std::vector<int>{0, 1}));
  EXPECT_EQ(FilterMatches(c, {true, 2}), (std::vector<int>{}));
  EXPECT_TRUE(FilterMatches(c, {false, 7}).empty());
}

TEST(UiModel, ColourModesAndCameraPresetsParse) {
  EXPECT_EQ(ParseColourMode("intensity"), ColourMode::kIntensity);
  EXPECT_STREQ(ColourModeName(ColourMode::kPlane), "plane");
  EXPECT_THROW(ParseColourMode("heat"), InputError);
  EXPECT_EQ(ParseCameraPreset("side"), CameraPreset::kSide);
  EXPECT_NE(StationColour(0), StationColour(1));
}

TEST(UiModel, ProjectForSavingRebasesRelativePathsWhenTheFolderChanges) {
  const Project p = TwoStations();
  const Project same = ProjectForSaving(p, "/data/site/copy.stationreg.json");
  EXPECT_EQ(same.stations[0].source.path, "S1.ply");
  const Project moved = ProjectForSaving(p, "/elsewhere/site.stationreg.json");
  EXPECT_EQ(moved.path, "/elsewhere/site.stationreg.json");
  EXPECT_EQ(moved.stations[0].source.path, "/data/site/S1.ply");
  EXPECT_EQ(moved.stations[2].images[0].path, "/data/site/S3_cam0.jpg");
  EXPECT_TRUE(moved.stations[1].world_from_station.has_value());
  EXPECT_FALSE(moved.stations[0].loaded);
}

TEST(UiRecentProjects, PersistsNewestFirstWithinTheLimit) {
  const std::string dir = test::ScratchDir("ui_recent");
  const std::string file = dir + "/cfg/stationreg/recent.json";
  {
    RecentProjects r(file, 3);
    r.Load();
    EXPECT_TRUE(r.paths().empty());
    r.Add("/a.json");
    r.Add("/b.json");
    r.Add("/c.json");
    r.Add("/a.json");
    r.Add("/d.json");
    r.Save();
    EXPECT_EQ(r.paths(), (std::vector<std::string>{"/d.json", "/a.json", "/c.json"}));
  }
  RecentProjects again(file, 3);
  again.Load();
  EXPECT_EQ(again.paths(), (std::vector<std::string>{"/d.json", "/a.json", "/c.json"}));
  std::ofstream(file) << "{ not json";
  again.Load();
  EXPECT_TRUE(again.paths().empty());
}

TEST(UiFileBrowser, ListsFoldersFirstThenMatchingFiles) {
  const std::string dir = test::ScratchDir("ui_browser");
  fs::create_directories(dir + "/zdir");
  fs::create_directories(dir + "/.hidden");
  std::ofstream(dir + "/b.PLY") << "x";
  std::ofstream(dir + "/a.ply") << "x";
  std::ofstream(dir + "/notes.txt") << "x";
  const auto e = ListFolder(dir, {".ply"});
  ASSERT_EQ(e.size(), 3u);
  EXPECT_TRUE(e[0].is_dir);
  EXPECT_EQ(e[0].name, "zdir");
  EXPECT_EQ(e[1].name, "a.ply");
  EXPECT_EQ(e[2].name, "b.PLY");
  EXPECT_EQ(ListFolder(dir, {}).size(), 4u);
  EXPECT_TRUE(ListFolder(dir + "/missing", {}).empty());
}
