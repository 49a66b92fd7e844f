// The window's derived state without a display: the links and the poses composed from them (stale
// stations, out-of-order registration), the links table, the export's result and left-out list, label
// placement, the pair card, and the script command table.
#include <gtest/gtest.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <set>
#include <sstream>
#include <thread>

#include "core/common/error.h"
#include "core/io/octree.h"
#include "core/pipeline/options_table.h"
#include "tests/test_support.h"
#include "ui/commands.h"
#include "ui/controller.h"
#include "ui/links.h"
#include "ui/model.h"
#include "ui/options_editor.h"
#include "ui/script.h"
#include "ui/view_state.h"

using namespace stationreg;
using namespace stationreg::ui;

namespace {

// Three stations chained S1-S2-S3 (no pairs listed: each to the one before it).
Project Chain() {
  Project p;
  p.name = "chain";
  p.path = "/data/site/site.stationreg.json";
  for (const char* id : {"S1", "S2", "S3"}) {
    Station s;
    s.id = id;
    p.stations.push_back(s);
  }
  return p;
}

Mat4 Shift(double x, double y = 0) { return MakeRigid(Mat3::Identity(), Vec3(x, y, 0)); }

RegistrationStep Step(const std::string& t, const std::string& s, bool ok, const Mat4& T, bool fine = true) {
  RegistrationStep st;
  st.target = t;
  st.source = s;
  st.result.target = t;
  st.result.source = s;
  st.result.ok = ok;
  st.result.reason = ok ? "" : "too few matches";
  st.result.target_from_source = T;
  st.result.coarse_method = CoarseMethod::kPhotos;
  if (fine) {
    FineResult f;
    f.success = ok;
    f.rmse_m = 0.004;
    f.axis_strength = {0.9, 0.19, 0.8};
    f.rotation_strength = {1, 1, 1};
    st.result.fine = f;
    FineDecision d;
    d.success = ok;
    d.target_from_source = T;
    st.result.fine_decision = d;
  }
  st.result.overlap = 0.4;
  return st;
}

Derivation Derive(const Model& m, const Project& p) {
  return DerivePoses(p, Links(m, p), PipelineOptions{}, std::vector<std::optional<Mat4>>(p.stations.size()));
}

double X(const std::optional<Mat4>& m) { return m ? (*m)(0, 3) : -999; }

}  // namespace

TEST(UiLinks, TheProjectsPairsComeFirstThenPairsOnlyTheOperatorRan) {
  const Project p = Chain();
  Model m;
  m.SetProject(p);
  m.PushStep(Step("S1", "S3", true, Shift(5)));
  const auto links = Links(m, p);
  ASSERT_EQ(links.size(), 3u);
  EXPECT_EQ(links[0].source, "S2");
  EXPECT_TRUE(links[0].in_project);
  EXPECT_EQ(links[0].latest, nullptr);
  EXPECT_EQ(links[2].target, "S1");
  EXPECT_EQ(links[2].source, "S3");
  EXPECT_FALSE(links[2].in_project);
  ASSERT_NE(links[2].latest, nullptr);
}

TEST(UiLinks, OutOfOrderChainIsStaleUntilTheMissingLinkThenEveryStationMoves) {
  const Project p = Chain();
  Model m;
  m.SetProject(p);
  // S3 to S2 first: S2 is not joined to the reference yet, so S3 cannot be "fine".
  m.PushStep(Step("S2", "S3", true, Shift(2)));
  Derivation d = Derive(m, p);
  EXPECT_EQ(d.stations[0].status, "reference");
  EXPECT_EQ(d.stations[1].status, "not registered");
  EXPECT_EQ(d.stations[2].status, "stale");
  EXPECT_NE(d.stations[2].reason.find("S2"), std::string::npos) << d.stations[2].reason;
  EXPECT_NEAR(X(d.stations[2].world_from_station), 2.0, 1e-9);  // drawn relative to S2 where it stands
  // Then S2 to S1: both move, S3 with S2.
  m.PushStep(Step("S1", "S2", true, Shift(1)));
  d = Derive(m, p);
  EXPECT_EQ(d.stations[1].status, "fine");
  EXPECT_EQ(d.stations[2].status, "fine");
  EXPECT_NEAR(X(d.stations[1].world_from_station), 1.0, 1e-9);
  EXPECT_NEAR(X(d.stations[2].world_from_station), 3.0, 1e-9);
  // S2-S1 re-run and moved: S3 follows.
  m.PushStep(Step("S1", "S2", true, Shift(1.5)));
  d = Derive(m, p);
  EXPECT_NEAR(X(d.stations[2].world_from_station), 3.5, 1e-9);
}

