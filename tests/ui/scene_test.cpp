// The 3D view on a real OpenGL context (needs an X display: `xvfb-run -a ctest`): level of detail
// while the camera moves, full clouds at rest, the rendered texture, projection for labels.
#include <gtest/gtest.h>

#define GL_GLEXT_PROTOTYPES 1
#include <GLFW/glfw3.h>

#include <chrono>
#include <cstdlib>
#include <thread>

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
  scene.SetStation(0, Grid(300), {}, 0);   // 90,000 points
  scene.SetStation(1, Grid(200), {}, 1);   // 40,000 points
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
