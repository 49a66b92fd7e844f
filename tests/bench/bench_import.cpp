// Import of multi-scan files: `import` (every scan read once to check it, one held at a time) of a
// three-scan PTX and of a three-scan E57 holding the same points, each beside the byte copy of the
// same file (the limit a reader cannot beat: the disk and the page cache) and the peak resident
// memory beside one scan's point arrays.
// Then one large structured scan (default 10,000,000 points: positions, intensity, row/column grid)
// written and read as E57, beside the byte copy of the file and our PLY read and write of the same
// points; each step runs in its own process, so its peak resident memory (VmHWM) is its own, printed
// beside the point arrays' size (the read must hold the points once, not a second full copy).
// Run: ninja -C BUILD bench_import && BUILD/bench/bench_import [POINTS_PER_SCAN] [RUNS] [LARGE_SCAN_POINTS]
// (defaults 1000000 points a scan, 3 runs, 10000000; the median is printed; LARGE_SCAN_POINTS 0 skips the
// large scan). Files go to a scratch folder under the system temporary folder and are removed at the end.
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <string>
#include <vector>

#include "core/io/cloud_io.h"
#include "core/io/e57.h"
#include "core/io/scan_files_import.h"
#include "tests/bench/bench_support.h"

namespace {

namespace fs = std::filesystem;
using namespace stationreg;

// A structured scan of a 20 x 15 x 4 m room from its middle: `rows` elevations by `columns` azimuths.
Cloud RoomScan(int rows, int columns, unsigned seed, std::vector<int32_t>* row_index, std::vector<int32_t>* col_index) {
  Cloud c;
  c.Reserve(size_t(rows) * columns, false, true, false);
  for (int col = 0; col < columns; ++col) {
    for (int r = 0; r < rows; ++r) {
      const double az = -M_PI + (col + 0.5) * 2 * M_PI / columns;
      const double el = -1.2 + 2.4 * (r + 0.5) / rows;
      const double d[3] = {std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el)};
      const double lim[3] = {10, 7.5, d[2] < 0 ? 1.6 : 2.4};
      double t = 1e9;
      for (int k = 0; k < 3; ++k)
        if (std::abs(d[k]) > 1e-9) t = std::min(t, lim[k] / std::abs(d[k]));
      c.positions.emplace_back(float(d[0] * t), float(d[1] * t), float(d[2] * t));
      c.intensity.push_back(float(0.3 + 0.5 * std::abs(std::sin(seed + 7 * az + 3 * el))));
      row_index->push_back(r);
      col_index->push_back(col);
    }
  }
  return c;
}

double CopySeconds(const std::string& from, const std::string& to) {
  const auto t0 = std::chrono::steady_clock::now();
  fs::copy_file(from, to, fs::copy_options::overwrite_existing);
  const double s = bench::SecondsSince(t0);
  fs::remove(to);
  return s;
}

// This process's peak resident memory (VmHWM) in MiB; ResetPeak() starts it again from the current size.
double PeakMiB() {
  std::ifstream in("/proc/self/status");
  for (std::string line; std::getline(in, line);)
    if (line.rfind("VmHWM:", 0) == 0) return std::atof(line.c_str() + 6) / 1024.0;
  return bench::PeakRssKiB() / 1024.0;
}
double CurrentMiB() {
  std::ifstream in("/proc/self/status");
  for (std::string line; std::getline(in, line);)
    if (line.rfind("VmRSS:", 0) == 0) return std::atof(line.c_str() + 6) / 1024.0;
  return 0;
}
void ResetPeak() { std::ofstream("/proc/self/clear_refs") << "5"; }

// Runs fn in a child process (its memory is its own) and returns its exit code.
int InChild(const std::function<int()>& fn) {
  std::fflush(stdout);
  const pid_t pid = ::fork();
  if (pid == 0) {
    const int rc = fn();
    std::fflush(stdout);
    std::_Exit(rc);
  }
  int status = 0;
  ::waitpid(pid, &status, 0);
  return WIFEXITED(status) ? WEXITSTATUS(status) : 1;
}