TEST(UiLinks, ALinkWhoseLastRunFailedLeavesItsDependantsStaleAtTheEarlierPose) {
  const Project p = Chain();
  Model m;
  m.SetProject(p);
  m.PushStep(Step("S1", "S2", true, Shift(1)));
  m.PushStep(Step("S2", "S3", true, Shift(2)));
  m.PushStep(Step("S1", "S2", false, Shift(0)));
  const auto links = Links(m, p);
  ASSERT_TRUE(links[0].stale());
  const Derivation d = Derive(m, p);
  EXPECT_EQ(d.stations[1].status, "stale");
  EXPECT_EQ(d.stations[2].status, "stale");
  EXPECT_NE(d.stations[2].reason.find("S1-S2"), std::string::npos) << d.stations[2].reason;
  EXPECT_NEAR(X(d.stations[2].world_from_station), 3.0, 1e-9);
  // The export leaves them out unless told to include them.
  const auto left = LeftOut(p, d, false);
  ASSERT_EQ(left.size(), 2u);
  EXPECT_NE(left[0].find("S2 (stale"), std::string::npos) << left[0];
  EXPECT_TRUE(LeftOut(p, d, true).empty());
  const ProjectResult out = ResultInEffect(p, links, d, false);
  EXPECT_EQ(out.stations.at("S3").status, StationStatus::kUnregistered);
  EXPECT_NE(out.stations.at("S3").reason.find("stale"), std::string::npos);
  EXPECT_EQ(ResultInEffect(p, links, d, true).stations.at("S3").status, StationStatus::kRegistered);
  ASSERT_EQ(out.pairs.size(), 2u);
  EXPECT_FALSE(out.pairs[0].ok);  // the latest run of S1-S2, as it is
  // The links table says which link is stale.
  const auto rows = LinkRows(links, d);
  EXPECT_EQ(rows[0].status, "stale");
  EXPECT_EQ(rows[1].status, "ok");
  EXPECT_NEAR(rows[1].rmse_mm, 4.0, 1e-9);
  EXPECT_NEAR(rows[1].overlap_pct, 40.0, 1e-9);
  EXPECT_EQ(rows[1].weakest_axis, "y");
  // Undo the failed run: fine again.
  m.Undo();
  const Derivation back = Derive(m, p);
  EXPECT_EQ(back.stations[2].status, "fine");
}

TEST(UiLinks, ACoarseOnlyLinkMakesItsStationsCoarseAndALoopIsMeasured) {
  Project p = Chain();
  p.pairs = {{"S1", "S2"}, {"S2", "S3"}, {"S1", "S3"}};
  Model m;
  m.SetProject(p);
  m.PushStep(Step("S1", "S2", true, Shift(1)));
  m.PushStep(Step("S2", "S3", true, Shift(0, 2), false));
  Derivation d = Derive(m, p);
  EXPECT_EQ(d.stations[1].status, "fine");
  EXPECT_EQ(d.stations[2].status, "coarse");
  // Close the loop with a consistent third pair (5 mm apart): measured, not flagged.
  m.PushStep(Step("S1", "S3", true, Shift(1.005, 2)));
  d = Derive(m, p);
  EXPECT_EQ(d.stations[2].status, "fine");
  const auto rows = LinkRows(Links(m, p), d);
  ASSERT_EQ(rows.size(), 3u);
  for (const auto& r : rows) {
    EXPECT_EQ(r.status, "ok") << r.target << "-" << r.source << ": " << r.reason;
    EXPECT_NEAR(r.loop_translation_mm, 5.0, 0.5) << r.target << "-" << r.source;
  }
  ASSERT_EQ(d.result.loops.size(), 1u);
}

