#pragma once
// Helpers shared by the tests: scratch folders, paths to the test data, running the executable.
#include <string>

namespace stationreg::test {

// A fresh empty folder under the system temporary folder, one per test process; removed after the run when
// every test of the process passed (kept on a failure, or with STATIONREG_KEEP_SCRATCH=1).
std::string ScratchDir(const std::string& name);
// The real shared data folder (../shared/data), or "" when absent.
std::string SharedData(const std::string& sub);
// Runs the stationreg executable with arguments (a shell command line); returns the exit code and
// stores stdout+stderr in *output.
int RunStationreg(const std::string& args, std::string* output = nullptr);

// What `stationreg simulate` is asked for: the stations, the simulator's seed, the points a station and the
// photos a station with their size.
struct SimulatedSiteSpec {
  int stations = 2;
  int seed = 3;
  int points_per_station = 150000;
  int photos = 3;
  int width = 640;
  int height = 480;
};
// The project file of the simulated site `spec` asks for, simulated once per test process (in a scratch
// folder of its own) and reused; a failing simulation fails the test that asked and returns "".
const std::string& SimulatedSite(const SimulatedSiteSpec& spec);

}  // namespace stationreg::test

// Skips the test with a message when the shared data folder `sub` is absent.
#define STATIONREG_REQUIRE_SHARED(sub, var)                    \
  const std::string var = ::stationreg::test::SharedData(sub); \
  if (var.empty()) GTEST_SKIP() << "shared data '" << sub << "' not present; skipping"