// One large scan: E57 write and read, PLY write and read of the same points, the byte copy.
int LargeScan(long points, const fs::path& dir) {
  const int rows = std::max(2, int(std::sqrt(double(points) / 2)));
  const int columns = std::max(2, int(points / rows));
  const size_t n = size_t(rows) * size_t(columns);
  const std::string e57 = (dir / "large.e57").string(), ply = (dir / "large.ply").string();
  // What the reader returns: positions + intensity in the cloud, row and column indices.
  const double arrays_mb = n * (sizeof(Eigen::Vector3f) + sizeof(float) + 2 * sizeof(int32_t)) / 1048576.0;
  std::printf("\none structured scan of %d x %d = %zu points (positions, intensity, row/column grid: %.1f MiB)\n", rows,
              columns, n, arrays_mb);
  std::printf("%-22s %10s %10s %12s %16s\n", "step", "file MB", "seconds", "MB/s", "peak MiB (+data)");
  auto row = [&](const char* what, const std::string& file, double s, double peak, double base) {
    const double mb = double(fs::file_size(file)) / 1e6;
    std::printf("%-22s %10.1f %10.3f %12.1f %9.1f (+%.1f)\n", what, mb, s, mb / std::max(s, 1e-9), peak, peak - base);
  };
  int rc = InChild([&] {
    std::vector<int32_t> ri, ci;
    ri.reserve(n);
    ci.reserve(n);
    Cloud c = RoomScan(rows, columns, 11u, &ri, &ci);
    const double base = CurrentMiB();
    ResetPeak();
    E57WriteScan scan;
    scan.name = "large";
    scan.cloud = &c;
    scan.row_index = &ri;
    scan.column_index = &ci;
    auto t0 = std::chrono::steady_clock::now();
    WriteE57(e57, {scan}, {});
    const double s = bench::SecondsSince(t0);
    row("E57 write", e57, s, PeakMiB(), base);
    ResetPeak();
    t0 = std::chrono::steady_clock::now();
    WritePly(ply, c);
    row("PLY write (ours)", ply, bench::SecondsSince(t0), PeakMiB(), base);
    return 0;
  });
  if (rc != 0) return rc;
  InChild([&] {
    const double t = CopySeconds(e57, (dir / "copy.bin").string());
    std::printf("%-22s %10.1f %10.3f %12.1f\n", "E57 byte copy", fs::file_size(e57) / 1e6, t,
                fs::file_size(e57) / 1e6 / std::max(t, 1e-9));
    return 0;
  });
  bool once = true;
  rc = InChild([&] {
    const double base = CurrentMiB();
    ResetPeak();
    const auto t0 = std::chrono::steady_clock::now();
    const E57Scan s = ReadE57Scan(e57, 0);
    const double sec = bench::SecondsSince(t0), peak = PeakMiB();
    if (s.cloud.size() != n) {
      std::fprintf(stderr, "E57 read %zu points, wrote %zu\n", s.cloud.size(), n);
      return 1;
    }
    row("E57 read", e57, sec, peak, base);
    // Held once: the peak beyond the process's start within a quarter of the arrays (packet buffers,
    // page cache excluded; a second full copy would add 100%).
    const double extra = (peak - base) / arrays_mb - 1.0;
    std::printf("%-22s peak beyond the returned arrays: %+.1f%% of their size (a second copy would be +100%%)\n", "",
                100.0 * extra);
    return extra < 0.25 ? 0 : 3;
  });
  if (rc == 3) once = false;
  if (rc != 0 && rc != 3) return rc;
  InChild([&] {
    const double base = CurrentMiB();
    ResetPeak();
    const auto t0 = std::chrono::steady_clock::now();
    const Cloud c = ReadPly(ply);
    row("PLY read (ours)", ply, bench::SecondsSince(t0), PeakMiB(), base);
    return c.size() == n ? 0 : 1;
  });
  InChild([&] {
    const double t = CopySeconds(ply, (dir / "copy.bin").string());
    std::printf("%-22s %10.1f %10.3f %12.1f\n", "PLY byte copy", fs::file_size(ply) / 1e6, t,
                fs::file_size(ply) / 1e6 / std::max(t, 1e-9));
    return 0;
  });
  fs::remove(e57);
  fs::remove(ply);
  if (!once) {
    std::fprintf(stderr, "the E57 read held more than the point arrays and a quarter\n");
    return 1;
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  const long per_scan = argc > 1 ? std::atol(argv[1]) : 1000000;
  const int runs = argc > 2 ? std::max(1, std::atoi(argv[2])) : 3;
  const long large = argc > 3 ? std::atol(argv[3]) : 10000000;
  const int rows = std::max(2, int(std::sqrt(double(per_scan) / 2)));
  const int columns = std::max(2, int(per_scan / rows));
  const fs::path dir = fs::temp_directory_path() / ("stationreg-bench-import-" + std::to_string(::getpid()));
  fs::create_directories(dir);
  const std::string ptx = (dir / "job.ptx").string(), e57 = (dir / "job.e57").string();

  std::vector<Cloud> clouds(3);
  std::vector<std::vector<int32_t>> ri(3), ci(3);
  std::vector<E57WriteScan> scans(3);
  {
    std::ofstream o(ptx);
    char line[128];
    for (int s = 0; s < 3; ++s) {
      clouds[s] = RoomScan(rows, columns, unsigned(s), &ri[s], &ci[s]);
      const Mat4 pose = MakeRigid(Mat3::Identity(), Vec3(3.0 * s, -1.0 * s, 0.0));
      o << columns << "\n" << rows << "\n" << pose(0, 3) << " " << pose(1, 3) << " 0\n1 0 0\n0 1 0\n0 0 1\n";
      o << "1 0 0 0\n0 1 0 0\n0 0 1 0\n" << pose(0, 3) << " " << pose(1, 3) << " 0 1\n";
      for (size_t i = 0; i < clouds[s].size(); ++i) {
        const auto& p = clouds[s].positions[i];
        const int n =
            std::snprintf(line, sizeof(line), "%.6f %.6f %.6f %.6f\n", p.x(), p.y(), p.z(), clouds[s].intensity[i]);
        o.write(line, n);
      }
      scans[s].name = "scan" + std::to_string(s);
      scans[s].cloud = &clouds[s];
      scans[s].world_from_station = pose;
      scans[s].row_index = &ri[s];
      scans[s].column_index = &ci[s];
    }
  }
  WriteE57(e57, scans, {});
  const size_t scan_bytes = clouds[0].size() * (sizeof(Eigen::Vector3f) + sizeof(float));
  clouds.clear();
  clouds.shrink_to_fit();
  ri.clear();
  ci.clear();
  // The imports run in a child process, so that its peak resident memory counts the import only
  // (the generated clouds above are freed before it starts).
  const pid_t child = ::fork();
  if (child > 0) {
    int status = 0;
    ::waitpid(child, &status, 0);
    fs::remove(ptx);
    fs::remove(e57);
    int rc = WIFEXITED(status) ? WEXITSTATUS(status) : 1;
    if (rc == 0 && large > 0) rc = LargeScan(large, dir);
    fs::remove_all(dir);
    return rc;
  }
  const long rss_before = bench::PeakRssKiB();

  std::printf("import of a 3-scan file, %d x %d = %ld points a scan, median of %d runs\n", rows, columns,
              long(rows) * columns, runs);
  std::printf("%-6s %12s %12s %14s %12s %10s\n", "format", "file MB", "import s", "byte copy s", "ratio", "MB/s");
  for (const std::string& f : {ptx, e57}) {
    std::vector<double> t_imp, t_copy;
    for (int r = 0; r < runs; ++r) {
      t_copy.push_back(CopySeconds(f, (dir / "copy.bin").string()));
      const auto t0 = std::chrono::steady_clock::now();
      ImportReport rep;
      const Project p = ImportScanFiles({f}, (dir / "p.stationreg.json").string(), &rep);
      t_imp.push_back(bench::SecondsSince(t0));
      if (p.stations.size() != 3) {
        std::fprintf(stderr, "%s: %zu stations imported, expected 3\n", f.c_str(), p.stations.size());
        return 1;
      }
    }
    const double mb = double(fs::file_size(f)) / 1e6;
    const double imp = bench::Median(t_imp), copy = bench::Median(t_copy);
    std::printf("%-6s %12.1f %12.3f %14.3f %11.1fx %10.1f\n", fs::path(f).extension().c_str() + 1, mb, imp, copy,
                imp / std::max(copy, 1e-9), mb / imp);
  }
  const long rss_after = bench::PeakRssKiB();
  std::printf(
      "peak resident memory of the importing process: %.1f MB at its start, %.1f MB after the imports; "
      "one scan's point arrays (positions + intensity): %.1f MB\n",
      rss_before / 1024.0, rss_after / 1024.0, scan_bytes / 1e6);
  return 0;
}