// Automatic pairs with no named reference: the window composes from the station `stationreg register` takes
// (pipeline ReferenceOf: the best-linked station of the largest linked group), not the first one, which here
// joins only one other; a named reference stays the reference.
TEST(UiLinks, AutomaticPairsComposeFromTheReferenceTheCommandLineTakes) {
  Project p = Chain();
  Station s4;
  s4.id = "S4";
  p.stations.push_back(s4);
  p.auto_pairs = true;
  Model m;
  m.SetProject(p);
  m.PushStep(Step("S1", "S2", true, Shift(1)));
  m.PushStep(Step("S2", "S3", true, Shift(1)));
  m.PushStep(Step("S2", "S4", true, Shift(2)));
  m.PushStep(Step("S3", "S4", true, Shift(1)));
  const auto links = Links(m, p);
  ASSERT_EQ(links.size(), 4u);
  Derivation d = Derive(m, p);
  std::vector<PairResult> pairs;
  for (const auto& l : links) pairs.push_back(*l.latest);
  ASSERT_EQ(ReferenceOf(p, pairs), "S2");
  EXPECT_EQ(d.result.reference, "S2");
  EXPECT_EQ(d.stations[0].status, "fine");
  EXPECT_EQ(d.stations[1].status, "reference");
  EXPECT_NEAR(X(d.stations[0].world_from_station), -1.0, 1e-9);  // S1 seen from S2
  EXPECT_NEAR(X(d.stations[1].world_from_station), 0.0, 1e-9);
  EXPECT_NEAR(X(d.stations[3].world_from_station), 2.0, 1e-9);
  const ProjectResult exported = ResultInEffect(p, links, d, false);
  EXPECT_EQ(exported.reference, "S2");
  EXPECT_EQ(exported.stations.at("S2").status, StationStatus::kReference);
  const LinkGraph g = BuildLinkGraph(p, LinkRows(links, d), d, {});
  EXPECT_EQ(g.nodes[1].status, "reference");
  EXPECT_EQ(g.nodes[0].status, "fine");

  p.reference = "S1";
  d = Derive(m, p);
  EXPECT_EQ(d.result.reference, "S1");
  EXPECT_EQ(d.stations[0].status, "reference");
  EXPECT_NEAR(X(d.stations[1].world_from_station), 1.0, 1e-9);
  // Listed pairs keep the first station.
  p.reference.clear();
  p.auto_pairs = false;
  p.pairs = {{"S1", "S2"}, {"S2", "S3"}, {"S2", "S4"}, {"S3", "S4"}};
  d = Derive(m, p);
  EXPECT_EQ(d.stations[0].status, "reference");
}

TEST(UiViewState, LabelsThatWouldCollideMoveOrAreLeftOut) {
  std::vector<LabelRequest> want = {{100, 100, 60, 16}, {100, 100, 60, 16}, {5, 5, 400, 16}};
  const auto placed = PlaceLabels(want, 300, 200);
  ASSERT_EQ(placed.size(), 2u);  // the third does not fit in the view anywhere
  EXPECT_EQ(placed[0].index, 0);
  EXPECT_EQ(placed[1].index, 1);
  const bool overlap = placed[0].x < placed[1].x + 60 && placed[1].x < placed[0].x + 60 &&
                       placed[0].y < placed[1].y + 16 && placed[1].y < placed[0].y + 16;
  EXPECT_FALSE(overlap);
}

TEST(UiViewState, VerdictsStandAgainstTheLimits) {
  EXPECT_EQ(AtLeast(0.04, 0.05), Verdict::kFail);
  EXPECT_EQ(AtLeast(0.06, 0.05), Verdict::kAmber);
  EXPECT_EQ(AtLeast(0.5, 0.05), Verdict::kPass);
  EXPECT_EQ(AtMost(0.06, 0.05), Verdict::kFail);
  EXPECT_EQ(AtMost(0.045, 0.05), Verdict::kAmber);
  EXPECT_EQ(AtMost(0.01, 0.05), Verdict::kPass);
}

TEST(UiViewState, PairCardReadsInMillimetresAndDegreesWithTheWeakAxisAmber) {
  RegistrationStep st = Step("S1", "S2", true, MakeRigid(Mat3::Identity(), Vec3(1.2, 0, 0)));
  st.result.evaluation = PoseError{0.02, 0.003, 0.01, -0.01, 0.015};
  PipelineOptions o;
  const PairCard card = MakePairCard(st.result, o);
  EXPECT_EQ(card.headline.rfind("ok", 0), 0u) << card.headline;
  EXPECT_NE(card.translation.find("1200.0 mm"), std::string::npos) << card.translation;
  bool weak = false;
  for (const auto& l : card.lines)
    if (l.label == "weakest axis") {
      weak = true;
      EXPECT_NE(l.value.find("y 0.19"), std::string::npos) << l.value;
      EXPECT_EQ(l.verdict, Verdict::kAmber);  // 0.19 passes 0.15, by less than a third
    }
  EXPECT_TRUE(weak);
  EXPECT_EQ(card.verdict, Verdict::kAmber);
  ASSERT_EQ(card.deviation.size(), 3u);
  EXPECT_EQ(card.deviation[0].verdict, Verdict::kPass);
  // A failed pair names its cause and what to do.
  RegistrationStep bad = Step("S1", "S2", false, Mat4::Identity());
  bad.result.coarse_method = CoarseMethod::kGiven;
  const PairCard failed = MakePairCard(bad.result, o);
  EXPECT_EQ(failed.verdict, Verdict::kFail);
  EXPECT_NE(FailureAdvice(bad.result).find("run coarse"), std::string::npos);
}

