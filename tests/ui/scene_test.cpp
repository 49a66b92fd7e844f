// The 3D view on a real OpenGL context (needs an X display: `xvfb-run -a ctest`): level of detail
// while the camera moves, full clouds at rest, the rendered texture, projection for labels.
#include <gtest/gtest.h>

#define GL_GLEXT_PROTOTYPES 1
#include <GLFW/glfw3.h>

#include <chrono>
#include <cstdlib>
#include <thread>

#include "core/io/cloud_io.h"
#include "core/io/octree.h"
#include "tests/test_support.h"
#include "ui/scene.h"

using namespace stationreg;
using namespace stationreg::ui;

namespace {

class SceneTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!std::getenv("DISPLAY") || !*std::getenv("DISPLAY"))
      GTEST_SKIP() << "no X display (DISPLAY unset): run the ui tests under xvfb-run -a ctest";
    ASSERT_TRUE(glfwInit());
    glfwWindowHint(GLFW_CONTEXT_VERSION_MAJOR, 3);
    glfwWindowHint(GLFW_CONTEXT_VERSION_MINOR, 2);
    glfwWindowHint(GLFW_OPENGL_PROFILE, GLFW_OPENGL_CORE_PROFILE);
    glfwWindowHint(GLFW_OPENGL_FORWARD_COMPAT, GL_TRUE);
    glfwWindowHint(GLFW_VISIBLE, GLFW_FALSE);
    win_ = glfwCreateWindow(320, 240, "scene_test", nullptr, nullptr);
    ASSERT_NE(win_, nullptr);
    glfwMakeContextCurrent(win_);
  }
  void TearDown() override {
    if (win_) glfwDestroyWindow(win_);
    glfwTerminate();
  }
  GLFWwindow* win_ = nullptr;
};

Cloud Grid(int n_side) {
  Cloud c;
  for (int i = 0; i < n_side; ++i)
    for (int j = 0; j < n_side; ++j) {
      c.positions.emplace_back(i * 0.01f, j * 0.01f, 0.0f);
      c.colors.push_back({200, uint8_t(i % 256), 50});
    }
  return c;
}

}  // namespace

TEST_F(SceneTest, DrawsASubsampleWithinTheBudgetWhileMovingAndEverythingAtRest) {
  Scene scene;
  scene.Initialize(320, 240);
  scene.SetStation(0, Grid(300), {}, 0);  // 90,000 points
  scene.SetStation(1, Grid(200), {}, 1);  // 40,000 points
  scene.SetLod(true, 20000);
  scene.ApplyCamera(CameraPreset::kTop);
  ASSERT_TRUE(scene.Render());
  EXPECT_FALSE(scene.last_was_lod()) << "a camera preset is a jump: full detail at once";
  EXPECT_EQ(scene.last_drawn_points(), 130000u);
  EXPECT_NE(scene.Texture(), 0u);

  scene.Orbit(10);
  ASSERT_TRUE(scene.Render());
  EXPECT_TRUE(scene.last_was_lod());
  EXPECT_LE(scene.last_drawn_points(), 20000u + 2);
  EXPECT_GE(scene.last_drawn_points(), 19000u);

  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  EXPECT_TRUE(scene.NeedsRefine());
  ASSERT_TRUE(scene.Render());
  EXPECT_FALSE(scene.last_was_lod());
  EXPECT_EQ(scene.last_drawn_points(), 130000u);
  EXPECT_FALSE(scene.Render()) << "nothing changed: no render";

  scene.SetStationVisible(1, false);
  ASSERT_TRUE(scene.Render());
  EXPECT_EQ(scene.last_drawn_points(), 90000u);
  scene.SetLod(false, 20000);
  scene.Orbit(10);
  ASSERT_TRUE(scene.Render());
  EXPECT_FALSE(scene.last_was_lod());
}

TEST_F(SceneTest, TheMovingBudgetFollowsTheFrameRateWithinTheConfiguredOne) {
  Scene scene;
  scene.Initialize(320, 240);
  scene.SetStation(0, Grid(300), {}, 0);  // 90,000 points
  scene.SetLod(true, 20000);
  scene.SetLodTarget(10);
  // A renderer of 500 points a ms: 5,000 points meet 10 ms, a quarter of the configured budget.
  scene.SetLodRate(500);
  EXPECT_EQ(scene.moving_budget(), 5000u);
  scene.ApplyCamera(CameraPreset::kTop);
  ASSERT_TRUE(scene.Render());
  EXPECT_EQ(scene.last_drawn_points(), 90000u) << "at rest: everything";
  scene.Orbit(10);
  ASSERT_TRUE(scene.Render());
  EXPECT_TRUE(scene.last_was_lod());
  EXPECT_LE(scene.last_drawn_points(), 5000u + 2);
  EXPECT_GE(scene.last_drawn_points(), 4900u);
  // A slower one: the floor, a sixteenth of the configured budget.
  scene.SetLodRate(1);
  EXPECT_EQ(scene.moving_budget(), 1250u);
  // Adaptation off: the configured budget whatever the rate.
  scene.SetLodTarget(0);
  EXPECT_EQ(scene.moving_budget(), 20000u);
  scene.Orbit(10);
  ASSERT_TRUE(scene.Render());
  EXPECT_LE(scene.last_drawn_points(), 20000u + 2);
  EXPECT_GE(scene.last_drawn_points(), 19000u);
  // The window applies its settings every frame: the same target again is no change.
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  ASSERT_TRUE(scene.Render());
  scene.SetLodTarget(0);
  scene.SetLod(true, 20000);
  EXPECT_FALSE(scene.Render()) << "nothing changed: no render";
}

