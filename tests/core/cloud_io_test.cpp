#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <random>

#include "core/common/error.h"
#include "core/io/cloud_io.h"
#include "tests/test_support.h"

namespace stationreg {
namespace {

Cloud Sample(bool color, bool intensity, bool normals) {
  Cloud c;
  for (int i = 0; i < 200; ++i) {
    c.positions.emplace_back(0.5f * i, -0.25f * i, 1.0f / (i + 1));
    if (color) c.colors.push_back({uint8_t(i), uint8_t(255 - i), uint8_t(i * 3)});
    if (intensity) c.intensity.push_back(0.1f * i);
    if (normals) c.normals.emplace_back(0, 0, 1);
  }
  return c;
}

void WriteText(const std::string& path, const std::string& text) { std::ofstream(path, std::ios::binary) << text; }

template <typename Fn>
std::string ErrorOf(Fn fn) {
  try {
    fn();
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

#define EXPECT_MESSAGE(msg, part) \
  EXPECT_NE((msg).find(part), std::string::npos) << "expected '" << (part) << "' in: " << (msg)

TEST(CloudIo, PcdRoundTripKeepsEveryAttribute) {
  const std::string dir = test::ScratchDir("pcd");
  const Cloud c = Sample(true, true, true);
  WriteCloudFile(dir + "/c.pcd", c);
  const Cloud r = ReadCloudFile(dir + "/c.pcd");
  ASSERT_EQ(r.size(), c.size());
  EXPECT_EQ(r.positions, c.positions);
  EXPECT_EQ(r.colors, c.colors);
  EXPECT_EQ(r.intensity, c.intensity);
  EXPECT_EQ(r.normals, c.normals);
  WritePcd(dir + "/p.pcd", Sample(false, false, false));
  EXPECT_FALSE(ReadPcd(dir + "/p.pcd").HasColors());
}

TEST(CloudIo, PcdAsciiWithNaNAndBadFiles) {
  const std::string dir = test::ScratchDir("pcd_bad");
  WriteText(dir + "/a.pcd",
            "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n"
            "WIDTH 3\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\nDATA ascii\n1 2 3 9\nnan nan nan 1\n4 5 6 7\n");
  const Cloud c = ReadPcd(dir + "/a.pcd");
  ASSERT_EQ(c.size(), 2u);
  EXPECT_EQ(c.positions[1], Eigen::Vector3f(4, 5, 6));
  EXPECT_EQ(c.intensity[1], 7.0f);
  WriteText(dir + "/junk.pcd", "hello world\n");
  std::string msg = ErrorOf([&] { ReadPcd(dir + "/junk.pcd"); });
  EXPECT_MESSAGE(msg, dir + "/junk.pcd: not a valid PCD file");
  // Binary data cut short.
  WritePcd(dir + "/t.pcd", Sample(true, false, false));
  std::ifstream in(dir + "/t.pcd", std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  WriteText(dir + "/t.pcd", bytes.substr(0, 1000));  // 200 points of 16 bytes need 3200
  msg = ErrorOf([&] { ReadPcd(dir + "/t.pcd"); });
  EXPECT_MESSAGE(msg, dir + "/t.pcd: PCD data is truncated");
  msg = ErrorOf([&] { ReadPcd(dir + "/none.pcd"); });
  EXPECT_MESSAGE(msg, "none.pcd: file not found");
  WriteText(
      dir + "/short.pcd",
      "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 3\nHEIGHT 1\nPOINTS 3\nDATA ascii\n1 2 3\n4 5\n");
  msg = ErrorOf([&] { ReadPcd(dir + "/short.pcd"); });
  EXPECT_MESSAGE(msg, dir + "/short.pcd");
  WriteText(dir + "/hdr.pcd", "VERSION 0.7\nFIELDS x y z\nSIZE 4 4\nTYPE F F F\nWIDTH 3\nPOINTS 3\nDATA binary\n");
  EXPECT_MESSAGE(ErrorOf([&] { ReadPcd(dir + "/hdr.pcd"); }), "hdr.pcd: not a valid PCD file");
  WriteText(dir + "/empty.pcd", "");
  EXPECT_MESSAGE(ErrorOf([&] { ReadPcd(dir + "/empty.pcd"); }), "empty.pcd: file is empty");
}

TEST(CloudIo, XyzRoundTripAndColumnLayouts) {
  const std::string dir = test::ScratchDir("xyz");
  const Cloud c = Sample(true, false, false);
  WriteCloudFile(dir + "/c.xyz", c);
  const Cloud r = ReadCloudFile(dir + "/c.xyz");
  EXPECT_EQ(r.positions, c.positions);
  EXPECT_EQ(r.colors, c.colors);
  WriteText(dir + "/m.txt", "# a comment\n\n1 2 3\n4,5,6\n  7\t8 9  # trailing\n");
  const Cloud m = ReadCloudFile(dir + "/m.txt");
  ASSERT_EQ(m.size(), 3u);
  EXPECT_EQ(m.positions[2], Eigen::Vector3f(7, 8, 9));
  EXPECT_FALSE(m.HasColors());
  WriteText(dir + "/i.xyz", "1 2 3 0.5\n4 5 6 0.25\n");
  EXPECT_EQ(ReadXyz(dir + "/i.xyz").intensity, (std::vector<float>{0.5f, 0.25f}));
  WriteText(dir + "/n.xyz", "1 2 3\nnan 0 0\n4 5 inf\n7 8 9\n");
  EXPECT_EQ(ReadXyz(dir + "/n.xyz").size(), 2u);
}

TEST(CloudIo, XyzErrorsNameFileAndLine) {
  const std::string dir = test::ScratchDir("xyz_bad");
  WriteText(dir + "/a.xyz", "1 2 3\n4 5 six\n");
  EXPECT_MESSAGE(ErrorOf([&] { ReadXyz(dir + "/a.xyz"); }), dir + "/a.xyz: line 2: 'six' is not a number (column 3)");
  WriteText(dir + "/b.xyz", "1 2 3\n4 5 6\n7 8\n");
  EXPECT_MESSAGE(ErrorOf([&] { ReadXyz(dir + "/b.xyz"); }),
                 "b.xyz: line 3: has 2 columns but the first data line has 3");
  WriteText(dir + "/c.xyz", "1 2\n");
  EXPECT_MESSAGE(ErrorOf([&] { ReadXyz(dir + "/c.xyz"); }), "c.xyz: line 1: expected 'x y z [r g b]'");
  WriteText(dir + "/d.xyz", "1 2 3 10 20 300\n");
  EXPECT_MESSAGE(ErrorOf([&] { ReadXyz(dir + "/d.xyz"); }), "d.xyz: line 1: colour value '300' is outside 0-255");
  EXPECT_MESSAGE(ErrorOf([&] { ReadXyz(dir + "/none.xyz"); }), "none.xyz: file not found");
  EXPECT_TRUE(ReadXyz((WriteText(dir + "/e.xyz", "# nothing\n"), dir + "/e.xyz")).empty());
}

TEST(CloudIo, RawLineScanFollowsEquationOnePerLine) {
  const std::string dir = test::ScratchDir("raw");
  HybridScanner s;
  s.id = "hybrid";
  s.lines = {{0.85, 0.12, 0.20}, {1.0, 0.0, 0.5}};
  WriteText(dir + "/r.csv",
            "line,theta1,theta3,r4,intensity\n0,0,0,5,0.7\n1,1.5707963267948966,0.5235987755982988,4,0.2\n"
            "0,0.3,0.1,0,0.9\n0,0.3,0.1,-1,0.9\n0,0.3,0.1,nan,0.9\n");
  const Cloud c = ReadRawLineScan(dir + "/r.csv", s);
  ASSERT_EQ(c.size(), 2u);  // rows with no return are skipped
  EXPECT_NEAR(c.positions[0].x(), 5.2f, 1e-6);
  EXPECT_NEAR(c.positions[0].y(), -0.12f, 1e-6);
  EXPECT_NEAR(c.positions[0].z(), 0.85f, 1e-6);
  EXPECT_NEAR(c.positions[1].x(), 0.0f, 1e-6);
  EXPECT_NEAR(c.positions[1].y(), 0.5f + 4 * std::sqrt(3.0f) / 2, 1e-5);
  EXPECT_NEAR(c.positions[1].z(), 1.0f + 2.0f, 1e-6);
  ASSERT_TRUE(c.HasIntensity());
  EXPECT_FLOAT_EQ(c.intensity[1], 0.2f);
  WriteText(dir + "/n.csv", "line, theta1, theta3, r4\n0, 0, 0, 1\n");
  EXPECT_FALSE(ReadRawLineScan(dir + "/n.csv", s).HasIntensity());
}

TEST(CloudIo, RawLineScanErrorsNameFileAndLine) {
  const std::string dir = test::ScratchDir("raw_bad");
  HybridScanner s;
  s.id = "hybrid";
  s.lines = {{0.85, 0.12, 0.20}};
  WriteText(dir + "/a.csv", "x,y,z\n1,2,3\n");
  EXPECT_MESSAGE(ErrorOf([&] { ReadRawLineScan(dir + "/a.csv", s); }),
                 dir + "/a.csv: line 1: expected the header 'line,theta1,theta3,r4[,intensity]'");
  WriteText(dir + "/b.csv", "line,theta1,theta3,r4\n0,0,0,1\n0,0,abc,1\n");
  EXPECT_MESSAGE(ErrorOf([&] { ReadRawLineScan(dir + "/b.csv", s); }), "b.csv: line 3: theta3 'abc' is not a number");
  WriteText(dir + "/c.csv", "line,theta1,theta3,r4\n3,0,0,1\n");
  EXPECT_MESSAGE(ErrorOf([&] { ReadRawLineScan(dir + "/c.csv", s); }),
                 "c.csv: line 2: line '3' is not a line of scanner 'hybrid'");
  WriteText(dir + "/d.csv", "line,theta1,theta3,r4\n0,0,0\n");
  EXPECT_MESSAGE(ErrorOf([&] { ReadRawLineScan(dir + "/d.csv", s); }),
                 "d.csv: line 2: expected 4 comma-separated values");
  WriteText(dir + "/e.csv", "");
  EXPECT_MESSAGE(ErrorOf([&] { ReadRawLineScan(dir + "/e.csv", s); }), "e.csv: empty raw scan");
}

TEST(CloudIo, DepthImageBackProjectsLikeTheCamera) {
  const std::string dir = test::ScratchDir("depth");
  PinholeCamera cam;
  cam.id = "d";
  cam.width = 8;
  cam.height = 6;
  cam.fx = cam.fy = 10;
  cam.cx = 3.5;
  cam.cy = 2.5;
  cv::Mat d(6, 8, CV_16UC1, cv::Scalar(2000));
  d.at<uint16_t>(0, 0) = 0;
  d.at<uint16_t>(0, 1) = 65535;
  d.at<uint16_t>(5, 7) = 9000;  // beyond max_depth
  cv::imwrite(dir + "/d.png", d);
  Cloud c = ReadDepthImage(dir + "/d.png", cam, 1000, 5.0);
  ASSERT_EQ(c.size(), 48u - 3u);
  // Pixel (2, 0) is the first valid one: z = 2, x = (2 - 3.5) * 2 / 10, y = (0 - 2.5) * 2 / 10.
  EXPECT_NEAR(c.positions[0].x(), -0.3f, 1e-6);
  EXPECT_NEAR(c.positions[0].y(), -0.5f, 1e-6);
  EXPECT_NEAR(c.positions[0].z(), 2.0f, 1e-6);
  EXPECT_EQ(ReadDepthImage(dir + "/d.png", cam, 1000, 0).size(), 48u - 2u);
  // With distortion every point projects back onto its pixel.
  cam.distortion = {-0.3, 0.1, 0.01, -0.01, 0};
  c = ReadDepthImage(dir + "/d.png", cam, 1000, 5.0);
  ASSERT_EQ(c.size(), 45u);
  size_t i = 0;
  for (int v = 0; v < 6; ++v) {
    for (int u = 0; u < 8; ++u) {
      const uint16_t raw = d.at<uint16_t>(v, u);
      if (raw == 0 || raw == 65535 || raw > 5000) continue;
      Eigen::Vector2d px;
      ASSERT_TRUE(cam.Project(c.positions[i].cast<double>(), &px));
      EXPECT_NEAR(px.x(), u, 1e-4);
      EXPECT_NEAR(px.y(), v, 1e-4);
      ++i;
    }
  }
}

TEST(CloudIo, DepthImageErrors) {
  const std::string dir = test::ScratchDir("depth_bad");
  PinholeCamera cam;
  cam.id = "d";
  cam.width = 8;
  cam.height = 6;
  cam.fx = cam.fy = 10;
  cam.cx = 3.5;
  cam.cy = 2.5;
  cv::imwrite(dir + "/small.png", cv::Mat(5, 8, CV_16UC1, cv::Scalar(1000)));
  EXPECT_MESSAGE(ErrorOf([&] { ReadDepthImage(dir + "/small.png", cam, 1000, 0); }),
                 dir + "/small.png: depth image is 8x5 but camera 'd' is 8x6");
  cv::imwrite(dir + "/rgb.png", cv::Mat(6, 8, CV_8UC3, cv::Scalar(1, 2, 3)));
  EXPECT_MESSAGE(ErrorOf([&] { ReadDepthImage(dir + "/rgb.png", cam, 1000, 0); }),
                 "rgb.png: a depth image must be single-channel 16-bit");
  WriteText(dir + "/bad.png", "\x89PNG\r\n\x1a\n garbage");
  EXPECT_MESSAGE(ErrorOf([&] { ReadDepthImage(dir + "/bad.png", cam, 1000, 0); }), "bad.png: damaged PNG header");
  EXPECT_MESSAGE(ErrorOf([&] { ReadDepthImage(dir + "/none.png", cam, 1000, 0); }), "none.png: file not found");
  EXPECT_MESSAGE(ErrorOf([&] { ReadDepthImage(dir + "/small.png", cam, 0, 0); }), "depth_scale must be positive");
}

TEST(CloudIo, DispatchByExtension) {
  const std::string dir = test::ScratchDir("dispatch");
  const Cloud c = Sample(true, false, false);
  for (const char* ext : {".ply", ".PLY", ".pcd", ".xyz", ".txt"}) {
    const std::string path = dir + "/c" + ext;
    WriteCloudFile(path, c);
    EXPECT_EQ(ReadCloudFile(path).positions, c.positions) << ext;
  }
  EXPECT_MESSAGE(ErrorOf([&] { ReadCloudFile(dir + "/c.obj"); }), "c.obj: unknown cloud format '.obj'");
  EXPECT_MESSAGE(ErrorOf([&] { WriteCloudFile(dir + "/c.obj", c); }), "c.obj: cannot write cloud format '.obj'");
  EXPECT_MESSAGE(ErrorOf([&] { WriteCloudFile(dir + "/no/such/dir/c.ply", c); }), "no/such/dir/c.ply: cannot write");
}

// The reader's own number parsing (plain decimals, eight digits at a time where it can) gives the values
// std::from_chars gives: a file of plain numbers reads the same, bit for bit, as the same numbers with an
// exponent (which take from_chars), over short and long digit runs, up to 19 digits and beyond.
TEST(CloudIo, RawLineScanPlainNumbersReadAsFromChars) {
  const std::string dir = test::ScratchDir("raw_plain");
  HybridScanner s;
  s.id = "hybrid";
  s.lines = {{0.85, 0.12, 0.20}, {1.0, 0.0, 0.5}};
  std::mt19937_64 rng(7);
  auto digits = [&](int count) {
    std::string d;
    for (int k = 0; k < count; ++k) d += char('0' + rng() % 10);
    return d;
  };
  // A plain decimal: a sign, 0-3 integer digits (at least one digit in all), 0-22 decimals.
  auto plain = [&](bool positive) {
    std::string t = (!positive && rng() % 2) ? "-" : "";
    const int whole = int(rng() % 4), decimals = int(rng() % 23);
    t += whole == 0 && decimals == 0 ? "1" : digits(whole);
    if (decimals > 0) t += (whole == 0 ? "0." : ".") + digits(decimals);
    return t;
  };
  std::string a = "line,theta1,theta3,r4,intensity\n", b = a;
  const int rows = 20000;
  for (int i = 0; i < rows; ++i) {
    const std::string f[5] = {std::to_string(i % 2), plain(false), plain(false), plain(true), plain(false)};
    for (int k = 0; k < 5; ++k) {
      a += f[k] + (k < 4 ? "," : "\n");
      b += f[k] + (k == 0 ? "" : "e0") + (k < 4 ? "," : "\n");
    }
  }
  WriteText(dir + "/a.csv", a);
  WriteText(dir + "/b.csv", b);
  const Cloud ca = ReadRawLineScan(dir + "/a.csv", s), cb = ReadRawLineScan(dir + "/b.csv", s);
  ASSERT_EQ(ca.size(), cb.size());
  EXPECT_GT(ca.size(), size_t(rows) * 9 / 10);
  for (size_t i = 0; i < ca.size(); ++i) {
    ASSERT_EQ(ca.positions[i], cb.positions[i]) << "row " << i;
    ASSERT_EQ(ca.intensity[i], cb.intensity[i]) << "row " << i;
  }
}

TEST(CloudIo, RawLineScanOfManyRowsKeepsTheirOrderAndLineNumbers) {
  const std::string dir = test::ScratchDir("raw_many");
  HybridScanner s;
  s.id = "hybrid";
  s.lines = {{0.85, 0.12, 0.20}, {1.0, 0.0, 0.5}};
  // Enough rows for the reader's parallel parts; every row a different point.
  const int rows = 200000;
  std::string text = "line,theta1,theta3,r4,intensity\n";
  for (int i = 0; i < rows; ++i) {
    text += std::to_string(i % 2) + "," + std::to_string(0.001 * (i / 7)) + "," + std::to_string(0.01 * (i % 97)) +
            "," + std::to_string(1.0 + 0.0001 * i) + "," + std::to_string(i % 255) + "\n";
  }
  WriteText(dir + "/m.csv", text);
  const Cloud c = ReadRawLineScan(dir + "/m.csv", s);
  ASSERT_EQ(c.size(), static_cast<size_t>(rows));
  for (int i = 0; i < rows; i += 997) {
    const Eigen::Vector3d p = s.Point(i % 2, 0.001 * (i / 7), 0.01 * (i % 97), 1.0 + 0.0001 * i);
    ASSERT_LT((c.positions[i].cast<double>() - p).norm(), 1e-5) << "row " << i;
    ASSERT_EQ(c.intensity[i], static_cast<float>(i % 255)) << "row " << i;
  }
  // An error deep in the file names its own line.
  const size_t at = text.find('\n', text.size() * 3 / 4) + 1;
  text.insert(at, "0,0,0\n");
  const size_t line = static_cast<size_t>(std::count(text.begin(), text.begin() + at, '\n')) + 1;
  WriteText(dir + "/bad.csv", text);
  EXPECT_MESSAGE(ErrorOf([&] { ReadRawLineScan(dir + "/bad.csv", s); }),
                 "bad.csv: line " + std::to_string(line) + ": expected 5 comma-separated values, found 3");
}

}  // namespace
}  // namespace stationreg