TEST(UiCommands, OneTableForParsingHelpAndExecution) {
  std::set<std::string> names;
  for (const auto& c : Commands()) {
    EXPECT_TRUE(names.insert(c.name).second) << "listed twice: " << c.name;
    EXPECT_FALSE(c.help.empty()) << c.name;
    EXPECT_TRUE(c.run) << c.name;
    EXPECT_LE(c.min_args, c.max_args) << c.name;
  }
  // The commands the file contract names.
  for (const char* n : {"open", "select-pair", "run", "register-all", "wait", "frames", "orbit", "camera", "screenshot",
                        "save", "export", "expect-status", "quit"})
    EXPECT_TRUE(names.count(n)) << n;
  const std::string help = ScriptHelp();
  EXPECT_NE(help.find("register-all"), std::string::npos);
  EXPECT_NE(help.find("expect-status STATION STATUS"), std::string::npos);
  EXPECT_NO_THROW(ParseScript("register-all\nexpect-status S3 stale\nanswer include\nprint-links\nmouse-style vtk\n"));
  EXPECT_THROW(ParseScript("mouse-style trackpad\n"), InputError);
  EXPECT_THROW(ParseScript("register-all now\n"), InputError);
}

TEST(UiController, WorkFileSitsBesideTheProject) {
  EXPECT_EQ(WorkFileFor("/a/site.stationreg.json"), "/a/site.stationreg.result.json");
  EXPECT_EQ(WorkFileFor("/a/site"), "/a/site.result.json");
}

TEST(UiViewState, CloudToCloudDistanceIsTheNearestPointAtTheDrawnPoses) {
  // a: a line of points along x; b: the same line 2 cm above, drawn 1 m along x and shifted back by
  // its pose, plus a point far from everything.
  Cloud a, b;
  for (int i = 0; i < 100; ++i) {
    a.positions.emplace_back(0.01f * i, 0, 0);
    b.positions.emplace_back(0.01f * i + 1.0f, 0, 0.02f);
  }
  b.positions.emplace_back(50, 50, 50);
  const Mat4 wa = Mat4::Identity();
  const Mat4 wb = Shift(-1.0);
  const std::vector<float> d = CloudToCloudDistances(b, wb, a, wa, 0.05);
  ASSERT_EQ(d.size(), b.size());
  for (int i = 0; i < 100; ++i) EXPECT_NEAR(d[i], 0.02, 1e-5) << i;
  EXPECT_TRUE(std::isinf(d[100]));
  size_t n = 0;
  EXPECT_NEAR(MedianFinite(d, &n), 0.02, 1e-5);
  EXPECT_EQ(n, 100u);
  // Georeferenced shifts are part of the position.
  Cloud c = b;
  for (auto& p : c.positions) p -= Eigen::Vector3f(1000, 0, 0);
  c.shift = Eigen::Vector3d(1000, 0, 0);
  EXPECT_NEAR(CloudToCloudDistances(c, wb, a, wa, 0.05)[0], 0.02, 1e-3);
  // The colour ramp: blue at 0, red at the limit, grey beyond.
  EXPECT_GT(DistanceColour(0, 0.05)[2], 200);
  EXPECT_GT(DistanceColour(0.049f, 0.05)[0], 200);
  EXPECT_LT(DistanceColour(0.049f, 0.05)[1], 80);
  const auto grey = DistanceColour(std::numeric_limits<float>::infinity(), 0.05);
  EXPECT_EQ(grey[0], grey[1]);
  EXPECT_EQ(grey[1], grey[2]);
}

TEST(UiViewState, AClickSurvivesASlowFrameAndTwoMakeADoubleClick) {
  ClickTracker t;
  // A press and release that one 300 ms frame delivers together: still a click.
  t.Press(100, 100);
  EXPECT_EQ(t.Release(101, 100, 5.0), ClickTracker::Kind::kClick);
  // The second within 0.4 s and 6 px: a double click; a third starts again.
  t.Press(102, 101);
  EXPECT_EQ(t.Release(102, 101, 5.3), ClickTracker::Kind::kDoubleClick);
  t.Press(102, 101);
  EXPECT_EQ(t.Release(102, 101, 5.35), ClickTracker::Kind::kClick);
  // A drag is no click; a release without a press neither.
  t.Press(10, 10);
  EXPECT_EQ(t.Release(40, 10, 9.0), ClickTracker::Kind::kNone);
  EXPECT_EQ(t.Release(40, 10, 9.1), ClickTracker::Kind::kNone);
  // Too late or too far for a double click.
  t.Press(50, 50);
  EXPECT_EQ(t.Release(50, 50, 10.0), ClickTracker::Kind::kClick);
  t.Press(50, 50);
  EXPECT_EQ(t.Release(50, 50, 10.5), ClickTracker::Kind::kClick);
  t.Press(70, 50);
  EXPECT_EQ(t.Release(70, 50, 10.6), ClickTracker::Kind::kClick);
}

