// An E57 file over 4 GiB written by our writer and read back by our reader: scans and an image that start
// past 2^32 bytes come back point for point. Needs about 5 GB of free disk beside the scratch folder and
// skips, saying so, when it is not there.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <iostream>
#include <string>
#include <vector>

#include "core/io/e57.h"
#include "tests/test_support.h"

namespace stationreg {
namespace {

namespace fs = std::filesystem;

constexpr int kScans = 11;
constexpr size_t kPoints = 15'000'000;  // a scan: 15M points of 3 doubles, 8-bit colour, float intensity
constexpr uint64_t kFourGiB = uint64_t(1) << 32;

// The k-th point of scan s: coordinates on a 1 cm lattice (exact in single precision), colour and
// intensity from the index, so every value read back can be checked.
Eigen::Vector3f PointOf(int s, size_t k) {
  return Eigen::Vector3f(float(k % 1000) * 0.01f + float(s), float((k / 1000) % 1000) * 0.01f,
                         float(k / 1000000) * 0.01f);
}
Rgb ColourOf(int s, size_t k) { return Rgb{uint8_t(k), uint8_t(k >> 8), uint8_t(s * 17)}; }
float IntensityOf(size_t k) { return float(k % 4096) / 4095.0f; }

Cloud ScanCloud(int s) {
  Cloud c;
  c.positions.resize(kPoints);
  c.colors.resize(kPoints);
  c.intensity.resize(kPoints);
  for (size_t k = 0; k < kPoints; ++k) {
    c.positions[k] = PointOf(s, k);
    c.colors[k] = ColourOf(s, k);
    c.intensity[k] = IntensityOf(k);
  }
  return c;
}

TEST(E57Large, AFileOverFourGibibytesReadsBackPastTheBoundary) {
  const std::string dir = test::ScratchDir("e57_over_4gb");
  const uint64_t need = uint64_t(kScans) * kPoints * 31 + (uint64_t(1) << 30);
  const fs::space_info space = fs::space(dir);
  if (space.available < 2 * need) {
    fs::remove_all(dir);
    GTEST_SKIP() << "needs " << (2 * need >> 20) << " MiB free in " << dir << " (a file and its temporary copy), has "
                 << (space.available >> 20) << " MiB";
  }
  const std::string path = dir + "/large.e57";
  std::vector<uint8_t> png = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  for (int i = 0; i < 1000; ++i) png.push_back(uint8_t(i * 7));
  E57WriteImage image;
  image.name = "after the boundary";
  image.associated_scan_name = "scan 10";
  image.camera.kind = E57ImageInfo::Kind::kVisualReferenceOnly;
  image.camera.width = 10;
  image.camera.height = 10;
  image.camera.blob_format = "png";
  image.blob = png;

  const auto t0 = std::chrono::steady_clock::now();
  {
    Cloud held;
    std::vector<std::string> names(kScans);
    WriteE57(path, kScans,
             [&](int s) {
               held = ScanCloud(s);
               names[size_t(s)] = "scan " + std::to_string(s);
               E57WriteScan w;
               w.name = names[size_t(s)];
               w.cloud = &held;
               w.world_from_station(0, 3) = 100.0 * s;
               return w;
             },
             {image});
  }
  const double write_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const uint64_t size = fs::file_size(path);
  ASSERT_GT(size, kFourGiB + (uint64_t(1) << 28)) << "the file does not reach past 4 GiB";
  std::cout << "wrote " << (size >> 20) << " MiB in " << write_s << " s\n";

  const E57Summary sum = InspectE57(path);
  ASSERT_EQ(sum.scans.size(), size_t(kScans));
  for (int s = 0; s < kScans; ++s) {
    EXPECT_EQ(sum.scans[size_t(s)].points, kPoints) << s;
    ASSERT_TRUE(sum.scans[size_t(s)].world_from_station) << s;
    EXPECT_EQ((*sum.scans[size_t(s)].world_from_station)(0, 3), 100.0 * s) << s;
  }
  ASSERT_EQ(sum.images.size(), 1u);
  EXPECT_EQ(ReadE57ImageBlob(path, 0), png);
  EXPECT_EQ(sum.images[0].associated_scan_guid, sum.scans[kScans - 1].guid);

  // The scan that straddles 4 GiB and the last one, wholly past it: every point, colour and intensity.
  const auto t1 = std::chrono::steady_clock::now();
  for (int s : {kScans - 2, kScans - 1}) {
    const E57Scan scan = ReadE57Scan(path, s);
    ASSERT_EQ(scan.cloud.size(), kPoints) << s;
    ASSERT_TRUE(scan.cloud.HasColors()) << s;
    ASSERT_EQ(scan.cloud.intensity.size(), kPoints) << s;
    EXPECT_EQ(scan.cloud.shift, Vec3::Zero()) << s;
    size_t wrong = 0;
    for (size_t k = 0; k < kPoints; ++k) {
      const Rgb c = ColourOf(s, k);
      if (scan.cloud.positions[k] != PointOf(s, k) || scan.cloud.colors[k] != c ||
          std::abs(scan.cloud.intensity[k] - IntensityOf(k)) > 1e-6f) {
        if (wrong++ < 3) ADD_FAILURE() << "scan " << s << " point " << k << " differs";
      }
    }
    EXPECT_EQ(wrong, 0u) << s;
  }
  const double read_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t1).count();
  std::cout << "read " << 2 * kPoints << " points past the boundary in " << read_s << " s\n";
  fs::remove_all(dir);
}

}  // namespace
}  // namespace stationreg