TEST_F(SceneTest, ProjectsTheCloudCentreIntoTheViewAfterFit) {
  Scene scene;
  scene.Initialize(320, 240);
  scene.SetStation(0, Grid(100), {}, 0);
  scene.ApplyCamera(CameraPreset::kFit);
  scene.Render();
  double x = -1, y = -1;
  ASSERT_TRUE(scene.WorldToView(Vec3(0.5, 0.5, 0), &x, &y));
  EXPECT_NEAR(x, 160, 20);
  EXPECT_NEAR(y, 120, 20);
  for (ColourMode m : {ColourMode::kStation, ColourMode::kIntensity, ColourMode::kPlane, ColourMode::kPhoto}) {
    scene.SetColourMode(m);
    EXPECT_TRUE(scene.Render());
  }
  scene.SetEdl(true);
  EXPECT_TRUE(scene.Render());
}

TEST_F(SceneTest, PicksTheFrontMostPointUnderTheCursorWithItsStationAndPlane) {
  Scene scene;
  scene.Initialize(320, 240);
  // Station 0: a 1 m grid at z = 0; station 1: the same grid drawn 0.5 m higher through its pose.
  Cloud ground = Grid(100);
  Plane floor;
  floor.id = 7;
  for (uint32_t i = 0; i < ground.size(); ++i)
    if (ground.positions[i].x() < 0.5f) floor.inliers.push_back(i);  // the left half
  scene.SetStation(0, ground, {floor}, 0);
  scene.SetStation(1, Grid(100), {}, 1);
  scene.SetStationPose(1, MakeRigid(Mat3::Identity(), Vec3(0, 0, 0.5)));
  scene.ApplyCamera(CameraPreset::kTop);
  scene.Render();
  double x = 0, y = 0;
  ASSERT_TRUE(scene.WorldToView(Vec3(0.25, 0.5, 0.5), &x, &y));
  Scene::Pick pk = scene.PickPoint(x, y);
  EXPECT_EQ(pk.station, 1) << "seen from the top, the higher station is in front";
  EXPECT_NEAR(pk.world.z(), 0.5, 1e-6);
  EXPECT_EQ(pk.plane, -1);
  // A pick limited to the selected pair passes over a station in front that is not in it.
  pk = scene.PickPoint(x, y, 5, {0});
  EXPECT_EQ(pk.station, 0) << "station 1 is in front but not in the pair";
  EXPECT_NEAR(pk.world.z(), 0.0, 1e-6);

  scene.SetStationVisible(1, false);
  scene.Render();
  ASSERT_TRUE(scene.WorldToView(Vec3(0.25, 0.5, 0), &x, &y));
  pk = scene.PickPoint(x, y);
  ASSERT_EQ(pk.station, 0);
  EXPECT_EQ(pk.plane, 0) << "the point is on the station's first plane";
  EXPECT_NEAR(pk.world.x(), 0.25, 0.02);
  EXPECT_NEAR(pk.world.y(), 0.5, 0.02);
  ASSERT_TRUE(scene.WorldToView(Vec3(0.75, 0.5, 0), &x, &y));
  EXPECT_EQ(scene.PickPoint(x, y).plane, -1) << "the right half is on no plane";
  // A plane added later (grown by the operator) is found too.
  Plane right = floor;
  right.id = 8;
  right.inliers.clear();
  for (uint32_t i = 0; i < ground.size(); ++i)
    if (ground.positions[i].x() >= 0.5f) right.inliers.push_back(i);
  scene.SetPlanes(0, {floor, right});
  EXPECT_EQ(scene.PickPoint(x, y).plane, 1);
  // Far from every point: nothing.
  EXPECT_EQ(scene.PickPoint(2, 2).station, -1);
  // A station's own colour mode renders.
  scene.SetStationColourMode(0, ColourMode::kPlane);
  EXPECT_TRUE(scene.Render());
}