TEST(UiLinks, ADroppedLinkLeavesThePosesAndTheGraphShowsItDashedWithTheLoopGone) {
  Project p = Chain();
  p.pairs = {{"S1", "S2"}, {"S2", "S3"}, {"S1", "S3"}};
  Model m;
  m.SetProject(p);
  m.PushStep(Step("S1", "S2", true, Shift(1)));
  m.PushStep(Step("S2", "S3", true, Shift(0, 2)));
  m.PushStep(Step("S1", "S3", true, Shift(1.005, 2)));
  Derivation d = Derive(m, p);
  LinkGraph g = BuildLinkGraph(p, LinkRows(Links(m, p), d), d, m.dropped_links);
  ASSERT_EQ(g.nodes.size(), 3u);
  ASSERT_EQ(g.edges.size(), 3u);
  EXPECT_EQ(g.loops, 1u);
  for (const auto& e : g.edges) {
    EXPECT_EQ(e.status, "ok");
    EXPECT_TRUE(e.in_loop) << e.target << "-" << e.source;
  }
  // Nodes where the poses put them (seen from above), in the unit square: S1 at x 0, S2 at x 1, S3 above S2.
  EXPECT_TRUE(g.nodes[0].placed_by_pose);
  EXPECT_LT(g.nodes[0].x, g.nodes[1].x);
  EXPECT_NEAR(g.nodes[1].x, g.nodes[2].x, 0.01);
  EXPECT_GT(g.nodes[2].y, g.nodes[1].y);
  for (const auto& n : g.nodes) {
    EXPECT_GE(n.x, 0.0);
    EXPECT_LE(n.x, 1.0);
    EXPECT_GE(n.y, 0.0);
    EXPECT_LE(n.y, 1.0);
  }
  // Dropping S1-S3: no loop, S3 from S1-S2-S3 alone (x 1, not the loop's average), the edge dropped.
  m.dropped_links.insert({"S1", "S3"});
  const auto links = Links(m, p);
  ASSERT_EQ(links.size(), 2u);
  d = Derive(m, p);
  EXPECT_TRUE(d.result.loops.empty());
  EXPECT_NEAR(X(d.stations[2].world_from_station), 1.0, 1e-9);
  g = BuildLinkGraph(p, LinkRows(links, d), d, m.dropped_links);
  ASSERT_EQ(g.edges.size(), 3u);
  EXPECT_EQ(g.edges[2].status, "dropped");
  EXPECT_FALSE(g.edges[0].in_loop);
  EXPECT_EQ(g.loops, 0u);
}

TEST(UiLinks, WithoutPosesTheGraphPutsTheStationsOnACircleInProjectOrder) {
  const Project p = Chain();
  Model m;
  m.SetProject(p);
  const Derivation d = Derive(m, p);
  const LinkGraph g = BuildLinkGraph(p, LinkRows(Links(m, p), d), d, m.dropped_links);
  ASSERT_EQ(g.nodes.size(), 3u);
  EXPECT_FALSE(g.nodes[1].placed_by_pose);
  EXPECT_NEAR(g.nodes[0].x, 0.5, 1e-9);  // the first at the top
  EXPECT_GT(g.nodes[0].y, g.nodes[1].y);
  ASSERT_EQ(g.edges.size(), 2u);
  EXPECT_EQ(g.edges[0].status, "not run");
}

