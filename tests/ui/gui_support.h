#pragma once
// What the window's end-to-end tests share: the display they need, the small simulated site they run on,
// what the core computes for it (to compare the window with) and their script files.
#include <gtest/gtest.h>

#include <cstdlib>
#include <fstream>
#include <memory>
#include <string>
#include <vector>

#include "core/io/project_io.h"
#include "core/pipeline/pipeline.h"
#include "core/registration/planes.h"
#include "tests/test_support.h"

#define REQUIRE_DISPLAY()                                  \
  if (!std::getenv("DISPLAY") || !*std::getenv("DISPLAY")) \
  GTEST_SKIP() << "no X display (DISPLAY unset): run the ui tests under xvfb-run -a ctest"

namespace stationreg::test {

// A small simulated site (two stations with photos; the simulator moves a vehicle and a container, adds
// people and materials between them), made once per test process.
inline const std::string& SmallSimulatedSite() { return SimulatedSite({}); }

// A session on `project` with its first two stations prepared as the window prepares them (default options):
// what the window will compute, from the same core code.
inline std::unique_ptr<Session> PreparedPairSession(const std::string& project) {
  auto session = std::make_unique<Session>(LoadProject(project));
  const PipelineOptions options;
  session->PrepareStationFor(0, options, false, true);
  session->PrepareStationFor(1, options, false, true);
  return session;
}

// The largest plane facing up (the ground the scanner stands on), or null.
inline const Plane* LargestUpPlane(const std::vector<Plane>& planes) {
  const Plane* best = nullptr;
  for (const auto& p : planes)
    if (p.normal.z() > 0.95 && (!best || p.inliers.size() > best->inliers.size())) best = &p;
  return best;
}

// Whether no point of `cloud` stands over `p` (within 0.3 m horizontally, 5 cm higher): the top view shows it.
inline bool OpenToTheSky(const Cloud& cloud, const Eigen::Vector3d& p) {
  for (const auto& q : cloud.positions)
    if ((q.head<2>().cast<double>() - p.head<2>()).norm() < 0.3 && q.z() > p.z() + 0.05) return false;
  return true;
}

// `text` written as the script file `name` (in a scratch folder of the test process).
inline std::string WriteScript(const std::string& name, const std::string& text) {
  static const std::string dir = ScratchDir("gui_scripts");
  const std::string path = dir + "/" + name;
  std::ofstream(path) << text;
  return path;
}

}  // namespace stationreg::test