namespace {

std::shared_ptr<OctreeFile> GridOctree(const std::string& name, const Cloud& c) {
  const std::string dir = test::ScratchDir("scene_octree");
  WritePly(dir + "/" + name + ".ply", c);
  OctreeOptions o;
  o.grid = 16;
  o.leaf_points = 2000;
  o.node_points = 1000;
  return OpenOrBuildOctree(dir + "/" + name + ".ply", dir + "/" + name + ".octree", o);
}

// Renders until the octree's nodes for the view are in (the loader reads on its own thread).
void Settle(Scene& scene) {
  const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(20);
  do {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    scene.Render(true);
  } while (scene.NeedsRefine() && std::chrono::steady_clock::now() < until);
}

}  // namespace

TEST_F(SceneTest, OctreeStationsDrawWithinTheBudgetsAndPickLikeTheCloud) {
  const Cloud ground = Grid(300);  // 90,000 points, 3 m square
  Plane floor;
  floor.id = 7;
  for (uint32_t i = 0; i < ground.size(); ++i)
    if (ground.positions[i].x() < 1.5f) floor.inliers.push_back(i);  // the left half
  Scene mem, oct;
  mem.Initialize(320, 240);
  oct.Initialize(320, 240);
  mem.SetStation(0, ground, {floor}, 0);
  oct.SetStationOctree(0, GridOctree("ground", ground), {floor}, 0);
  EXPECT_EQ(oct.total_points(), ground.size());
  oct.SetLod(true, 20000);
  oct.SetRestBudget(200000);
  // The same camera in both (the presets frame an octree by its root's sample, a subsample).
  for (Scene* s : {&mem, &oct}) {
    s->ApplyCamera(CameraPreset::kTop);
    s->FrameBox(Vec3(0, 0, 0), Vec3(3, 3, 0));
  }
  mem.Render();
  Settle(oct);
  EXPECT_EQ(oct.last_drawn_points(), ground.size()) << "at rest, within the rest budget: every point";
  EXPECT_GT(oct.octree_stats().nodes_drawn, 1u);
  // While moving: the moving budget.
  oct.Orbit(5);
  oct.Render(true);
  EXPECT_LE(oct.last_drawn_points(), 20000u);
  EXPECT_GT(oct.last_drawn_points(), 0u);
  oct.Orbit(-5);
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  Settle(oct);
  // A small rest budget: fewer points, the coarse ones first.
  oct.SetRestBudget(30000);
  Settle(oct);
  EXPECT_LE(oct.last_drawn_points(), 30000u);
  // Picking: the same point as over the cloud in memory, at full precision, with its plane.
  for (const Vec3& at : {Vec3(0.75, 1.5, 0), Vec3(2.25, 0.51, 0), Vec3(1.234, 2.345, 0)}) {
    double x = 0, y = 0;
    ASSERT_TRUE(mem.WorldToView(at, &x, &y));
    const Scene::Pick a = mem.PickPoint(x, y), b = oct.PickPoint(x, y);
    ASSERT_EQ(a.station, 0);
    ASSERT_EQ(b.station, 0);
    // Coplanar points under the cursor tie in depth: each picks one of them, at the same spot.
    EXPECT_LT((a.world - b.world).norm(), 0.05) << at.transpose();
    EXPECT_LT((b.world - at).norm(), 0.05) << at.transpose();
    // The octree's point is the cloud's point at full precision, with its plane.
    EXPECT_EQ(b.world.cast<float>(), ground.positions[b.point]);
    EXPECT_EQ(b.plane, ground.positions[b.point].x() < 1.5f ? 0 : -1);
    EXPECT_EQ(a.plane, b.plane);
  }
  // Colour modes and a pose over the octree render; the pose moves the picked point.
  oct.SetColourMode(ColourMode::kPlane);
  EXPECT_TRUE(oct.Render(true));
  oct.SetStationPose(0, MakeRigid(Mat3::Identity(), Vec3(0, 0, 0.5)));
  mem.SetStationPose(0, MakeRigid(Mat3::Identity(), Vec3(0, 0, 0.5)));
  mem.Render(true);
  Settle(oct);
  double x = 0, y = 0;
  ASSERT_TRUE(mem.WorldToView(Vec3(0.75, 1.5, 0.5), &x, &y));
  EXPECT_LT((oct.PickPoint(x, y).world - mem.PickPoint(x, y).world).norm(), 0.05);
  EXPECT_NEAR(oct.PickPoint(x, y).world.z(), 0.5, 1e-6);
  EXPECT_LE(oct.octree_stats().resident_bytes, size_t(64) << 20);
  oct.RemoveStation(0);
  EXPECT_EQ(oct.total_points(), 0u);
}