TEST(UiViewState, TheInterfaceScaleFollowsTheContentScaleUnlessOverridden) {
  // X11 at 96 dpi, and at Xft.dpi 192: the window's pixels are the framebuffer's.
  UiScale u = ChooseUiScale(0, 1, 1, 1280, 1280);
  EXPECT_FLOAT_EQ(u.layout, 1);
  EXPECT_FLOAT_EQ(u.font_px, 15);
  u = ChooseUiScale(0, 2, 2, 2560, 2560);
  EXPECT_FLOAT_EQ(u.layout, 2);
  EXPECT_FLOAT_EQ(u.font_px, 30);
  EXPECT_FLOAT_EQ(u.font_global, 1);
  EXPECT_EQ(u.source, "content scale");
  // macOS / Wayland at 2x: ImGui lays out in window units, the font is rasterised at the framebuffer's pixels.
  u = ChooseUiScale(0, 2, 2, 1280, 2560);
  EXPECT_FLOAT_EQ(u.layout, 1);
  EXPECT_FLOAT_EQ(u.font_px, 30);
  EXPECT_FLOAT_EQ(u.font_global, 0.5f);
  // A framebuffer denser than the window with no content scale reported (some Wayland compositors).
  u = ChooseUiScale(0, 1, 1, 1280, 2560);
  EXPECT_FLOAT_EQ(u.font_px, 30);
  // --ui-scale wins; a nonsense content scale counts as 1.
  u = ChooseUiScale(1.5f, 2, 2, 2560, 2560);
  EXPECT_FLOAT_EQ(u.layout, 1.5f);
  EXPECT_EQ(u.source, "--ui-scale");
  u = ChooseUiScale(0, std::numeric_limits<float>::quiet_NaN(), 0, 800, 800);
  EXPECT_FLOAT_EQ(u.layout, 1);
}

namespace {

// The script host without a window: only the controller and the expectations.
class NoWindowHost : public ScriptHost {
 public:
  Controller ctl{nullptr, true};
  std::vector<std::string> failed;
  Controller& controller() override { return ctl; }
  void ApplyCamera(CameraPreset) override {}
  void Orbit(double, int) override {}
  void WaitFrames(int) override {}
  void Screenshot(const std::string&) override {}
  bool StationPointToView(int, const Vec3&, double*, double*) override { return false; }
  void ClickView(double, double) override {}
  void DragView(double, double, double, double, bool, int) override {}
  void ShowMatchesTab() override {}
  void ShowTab(DetailsTab tab) override { tabs.push_back(tab); }
  std::vector<DetailsTab> tabs;
  void Quit() override {}
  void Expectation(int, const std::string& m) override { failed.push_back(m); }
};

void RunScript(ScriptHost& h, const std::string& text) {
  for (const ScriptCommand& c : ParseScript(text)) FindCommand(c.name)->run(h, c);
}

}  // namespace

TEST(UiCommands, TabBringsEachTabOfThePanelUnderTheViewByItsName) {
  NoWindowHost h;
  RunScript(h, "tab align-by-hand\ntab explain\ntab link-graph\n");
  EXPECT_EQ(h.tabs, (std::vector<DetailsTab>{DetailsTab::kAlignByHand, DetailsTab::kExplain, DetailsTab::kLinkGraph}));
  // An unknown tab is refused when the script is read, naming the tabs there are.
  try {
    ParseScript("tab hand\n");
    ADD_FAILURE() << "an unknown tab was accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("align-by-hand"), std::string::npos) << e.what();
  }
}

TEST(UiCommands, SetTakesEveryOptionOfTheTableByItsRegisterSetName) {
  NoWindowHost h;
  // Every row, by the name `register --set` takes, at its default.
  for (const OptionInfo& o : PipelineOptionTable())
    EXPECT_NO_THROW(RunScript(h, "set " + o.name + " " + o.default_value + "\n")) << o.name;
  // Options well outside the Registration panel's own editors.
  RunScript(h,
            "set fine.icp.max_iterations 7\nset pose_graph.robust_sigmas 2.5\nset coarse.surf.upright on\n"
            "set auto_pairs.photo_candidates 3\nset geometry_coarse.ransac.seed 99\nset coarse.mode planes\n");
  const PipelineOptions& o = h.ctl.options();
  EXPECT_EQ(o.icp.max_iterations, 7);
  EXPECT_DOUBLE_EQ(o.pose_graph.robust_sigmas, 2.5);
  EXPECT_TRUE(o.coarse.surf.upright);
  EXPECT_EQ(o.auto_pairs.photo_candidates, 3);
  EXPECT_EQ(o.geometry_coarse.ransac.seed, 99u);
  EXPECT_EQ(o.coarse_mode, CoarseMode::kPlanes);
  // A typo is refused when the script is read, with the nearest names; a bad value leaves the options as they were.
  try {
    ParseScript("set fine.icp.max_iteration 7\n");
    ADD_FAILURE() << "a misspelt option was accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("fine.icp.max_iterations"), std::string::npos) << e.what();
  }
  EXPECT_THROW(RunScript(h, "set fine.icp.max_iterations many\n"), InputError);
  EXPECT_EQ(h.ctl.options().icp.max_iterations, 7);
  // The panel's editors at hand are rows of the same table.
  for (const auto* list : {&CoarseOptionsAtHand(), &FineOptionsAtHand()})
    for (const std::string& n : *list) EXPECT_NE(FindOption(n), nullptr) << n;
}

