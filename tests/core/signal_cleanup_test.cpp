// A signal mid-export removes the temporary file of the write in progress and ends the process by
// that signal (the earlier output, if any, stays as it was).
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <thread>

#include "core/common/atomic_file.h"
#include "core/io/cloud_io.h"
#include "tests/test_support.h"

namespace stationreg {
namespace {

namespace fs = std::filesystem;

bool HasTemp(const std::string& dir, const std::string& prefix) {
  for (const auto& e : fs::directory_iterator(dir))
    if (e.path().filename().string().rfind(prefix, 0) == 0) return true;
  return false;
}

TEST(SignalCleanup, RegistryRemovesTemporaryFilesInProgress) {
  const std::string dir = test::ScratchDir("signal_registry");
  const std::string tmp = dir + "/.x.tmp1";
  std::ofstream(tmp) << "partial";
  {
    const TempFileInProgress in_progress(tmp);
    EXPECT_EQ(RemoveTempFilesInProgress(), 1);
    EXPECT_FALSE(fs::exists(tmp));
  }
  std::ofstream(tmp) << "partial";
  EXPECT_EQ(RemoveTempFilesInProgress(), 0);  // no longer listed once the write is over
  EXPECT_TRUE(fs::exists(tmp));
}

TEST(SignalCleanup, ASignalMidExportLeavesNoTemporaryFile) {
  const std::string dir = test::ScratchDir("signal_export");
  Cloud c;
  const int n = 3000000;
  c.positions.reserve(n);
  for (int i = 0; i < n; ++i)
    c.positions.emplace_back(0.001f * (i % 1000), 0.001f * (i / 1000 % 1000), 0.001f * (i / 1000000));
  WritePly(dir + "/a.ply", c);
  std::ofstream(dir + "/p.stationreg.json") << R"({"format": "stationreg-project", "version": 1, "stations": [
      {"id": "A", "cloud": {"path": "a.ply"}}, {"id": "B", "cloud": {"path": "a.ply"}}, {"id": "C", "cloud": {"path": "a.ply"}}]})";
  std::ofstream(dir + "/r.json") << R"({"format": "stationreg-result", "version": 1, "stations": {
      "A": {"status": "reference", "world_from_station": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]},
      "B": {"status": "registered", "world_from_station": [1,0,0,5, 0,1,0,0, 0,0,1,0, 0,0,0,1]},
      "C": {"status": "registered", "world_from_station": [1,0,0,9, 0,1,0,0, 0,0,1,0, 0,0,0,1]}}, "pairs": []})";
  std::ofstream(dir + "/out.ply") << "earlier output";
  for (int sig : {SIGTERM, SIGINT, SIGHUP}) {
    const pid_t pid = ::fork();
    ASSERT_GE(pid, 0);
    if (pid == 0) {
      // The export's own handlers, whatever this test inherited: a signal ignored at start (nohup, a
      // background job) stays ignored by design.
      for (int s : {SIGTERM, SIGINT, SIGHUP}) ::signal(s, SIG_DFL);
      const std::string project = dir + "/p.stationreg.json", result = dir + "/r.json", out = dir + "/out.ply";
      ::execl(STATIONREG_BINARY, STATIONREG_BINARY, "export", project.c_str(), result.c_str(), "--out", out.c_str(),
              "--quiet", static_cast<char*>(nullptr));
      ::_exit(127);
    }
    // Wait for the write in progress, then interrupt it.
    const auto t0 = std::chrono::steady_clock::now();
    bool seen = false;
    while (std::chrono::steady_clock::now() - t0 < std::chrono::seconds(120)) {
      if (HasTemp(dir, ".out.ply.tmp")) {
        seen = true;
        break;
      }
      int st;
      if (::waitpid(pid, &st, WNOHANG) == pid) FAIL() << "export ended before it could be interrupted";
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
    ASSERT_TRUE(seen) << "no temporary file appeared";
    ASSERT_EQ(::kill(pid, sig), 0);
    int status = 0;
    ASSERT_EQ(::waitpid(pid, &status, 0), pid);
    EXPECT_TRUE(WIFSIGNALED(status)) << "signal " << sig << ": status " << status;
    if (WIFSIGNALED(status)) EXPECT_EQ(WTERMSIG(status), sig);
    EXPECT_FALSE(HasTemp(dir, ".out.ply.tmp")) << "signal " << sig;
    std::ifstream in(dir + "/out.ply");
    std::string earlier;
    std::getline(in, earlier);
    EXPECT_EQ(earlier, "earlier output") << "signal " << sig;
  }
}

}  // namespace
}  // namespace stationreg
