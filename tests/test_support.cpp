#include "tests/test_support.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <sys/wait.h>
#include <array>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <map>

namespace stationreg::test {
namespace {

std::filesystem::path ProcessScratchRoot() {
  return std::filesystem::temp_directory_path() / ("stationreg-test-" + std::to_string(::getpid()));
}

// The process's scratch folders go when every test in it passed; a failure keeps them for a look, and so does
// STATIONREG_KEEP_SCRATCH=1.
class ScratchCleanup : public ::testing::Environment {
 public:
  void TearDown() override {
    const char* keep = std::getenv("STATIONREG_KEEP_SCRATCH");
    if (keep && *keep && std::string(keep) != "0") return;
    if (!::testing::UnitTest::GetInstance()->Passed()) return;
    std::error_code ec;
    std::filesystem::remove_all(ProcessScratchRoot(), ec);
  }
};

::testing::Environment* const scratch_cleanup = ::testing::AddGlobalTestEnvironment(new ScratchCleanup);

}  // namespace

std::string ScratchDir(const std::string& name) {
  namespace fs = std::filesystem;
  fs::path p = ProcessScratchRoot() / name;
  fs::remove_all(p);
  fs::create_directories(p);
  return p.string();
}

std::string SharedData(const std::string& sub) {
  namespace fs = std::filesystem;
  fs::path p = fs::path(STATIONREG_SHARED_DATA) / sub;
  return fs::exists(p) ? p.string() : std::string();
}

int RunStationreg(const std::string& args, std::string* output) {
  const std::string cmd = std::string("'") + STATIONREG_BINARY + "' " + args + " 2>&1";
  FILE* pipe = ::popen(cmd.c_str(), "r");
  if (!pipe) return -1;
  std::string out;
  std::array<char, 4096> buf;
  size_t n;
  while ((n = std::fread(buf.data(), 1, buf.size(), pipe)) > 0) out.append(buf.data(), n);
  const int status = ::pclose(pipe);
  if (output) *output = out;
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

const std::string& SimulatedSite(const SimulatedSiteSpec& spec) {
  static std::map<std::string, std::string> projects;
  const std::string args = " --stations " + std::to_string(spec.stations) + " --seed " + std::to_string(spec.seed) +
                           " --points-per-station " + std::to_string(spec.points_per_station) + " --photos " +
                           std::to_string(spec.photos) + " --width " + std::to_string(spec.width) + " --height " +
                           std::to_string(spec.height);
  std::string& project = projects[args];
  if (project.empty()) {
    // A short folder name: the window's tests show the project's path on screen.
    const std::string dir = ScratchDir("site" + std::to_string(projects.size()));
    std::string out;
    if (RunStationreg("simulate --out " + dir + args + " --quiet", &out) != 0) {
      ADD_FAILURE() << "simulate" << args << " failed: " << out;
      static const std::string none;
      return none;
    }
    project = dir + "/site.stationreg.json";
  }
  return project;
}

}  // namespace stationreg::test
