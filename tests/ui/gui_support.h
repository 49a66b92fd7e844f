#pragma once
// What the window's end-to-end tests share: the display they need, the small simulated site they run on
// and their script files.
#include <gtest/gtest.h>

#include <cstdlib>
#include <fstream>
#include <string>

#include "tests/test_support.h"

#define REQUIRE_DISPLAY()                                  \
  if (!std::getenv("DISPLAY") || !*std::getenv("DISPLAY")) \
  GTEST_SKIP() << "no X display (DISPLAY unset): run the ui tests under xvfb-run -a ctest"

namespace stationreg::test {

// A small simulated site (two stations with photos; the simulator moves a vehicle and a container, adds
// people and materials between them), made once per test process.
inline const std::string& SmallSimulatedSite() {
  static std::string project;
  if (project.empty()) {
    const std::string dir = ScratchDir("gui_site");
    std::string out;
    const int rc = RunStationreg("simulate --out " + dir +
                                     " --stations 2 --seed 3 --points-per-station 150000 "
                                     "--photos 3 --width 640 --height 480 --quiet",
                                 &out);
    if (rc != 0) ADD_FAILURE() << "simulate failed: " << out;
    project = dir + "/site.stationreg.json";
  }
  return project;
}

// `text` written as the script file `name` (in a scratch folder of the test process).
inline std::string WriteScript(const std::string& name, const std::string& text) {
  static const std::string dir = ScratchDir("gui_scripts");
  const std::string path = dir + "/" + name;
  std::ofstream(path) << text;
  return path;
}

}  // namespace stationreg::test