// Placing the source by hand: a drag of its pixels becomes a move over the ground and a sweep about its set-up
// point a turn, with the same sense whether the view looks from above or below.
TEST(ViewState, GroundDragAndTurnFollowTheCursorFromAboveAndBelow) {
  // From above: world x to the right, world y up the screen (pixels y down), 40 px a metre.
  const Eigen::Vector2d at(300, 200), x1(340, 200), y1(300, 160);
  const auto d = GroundDrag(at, x1, y1, 80, -20);
  ASSERT_TRUE(d);
  EXPECT_NEAR(d->x(), 2.0, 1e-12);
  EXPECT_NEAR(d->y(), 0.5, 1e-12);
  EXPECT_EQ(d->z(), 0);
  // A quarter turn counter-clockwise on the screen, from the right of the point to above it.
  EXPECT_NEAR(GroundTurnDeg(at, x1, y1, {400, 200}, {300, 100}), 90, 1e-9);
  // From below, world y runs down the screen: the same cursor sweep is a clockwise turn on the ground.
  const Eigen::Vector2d y1_below(300, 240);
  EXPECT_NEAR(GroundTurnDeg(at, x1, y1_below, {400, 200}, {300, 100}), -90, 1e-9);
  const auto below = GroundDrag(at, x1, y1_below, 0, 40);
  ASSERT_TRUE(below);
  EXPECT_NEAR(below->y(), 1.0, 1e-12);
  // The ground seen edge-on (world x and y on one screen line) gives no move.
  EXPECT_FALSE(GroundDrag(at, x1, Eigen::Vector2d(320, 200), 5, 5));

  // The move turns about the station's own set-up point, then shifts it.
  const Mat4 w = MakeRigid(Eigen::AngleAxisd(0.3, Vec3::UnitZ()).toRotationMatrix(), Vec3(5, -2, 1));
  const Mat4 moved = MoveStation(w, Vec3(0.5, 0, -0.1), 90);
  EXPECT_LT((moved.topRightCorner<3, 1>() - Vec3(5.5, -2, 0.9)).norm(), 1e-12);
  const Mat4 expect_r = MakeRigid(Eigen::AngleAxisd(0.3 + M_PI / 2, Vec3::UnitZ()).toRotationMatrix(), Vec3::Zero());
  EXPECT_LT((moved.topLeftCorner<3, 3>() - expect_r.topLeftCorner<3, 3>()).cwiseAbs().maxCoeff(), 1e-12);
}

