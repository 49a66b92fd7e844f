// Resource lookup from a build tree: a test executable in <build>/tests finds the source resources through
// the marker CMake writes into <build>, and the build's sample project beside it.
#include "core/common/resources.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "core/common/error.h"

namespace {

namespace fs = std::filesystem;

// The source folder: tests/data's grandparent.
fs::path SourceDir() { return fs::canonical(fs::path(STATIONREG_TEST_DATA) / ".." / ".."); }
fs::path BuildDir() { return fs::canonical(fs::path(STATIONREG_BINARY).parent_path()); }

TEST(Resources, ExecutablePathIsThisTestProgram) {
  const fs::path exe = stationreg::ExecutablePath();
  ASSERT_TRUE(exe.is_absolute());
  EXPECT_EQ(exe.filename(), "resources_test");
  EXPECT_TRUE(fs::is_regular_file(exe));
}

TEST(Resources, BuildTreeFindsTheSourceResourcesThroughTheMarker) {
  ASSERT_TRUE(fs::is_regular_file(BuildDir() / stationreg::kBuildTreeMarker));
  const std::string dir = stationreg::ResourceDir();
  ASSERT_FALSE(dir.empty());
  EXPECT_EQ(fs::canonical(dir), SourceDir() / "resources");
}

TEST(Resources, ResourceFileReturnsExistingFilesAndNamesMissingOnes) {
  const fs::path settings = stationreg::ResourceFile("settings.json");
  EXPECT_TRUE(fs::is_regular_file(settings));
  std::ifstream in(settings);
  std::stringstream text;
  text << in.rdbuf();
  EXPECT_NE(text.str().find("\"stationreg-settings\""), std::string::npos);
  EXPECT_TRUE(fs::is_regular_file(stationreg::ResourceFile("icons/stationreg.svg")));
  try {
    stationreg::ResourceFile("icons/no-such-icon.svg");
    FAIL() << "a missing resource must throw";
  } catch (const stationreg::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("icons/no-such-icon.svg"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("not found"), std::string::npos) << e.what();
  }
}

TEST(Resources, SampleProjectIsTheBuildsOwnSample) {
  const std::string sample = stationreg::SampleProjectPath();
  ASSERT_FALSE(sample.empty()) << "the build makes sample/site.stationreg.json (target stationreg_sample)";
  EXPECT_EQ(fs::canonical(sample), BuildDir() / "sample" / "site.stationreg.json");
}

TEST(Resources, FontIsAnExistingTrueTypeFileOrNone) {
  const std::string font = stationreg::FontPath();
  if (!font.empty()) {
    EXPECT_TRUE(fs::is_regular_file(font)) << font;
    EXPECT_EQ(fs::path(font).filename(), "DejaVuSans.ttf");
  }
  EXPECT_EQ(stationreg::FontPath("NoSuchFont.ttf"), "");
}

}  // namespace
