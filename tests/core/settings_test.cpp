// The window's settings file: every key in the shipped resources/settings.json is read by the program, the
// values match the window's built-in defaults, and a broken file is named with its key.
#include "core/io/settings.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "core/common/error.h"
#include "core/common/resources.h"

namespace stationreg {
namespace {

std::string ErrorOf(const std::string& text) {
  try {
    ParseWindowSettings(text, "s.json");
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

TEST(Settings, TheShippedFileHoldsOnlyWhatTheWindowReads) {
  const std::string path = ResourceFile("settings.json");
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  std::vector<std::string> unused;
  const WindowSettings s = ParseWindowSettings(text.str(), path, &unused);
  EXPECT_TRUE(unused.empty()) << "keys no code reads: " << ::testing::PrintToString(unused);
  // The shipped values are the ones the window uses without the file.
  const WindowSettings d;
  EXPECT_EQ(s.width, d.width);
  EXPECT_EQ(s.height, d.height);
  EXPECT_EQ(s.recent_projects_max, d.recent_projects_max);
  EXPECT_EQ(s.point_size_px, d.point_size_px);
  EXPECT_EQ(s.point_budget_moving, d.point_budget_moving);
  EXPECT_EQ(LoadWindowSettings().point_budget_moving, s.point_budget_moving);
  EXPECT_EQ(s.frame_target_ms, d.frame_target_ms);
}

TEST(Settings, ValuesAreReadAndUnknownKeysListed) {
  std::vector<std::string> unused;
  const WindowSettings s = ParseWindowSettings(
      R"({"format": "stationreg-settings", "version": 1, "window": {"width": 800, "title": "x"},
          "view": {"point_budget_moving": 500000, "point_size_px": 3, "frame_target_ms": 0}, "font": "a.ttf"})",
      "s.json", &unused);
  EXPECT_EQ(s.width, 800);
  EXPECT_EQ(s.height, WindowSettings().height);
  EXPECT_EQ(s.point_budget_moving, 500000);
  EXPECT_EQ(s.point_size_px, 3.0);
  EXPECT_EQ(s.frame_target_ms, 0.0) << "0: the fixed moving budget";
  EXPECT_EQ(unused, (std::vector<std::string>{"font", "window.title"}));
}

TEST(Settings, BadValuesNameTheFileAndTheKey) {
  EXPECT_EQ(ErrorOf(R"({"format": "stationreg-settings", "view": {"point_budget_moving": 10}})"),
            "s.json: view.point_budget_moving: 10 is outside 50000..2000000");
  EXPECT_EQ(ErrorOf(R"({"format": "stationreg-settings", "view": {"frame_target_ms": -5}})"),
            "s.json: view.frame_target_ms: -5 is outside the range it may take");
  EXPECT_EQ(ErrorOf(R"({"format": "stationreg-settings", "window": {"width": "wide"}})"),
            "s.json: window.width: expected a whole number");
  EXPECT_EQ(ErrorOf(R"({"format": "stationreg-settings", "view": 3})"), "s.json: view: expected an object");
  EXPECT_NE(ErrorOf(R"({"format": "other"})").find("not a settings file"), std::string::npos);
  EXPECT_NE(ErrorOf("{").find("s.json: not valid JSON"), std::string::npos);
}

}  // namespace
}  // namespace stationreg