// The moved source is drawn where the operator placed it, for its pair only.
TEST(ViewState, TheMovedSourceIsDrawnWhereTheOperatorPlacedItForItsPairOnly) {
  Project p;
  for (const char* id : {"A", "B", "C"}) {
    Station st;
    st.id = id;
    p.stations.push_back(st);
  }
  p.stations[0].world_from_station = MakeRigid(Mat3::Identity(), Vec3(10, 0, 0));
  Model m;
  m.SetProject(p);
  m.SelectPair("A", "B");
  const Mat4 t = MakeRigid(Eigen::AngleAxisd(0.2, Vec3::UnitZ()).toRotationMatrix(), Vec3(1, 2, 0));
  m.moved_source = Model::MovedSource{"A", "B", t};
  EXPECT_LT((DisplayPose(m, p, 1) - *p.stations[0].world_from_station * t).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT((DisplayPose(m, p, 0) - *p.stations[0].world_from_station).cwiseAbs().maxCoeff(), 1e-12);
  m.SelectPair("A", "C");
  EXPECT_LT((DisplayPose(m, p, 1) - Mat4::Identity()).cwiseAbs().maxCoeff(), 1e-12);
}

namespace {

// Records what the controller shows.
class RecordingSink : public SceneSink {
 public:
  std::vector<int> octrees, clouds;
  std::vector<size_t> octree_points;
  void ClearStations() override {
    octrees.clear();
    clouds.clear();
  }
  void ShowStation(int index, const Cloud&, const std::vector<Plane>&) override { clouds.push_back(index); }
  void ShowStationOctree(int index, std::shared_ptr<OctreeFile> octree) override {
    octrees.push_back(index);
    octree_points.push_back(octree ? octree->points() : 0);
  }
  void ShowPlanes(int, const std::vector<Plane>&) override {}
  void FitCamera() override {}
  void ProjectChanged(const std::string&) override {}
  void WakeUp() override {}
};

void OpenAndWait(Controller& c, const std::string& project) {
  c.OpenProject(project);
  const auto until = std::chrono::steady_clock::now() + std::chrono::minutes(5);
  do {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    c.Poll();
  } while (c.busy() && std::chrono::steady_clock::now() < until);
  c.Poll();
}

// A two-station simulated pair of 60k points a station with one small photo each, for the controller tests
// that open and register a project.
const std::string& SmallPairWithOnePhoto() {
  test::SimulatedSiteSpec spec;
  spec.points_per_station = 60000;
  spec.photos = 1;
  spec.width = 320;
  spec.height = 240;
  return test::SimulatedSite(spec);
}

}  // namespace

// The nice values of this process's threads (/proc/self/task/*/stat, the 19th field).
std::set<int> ThreadNiceValues() {
  std::set<int> out;
  for (const auto& e : std::filesystem::directory_iterator("/proc/self/task")) {
    std::ifstream in(e.path() / "stat");
    std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    const size_t close = text.rfind(')');
    if (close == std::string::npos) continue;
    std::istringstream fields(text.substr(close + 1));
    std::string f;
    for (int k = 3; k <= 19 && fields >> f; ++k)
      if (k == 19) out.insert(std::stoi(f));
  }
  return out;
}

// The window's jobs yield to its drawing: while a registration runs, its worker thread's nice value is the
// window's plus kJobNiceness, and the window's own thread keeps its priority.
TEST(UiController, JobsRunBelowTheWindowsOwnPriority) {
  const std::string& project = SmallPairWithOnePhoto();
  ASSERT_FALSE(project.empty());
  RecordingSink sink;
  Controller c(&sink, true);
  OpenAndWait(c, project);
  const auto tid = static_cast<id_t>(::syscall(SYS_gettid));
  const int own = ::getpriority(PRIO_PROCESS, tid);
  const int job = std::min(19, own + kJobNiceness);
  c.RegisterAll();
  ASSERT_TRUE(c.busy());
  std::set<int> seen;
  const auto until = std::chrono::steady_clock::now() + std::chrono::minutes(5);
  while (c.busy() && std::chrono::steady_clock::now() < until) {
    for (int n : ThreadNiceValues()) seen.insert(n);
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
    c.Poll();
  }
  c.Poll();
  EXPECT_TRUE(seen.count(job)) << "no thread ran at nice " << job << " during the registration";
  EXPECT_EQ(::getpriority(PRIO_PROCESS, tid), own);
}

TEST(UiController, LargeStationsAreDrawnFromAnOctreeCachedBesideTheProject) {
  const std::string& project = SmallPairWithOnePhoto();
  ASSERT_FALSE(project.empty());
  RecordingSink sink;
  {
    Controller c(&sink, true);
    c.SetOctreeMinPoints(1);
    OpenAndWait(c, project);
    ASSERT_EQ(sink.octrees.size(), 2u);
    EXPECT_EQ(sink.clouds.size(), 2u);  // then the planes, through ShowStation
    for (size_t k = 0; k < 2; ++k)
      EXPECT_EQ(sink.octree_points[k], c.session()->project().stations[sink.octrees[k]].cloud.size());
    bool built = false;
    for (const auto& e : c.model().log()) built = built || e.text.find("the view's octree of") != std::string::npos;
    EXPECT_TRUE(built);
  }
  size_t cached = 0;
  for (const auto& e : std::filesystem::recursive_directory_iterator(project + ".cache"))
    cached += e.path().string().size() > 12 && e.path().string().rfind(".view.octree") == e.path().string().size() - 12;
  EXPECT_EQ(cached, 2u);
  // Opened again: each octree comes from the cache, before its station is loaded, and is not built again.
  {
    Controller c(&sink, true);
    c.SetOctreeMinPoints(1);
    OpenAndWait(c, project);
    EXPECT_EQ(sink.octrees.size(), 2u);
    for (const auto& e : c.model().log()) EXPECT_EQ(e.text.find("the view's octree of"), std::string::npos) << e.text;
  }
  // Below the threshold: from memory.
  {
    Controller c(&sink, true);
    c.SetOctreeMinPoints(0);
    OpenAndWait(c, project);
    EXPECT_TRUE(sink.octrees.empty());
    EXPECT_EQ(sink.clouds.size(), 2u);
  }
}
