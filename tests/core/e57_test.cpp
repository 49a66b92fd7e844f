// E57 writer -> reader round trips for every field encoding, and broken files made from good bytes.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <random>

#include "core/common/error.h"
#include "core/io/e57.h"
#include "core/io/e57_file.h"
#include "tests/test_support.h"

namespace stationreg {
namespace {

std::vector<uint8_t> ReadBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::vector<uint8_t>(std::istreambuf_iterator<char>(in), {});
}
void WriteBytes(const std::string& path, const std::vector<uint8_t>& b) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(reinterpret_cast<const char*>(b.data()), static_cast<std::streamsize>(b.size()));
}

// The logical byte stream of a file (page data without CRCs) and back, with fresh CRCs.
std::vector<uint8_t> Logical(const std::vector<uint8_t>& phys) {
  std::vector<uint8_t> out;
  for (size_t p = 0; p + 1024 <= phys.size(); p += 1024)
    out.insert(out.end(), phys.begin() + p, phys.begin() + p + 1020);
  return out;
}
std::vector<uint8_t> Physical(std::vector<uint8_t> logical) {
  const uint64_t pages = (logical.size() + 1019) / 1020;
  logical.resize(pages * 1020, 0);
  const uint64_t len = pages * 1024;
  std::memcpy(logical.data() + 16, &len, 8);
  std::vector<uint8_t> out;
  for (uint64_t p = 0; p < pages; ++p) {
    const uint8_t* d = logical.data() + p * 1020;
    out.insert(out.end(), d, d + 1020);
    const uint32_t crc = e57::Crc32c(d, 1020);
    const uint8_t be[4] = {uint8_t(crc >> 24), uint8_t(crc >> 16), uint8_t(crc >> 8), uint8_t(crc)};
    out.insert(out.end(), be, be + 4);
  }
  return out;
}
uint64_t U64(const std::vector<uint8_t>& b, size_t at) {
  uint64_t v;
  std::memcpy(&v, b.data() + at, 8);
  return v;
}
// The XML of a file and a copy of the file with the XML replaced.
std::string XmlOf(const std::vector<uint8_t>& phys) {
  const auto l = Logical(phys);
  const uint64_t at = e57::LogicalFromPhysical(U64(l, 24)), len = U64(l, 32);
  return std::string(l.begin() + at, l.begin() + at + len);
}
std::vector<uint8_t> WithXml(const std::vector<uint8_t>& phys, const std::string& xml) {
  auto l = Logical(phys);
  const uint64_t at = e57::LogicalFromPhysical(U64(l, 24));
  l.resize(at);
  l.insert(l.end(), xml.begin(), xml.end());
  const uint64_t len = xml.size();
  std::memcpy(l.data() + 32, &len, 8);
  return Physical(l);
}
std::string Replace(std::string s, const std::string& from, const std::string& to) {
  const size_t k = s.find(from);
  EXPECT_NE(k, std::string::npos) << from;
  if (k != std::string::npos) s.replace(k, from.size(), to);
  return s;
}

Cloud Grid(int rows, int cols, std::vector<int32_t>* ri, std::vector<int32_t>* ci, bool colour = true,
           bool intensity = true) {
  Cloud c;
  for (int r = 0; r < rows; ++r)
    for (int k = 0; k < cols; ++k) {
      const double az = -1.0 + 2.0 * k / cols, el = -0.5 + 1.0 * r / rows,
                   range = 3.0 + 0.25 * std::sin(r * 0.3 + k * 0.1);
      c.positions.emplace_back(float(range * std::cos(el) * std::cos(az)), float(range * std::cos(el) * std::sin(az)),
                               float(range * std::sin(el)));
      if (colour) c.colors.push_back({uint8_t(r * 7), uint8_t(k * 3), uint8_t((r + k) % 256)});
      if (intensity) c.intensity.push_back(float((r * cols + k) % 1000) / 999.0f);
      if (ri) ri->push_back(r);
      if (ci) ci->push_back(k);
    }
  return c;
}

Mat4 SomePose(double angle, const Eigen::Vector3d& t) {
  Mat4 m = Mat4::Identity();
  m.topLeftCorner<3, 3>() = Eigen::AngleAxisd(angle, Eigen::Vector3d(0.2, -0.3, 1).normalized()).toRotationMatrix();
  m.topRightCorner<3, 1>() = t;
  return m;
}

std::vector<uint8_t> TinyJpeg() {
  // SOI, a comment, EOI: the reader returns the bytes as they are.
  return {0xFF, 0xD8, 0xFF, 0xFE, 0x00, 0x06, 'e', '5', '7', '!', 0xFF, 0xD9};
}

class E57RoundTrip : public ::testing::Test {
 protected:
  std::string dir = test::ScratchDir("e57");
};

TEST_F(E57RoundTrip, EveryCoordinateEncodingKeepsPointsColourIntensityGridAndPose) {
  std::vector<int32_t> ri, ci;
  const Cloud c = Grid(40, 70, &ri, &ci);
  const Mat4 pose = SomePose(0.7, {12.5, -3.25, 1.5});
  struct Case {
    const char* name;
    E57WriteOptions o;
    double tol;
  };
  std::vector<Case> cases(5);
  cases[0] = {"double", {}, 1e-6};
  cases[1].name = "single";
  cases[1].o.coordinates = E57WriteOptions::Coordinates::kSingle;
  cases[1].tol = 1e-6;
  cases[2].name = "scaled";
  cases[2].o.coordinates = E57WriteOptions::Coordinates::kScaledInteger;
  cases[2].tol = std::sqrt(3.0) * 0.5e-4 + 1e-6;  // half a step an axis
  cases[3].name = "spherical";
  cases[3].o.spherical = true;
  cases[3].tol = 1e-5;
  cases[4].name = "int16";
  cases[4].o.color_bits = 16;
  cases[4].o.intensity = E57WriteOptions::Intensity::kInteger16;
  cases[4].tol = 1e-6;
  for (const auto& k : cases) {
    SCOPED_TRACE(k.name);
    const std::string path = dir + "/" + k.name + ".e57";
    E57WriteScan s;
    s.name = "S1";
    s.cloud = &c;
    s.world_from_station = pose;
    s.row_index = &ri;
    s.column_index = &ci;
    WriteE57(path, {s}, {}, k.o);
    EXPECT_EQ(std::filesystem::file_size(path) % 1024, 0u);
    const E57Summary sum = InspectE57(path);
    ASSERT_EQ(sum.scans.size(), 1u);
    EXPECT_EQ(sum.scans[0].name, "S1");
    EXPECT_EQ(sum.scans[0].points, c.size());
    EXPECT_TRUE(sum.scans[0].has_color && sum.scans[0].has_intensity && sum.scans[0].has_grid);
    EXPECT_EQ(sum.scans[0].spherical, k.o.spherical);
    EXPECT_EQ(sum.scans[0].rows, 40);
    EXPECT_EQ(sum.scans[0].columns, 70);
    const E57Scan r = ReadE57Scan(path, 0);
    ASSERT_EQ(r.cloud.size(), c.size());
    ASSERT_TRUE(r.info.world_from_station.has_value());
    EXPECT_LT((*r.info.world_from_station - pose).cwiseAbs().maxCoeff(), 1e-12);
    double worst = 0;
    for (size_t i = 0; i < c.size(); ++i)
      worst = std::max(worst, double((r.cloud.positions[i] - c.positions[i]).norm()));
    EXPECT_LT(worst, k.tol);
    EXPECT_EQ(r.cloud.colors, c.colors);
    ASSERT_EQ(r.cloud.intensity.size(), c.size());
    for (size_t i = 0; i < c.size(); i += 97) EXPECT_NEAR(r.cloud.intensity[i], c.intensity[i], 2e-5);
    EXPECT_EQ(r.row_index, ri);
    EXPECT_EQ(r.column_index, ci);
    EXPECT_EQ(r.invalid_dropped, 0u);
  }
}

TEST_F(E57RoundTrip, ManyPacketsNormalsAndSeveralScans) {
  // 300k points: several 64 KiB data packets and an index packet with one entry a packet.
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> u(-20, 20);
  Cloud a;
  for (int i = 0; i < 300000; ++i) {
    a.positions.emplace_back(u(rng), u(rng), u(rng));
    a.normals.emplace_back(Eigen::Vector3f(u(rng), u(rng), 1).normalized());
  }
  Cloud b;
  b.positions = {{1, 2, 3}, {4, 5, 6}};
  const std::string path = dir + "/many.e57";
  E57WriteScan sa{"A", &a, SomePose(0.1, {1, 2, 3})}, sb{"B", &b, Mat4::Identity()};
  WriteE57(path, {sa, sb}, {});
  const E57Summary sum = InspectE57(path);
  ASSERT_EQ(sum.scans.size(), 2u);
  EXPECT_TRUE(sum.scans[0].has_normals);
  EXPECT_NE(sum.scans[0].guid, sum.scans[1].guid);
  const E57Scan ra = ReadE57Scan(path, 0);
  ASSERT_EQ(ra.cloud.size(), a.size());
  EXPECT_EQ(ra.cloud.positions, a.positions);
  ASSERT_EQ(ra.cloud.normals.size(), a.size());
  EXPECT_EQ(ra.cloud.normals[123456], a.normals[123456]);
  const E57Scan rb = ReadE57Scan(path, 1);
  EXPECT_EQ(rb.cloud.positions, b.positions);
  EXPECT_FALSE(rb.cloud.HasColors());
  EXPECT_THROW(ReadE57Scan(path, 2), InputError);
}

TEST_F(E57RoundTrip, SameInputGivesSameBytes) {
  const Cloud c = Grid(10, 10, nullptr, nullptr);
  E57WriteScan s{"S", &c, SomePose(0.3, {1, 1, 1})};
  WriteE57(dir + "/d1.e57", {s}, {});
  WriteE57(dir + "/d2.e57", {s}, {});
  EXPECT_EQ(ReadBytes(dir + "/d1.e57"), ReadBytes(dir + "/d2.e57"));
}

TEST_F(E57RoundTrip, GeoreferencedCoordinatesKeepTheirMillimetres) {
  // Three points 1 mm apart at UTM magnitudes, held as positions + shift.
  Cloud c;
  c.shift = Eigen::Vector3d(5000000, 5000000, 100);
  c.positions = {{0, 0, 0}, {0.001f, 0, 0}, {0, 0.001f, 0.001f}};
  for (auto coords : {E57WriteOptions::Coordinates::kDouble, E57WriteOptions::Coordinates::kScaledInteger}) {
    E57WriteOptions o;
    o.coordinates = coords;
    const std::string path = dir + "/utm.e57";
    WriteE57(path, {E57WriteScan{"utm", &c, Mat4::Identity()}}, {}, o);
    const E57Scan r = ReadE57Scan(path, 0);
    ASSERT_EQ(r.cloud.size(), 3u);
    EXPECT_EQ(r.cloud.shift, Eigen::Vector3d(5000000, 5000000, 0));
    for (int i = 0; i < 3; ++i) {
      const Eigen::Vector3d p = r.cloud.positions[i].cast<double>() + r.cloud.shift;
      const Eigen::Vector3d q = c.positions[i].cast<double>() + c.shift;
      EXPECT_LT((p - q).norm(), 1e-4) << i;
    }
    EXPECT_NEAR((r.cloud.positions[1] - r.cloud.positions[0]).norm(), 0.001, 1e-4);
    EXPECT_NEAR((r.cloud.positions[2] - r.cloud.positions[0]).norm(), std::sqrt(2.0) * 0.001, 1e-4);
  }
  // Single precision cannot hold them: refused rather than rounded.
  E57WriteOptions single;
  single.coordinates = E57WriteOptions::Coordinates::kSingle;
  EXPECT_THROW(WriteE57(dir + "/utm1.e57", {E57WriteScan{"utm", &c, Mat4::Identity()}}, {}, single), InputError);
}

TEST_F(E57RoundTrip, ImagesOfEveryRepresentationWithPosesAndTheirScan) {
  const Cloud c = Grid(5, 5, nullptr, nullptr);
  std::vector<E57WriteImage> images(4);
  const E57ImageInfo::Kind kinds[4] = {E57ImageInfo::Kind::kPinhole, E57ImageInfo::Kind::kSpherical,
                                       E57ImageInfo::Kind::kCylindrical, E57ImageInfo::Kind::kVisualReferenceOnly};
  for (int i = 0; i < 4; ++i) {
    auto& im = images[i];
    im.name = "img" + std::to_string(i);
    im.associated_scan_name = i < 3 ? "S" : "";
    im.camera.kind = kinds[i];
    im.camera.width = 640 + i;
    im.camera.height = 480 + i;
    im.camera.focal_length = 0.004;
    im.camera.pixel_width = i == 0 ? 5e-6 : 0.01;
    im.camera.pixel_height = i == 0 ? 5.5e-6 : 0.01;
    im.camera.principal_point_x = 320.5;
    im.camera.principal_point_y = 240.25;
    im.camera.radius = 1.5;
    if (i != 3) im.camera.world_from_camera = SomePose(0.2 * i, {i * 1.0, 2, 3});
    im.camera.blob_format = i == 1 ? "png" : "jpeg";
    im.blob = TinyJpeg();
    im.blob.push_back(uint8_t(i));
  }
  const std::string path = dir + "/images.e57";
  WriteE57(path, {E57WriteScan{"S", &c, Mat4::Identity()}}, images);
  const E57Summary sum = InspectE57(path);
  ASSERT_EQ(sum.images.size(), 4u);
  for (int i = 0; i < 4; ++i) {
    SCOPED_TRACE(i);
    const auto& im = sum.images[i];
    EXPECT_EQ(im.name, images[i].name);
    EXPECT_EQ(im.kind, kinds[i]);
    EXPECT_EQ(im.width, 640 + i);
    EXPECT_EQ(im.height, 480 + i);
    EXPECT_EQ(im.blob_format, images[i].camera.blob_format);
    EXPECT_EQ(im.associated_scan_guid, i < 3 ? sum.scans[0].guid : "");
    EXPECT_EQ(im.world_from_camera.has_value(), i != 3);
    if (im.world_from_camera)
      EXPECT_LT((*im.world_from_camera - *images[i].camera.world_from_camera).cwiseAbs().maxCoeff(), 1e-12);
    EXPECT_EQ(ReadE57ImageBlob(path, i), images[i].blob);
  }
  EXPECT_DOUBLE_EQ(sum.images[0].focal_length, 0.004);
  EXPECT_DOUBLE_EQ(sum.images[0].pixel_height, 5.5e-6);
  EXPECT_DOUBLE_EQ(sum.images[0].principal_point_x, 320.5);
  EXPECT_DOUBLE_EQ(sum.images[1].pixel_width, 0.01);
  EXPECT_DOUBLE_EQ(sum.images[2].radius, 1.5);
  EXPECT_DOUBLE_EQ(sum.images[2].principal_point_y, 240.25);
  EXPECT_THROW(ReadE57ImageBlob(path, 4), InputError);
}

TEST_F(E57RoundTrip, WriterRefusesWhatE57CannotHold) {
  const Cloud c = Grid(3, 3, nullptr, nullptr);
  Mat4 scaled = Mat4::Identity() * 2.0;
  scaled(3, 3) = 1;
  EXPECT_THROW(WriteE57(dir + "/bad.e57", {E57WriteScan{"S", &c, scaled}}, {}), InputError);
  E57WriteImage im;
  im.name = "x";
  im.camera.kind = E57ImageInfo::Kind::kPinhole;
  im.camera.width = 10;
  im.camera.height = 10;
  im.camera.blob_format = "jpeg";
  im.blob = TinyJpeg();
  EXPECT_THROW(WriteE57(dir + "/bad.e57", {E57WriteScan{"S", &c}}, {im}), InputError);  // no focal length
  EXPECT_THROW(WriteE57(dir + "/bad.e57", {E57WriteScan{"S", &c}, E57WriteScan{"S", &c}}, {}), InputError);
  EXPECT_FALSE(std::filesystem::exists(dir + "/bad.e57"));
}

// --- Broken files ------------------------------------------------------------------------------

class E57Broken : public ::testing::Test {
 protected:
  void SetUp() override {
    std::vector<int32_t> ri, ci;
    cloud = Grid(30, 40, &ri, &ci);
    E57WriteImage im;
    im.name = "photo";
    im.associated_scan_name = "S";
    im.camera.kind = E57ImageInfo::Kind::kPinhole;
    im.camera.width = 8;
    im.camera.height = 6;
    im.camera.focal_length = 0.004;
    im.camera.pixel_width = im.camera.pixel_height = 4e-6;
    im.camera.blob_format = "jpeg";
    im.blob = TinyJpeg();
    E57WriteScan s{"S", &cloud, SomePose(0.5, {1, 2, 3}), &ri, &ci};
    good = dir + "/good.e57";
    WriteE57(good, {s}, {im});
    bytes = ReadBytes(good);
  }
  std::string Write(const std::string& name, const std::vector<uint8_t>& b) {
    const std::string p = dir + "/" + name;
    WriteBytes(p, b);
    return p;
  }
  // The message of the InputError thrown by f, or "" when none is thrown.
  template <class F>
  static std::string ErrorOf(F f) {
    try {
      f();
    } catch (const InputError& e) {
      return e.what();
    }
    return "";
  }
  std::string dir = test::ScratchDir("e57-broken");
  Cloud cloud;
  std::string good;
  std::vector<uint8_t> bytes;
};

TEST_F(E57Broken, BadChecksumNamesTheFileAndThePage) {
  auto b = bytes;
  b[3 * 1024 + 100] ^= 0x40;
  const std::string p = Write("badcrc.e57", b);
  const std::string m = ErrorOf([&] { ReadE57Scan(p, 0); });
  EXPECT_NE(m.find(p), std::string::npos) << m;
  EXPECT_NE(m.find("CRC-32C"), std::string::npos) << m;
  EXPECT_NE(m.find("byte offset 3072"), std::string::npos) << m;
  // The checksum stored little-endian (the wrong byte order) is a bad checksum too.
  auto le = bytes;
  std::swap(le[1020], le[1023]);
  std::swap(le[1021], le[1022]);
  EXPECT_NE(ErrorOf([&] { InspectE57(Write("le.e57", le)); }).find("byte offset 0"), std::string::npos);
}

TEST_F(E57Broken, TruncatedFiles) {
  auto whole_pages = bytes;
  whole_pages.resize(bytes.size() - 1024);
  std::string m = ErrorOf([&] { InspectE57(Write("trunc1.e57", whole_pages)); });
  EXPECT_NE(m.find("truncated"), std::string::npos) << m;
  auto partial = bytes;
  partial.resize(bytes.size() - 100);
  m = ErrorOf([&] { InspectE57(Write("trunc2.e57", partial)); });
  EXPECT_NE(m.find("1024-byte pages"), std::string::npos) << m;
  m = ErrorOf([&] { InspectE57(Write("tiny.e57", std::vector<uint8_t>(bytes.begin(), bytes.begin() + 40))); });
  EXPECT_NE(m.find("not an E57 file"), std::string::npos) << m;
  m = ErrorOf([&] { InspectE57(Write("empty.e57", {})); });
  EXPECT_NE(m.find("not an E57 file"), std::string::npos) << m;
  std::vector<uint8_t> text(2048, 'a');
  m = ErrorOf([&] { InspectE57(Write("text.e57", text)); });
  EXPECT_NE(m.find("signature"), std::string::npos) << m;
  m = ErrorOf([&] { InspectE57(dir + "/absent.e57"); });
  EXPECT_NE(m.find("absent.e57: file not found"), std::string::npos) << m;
}

TEST_F(E57Broken, InvalidSectionHeaders) {
  auto l = Logical(bytes);
  // The points' section starts at logical 48 (the first section after the header).
  ASSERT_EQ(l[48], 1);
  auto bad_id = l;
  bad_id[48] = 0xB6;
  std::string m = ErrorOf([&] { ReadE57Scan(Write("cvid.e57", Physical(bad_id)), 0); });
  EXPECT_NE(m.find("invalid compressed vector section header"), std::string::npos) << m;
  EXPECT_NE(m.find("byte offset 48"), std::string::npos) << m;
  auto long_section = l;
  const uint64_t huge = uint64_t(1) << 40;
  std::memcpy(long_section.data() + 56, &huge, 8);
  m = ErrorOf([&] { ReadE57Scan(Write("cvlen.e57", Physical(long_section)), 0); });
  EXPECT_NE(m.find("past the end of the file"), std::string::npos) << m;
  auto bad_data = l;
  const uint64_t zero = 0;
  std::memcpy(bad_data.data() + 64, &zero, 8);
  m = ErrorOf([&] { ReadE57Scan(Write("cvdata.e57", Physical(bad_data)), 0); });
  EXPECT_NE(m.find("outside its section"), std::string::npos) << m;
  // A data packet whose length runs past the section, and an unknown packet type.
  auto bad_packet = l;
  bad_packet[48 + 32] = 9;
  m = ErrorOf([&] { ReadE57Scan(Write("pkt.e57", Physical(bad_packet)), 0); });
  EXPECT_NE(m.find("unknown packet type 9"), std::string::npos) << m;
  auto bad_streams = l;
  bad_streams[48 + 32 + 4] = 3;
  m = ErrorOf([&] { ReadE57Scan(Write("streams.e57", Physical(bad_streams)), 0); });
  EXPECT_NE(m.find("bytestreams"), std::string::npos) << m;
  // A bad blob section.
  const E57Summary sum = InspectE57(good);
  ASSERT_EQ(sum.images.size(), 1u);
  auto bad_blob = l;
  bad_blob[e57::LogicalFromPhysical(sum.images[0].blob_offset)] = 5;
  m = ErrorOf([&] { ReadE57ImageBlob(Write("blob.e57", Physical(bad_blob)), 0); });
  EXPECT_NE(m.find("invalid blob section header"), std::string::npos) << m;
}

TEST_F(E57Broken, RecordCountsTheDataCannotHold) {
  const std::string xml = XmlOf(bytes);
  // One more record than the packets hold: the data end early.
  std::string m = ErrorOf([&] {
    ReadE57Scan(Write("rc1.e57", WithXml(bytes, Replace(xml, "recordCount=\"1200\"", "recordCount=\"1201\""))), 0);
  });
  EXPECT_NE(m.find("the data end after 1200 of 1201 records"), std::string::npos) << m;
  // A count no section of this size can hold: refused before any allocation.
  m = ErrorOf([&] {
    ReadE57Scan(
        Write("rc2.e57", WithXml(bytes, Replace(xml, "recordCount=\"1200\"", "recordCount=\"9000000000000000000\""))),
        0);
  });
  EXPECT_NE(m.find("more than its section"), std::string::npos) << m;
  m = ErrorOf([&] {
    ReadE57Scan(Write("rc3.e57", WithXml(bytes, Replace(xml, "recordCount=\"1200\"", "recordCount=\"-5\""))), 0);
  });
  EXPECT_NE(m.find("negative recordCount"), std::string::npos) << m;
}

TEST_F(E57Broken, ZeroPointsMissingBlobsAndUnsupportedRepresentations) {
  const std::string xml = XmlOf(bytes);
  const E57Scan zero =
      ReadE57Scan(Write("zero.e57", WithXml(bytes, Replace(xml, "recordCount=\"1200\"", "recordCount=\"0\""))), 0);
  EXPECT_TRUE(zero.cloud.empty());
  ASSERT_FALSE(zero.notes.empty());
  EXPECT_NE(zero.notes.back().find("no points"), std::string::npos);

  const E57Summary sum = InspectE57(good);
  const std::string off = "fileOffset=\"" + std::to_string(sum.images[0].blob_offset) + "\"";
  const std::string beyond = Write("blob1.e57", WithXml(bytes, Replace(xml, off, "fileOffset=\"99999999\"")));
  std::string m = ErrorOf([&] { ReadE57ImageBlob(beyond, 0); });
  EXPECT_NE(m.find("missing blob"), std::string::npos) << m;

  const std::string no_blob = Write("blob2.e57", WithXml(bytes, Replace(xml, "<jpegImage", "<tiffImage")));
  const E57Summary s2 = InspectE57(no_blob);
  EXPECT_TRUE(s2.images.empty());
  ASSERT_FALSE(s2.notes.empty());
  EXPECT_NE(s2.notes.back().find("no jpegImage or pngImage blob"), std::string::npos);

  std::string fisheye = Replace(xml, "<pinholeRepresentation", "<fisheyeRepresentation");
  fisheye = Replace(fisheye, "</pinholeRepresentation", "</fisheyeRepresentation");
  const E57Summary s3 = InspectE57(Write("fisheye.e57", WithXml(bytes, fisheye)));
  EXPECT_TRUE(s3.images.empty());
  ASSERT_FALSE(s3.notes.empty());
  EXPECT_NE(s3.notes.back().find("no supported representation (fisheyeRepresentation)"), std::string::npos);
  EXPECT_EQ(s3.scans.size(), 1u);
}

TEST_F(E57Broken, BadXmlAndUnknownFields) {
  const std::string xml = XmlOf(bytes);
  std::string m = ErrorOf([&] { InspectE57(Write("xml.e57", WithXml(bytes, Replace(xml, "</data3D>", "</dataX>")))); });
  EXPECT_NE(m.find("XML"), std::string::npos) << m;
  m = ErrorOf([&] {
    InspectE57(
        Write("root.e57", WithXml(bytes, Replace(Replace(xml, "<e57Root", "<e58Root"), "</e57Root", "</e58Root"))));
  });
  EXPECT_NE(m.find("no e57Root"), std::string::npos) << m;
  m = ErrorOf([&] {
    InspectE57(
        Write("type.e57", WithXml(bytes, Replace(xml, "<rowIndex type=\"Integer\"", "<rowIndex type=\"Complex\""))));
  });
  EXPECT_NE(m.find("Complex"), std::string::npos) << m;
  // A renamed (unknown) field is skipped with a note; the grid is then not there.
  const E57Scan r = ReadE57Scan(Write("unknown.e57", WithXml(bytes, Replace(xml, "<rowIndex ", "<ext:rowIndex "))), 0);
  EXPECT_EQ(r.cloud.size(), 1200u);
  EXPECT_TRUE(r.row_index.empty());
  bool noted = false;
  for (const auto& n : r.notes) noted = noted || n.find("ext:rowIndex") != std::string::npos;
  EXPECT_TRUE(noted);
}

TEST_F(E57Broken, InvalidPointsAndReturnsAreDroppedAndCounted) {
  // Rewrite the grid's rowIndex field as cartesianInvalidState (0..29 -> all but row 0 invalid).
  const std::string xml = XmlOf(bytes);
  const E57Scan r = ReadE57Scan(
      Write("invalid.e57",
            WithXml(bytes, Replace(xml, "<rowIndex type=\"Integer\"", "<cartesianInvalidState type=\"Integer\""))),
      0);
  EXPECT_EQ(r.cloud.size(), 40u);
  EXPECT_EQ(r.invalid_dropped, 1160u);
  // ... and as returnIndex: only the first return (row 0) is kept by default; all with return_index -1.
  const std::string returns =
      Write("returns.e57", WithXml(bytes, Replace(xml, "<rowIndex type=\"Integer\"", "<returnIndex type=\"Integer\"")));
  const E57Scan first = ReadE57Scan(returns, 0);
  EXPECT_EQ(first.cloud.size(), 40u);
  EXPECT_EQ(first.other_returns_dropped, 1160u);
  E57ReadOptions all;
  all.return_index = -1;
  EXPECT_EQ(ReadE57Scan(returns, 0, nullptr, all).cloud.size(), 1200u);
}

TEST_F(E57Broken, AColourOrGridFieldThatIsAStringIsRefusedNotReadFromNowhere) {
  // Found by fuzz_e57: the decoder read a colour channel whose field was not decoded (UBSan: index -1).
  const std::string xml = XmlOf(bytes);
  const std::string colour = Write(
      "colour_string.e57", WithXml(bytes, Replace(xml, "<colorRed type=\"Integer\"", "<colorRed type=\"String\"")));
  std::string msg = ErrorOf([&] { ReadE57Scan(colour, 0); });
  EXPECT_NE(msg.find("colour_string.e57"), std::string::npos) << msg;
  EXPECT_NE(msg.find("the colour, normal or grid fields are incomplete"), std::string::npos) << msg;
  const std::string grid =
      Write("row_string.e57", WithXml(bytes, Replace(xml, "<rowIndex type=\"Integer\"", "<rowIndex type=\"String\"")));
  msg = ErrorOf([&] { ReadE57Scan(grid, 0); });
  EXPECT_NE(msg.find("incomplete"), std::string::npos) << msg;
}

TEST_F(E57Broken, CancelStopsTheRead) {
  JobControl job;
  job.Cancel();
  EXPECT_THROW(ReadE57Scan(good, 0, &job), Cancelled);
}

}  // namespace
}  // namespace stationreg
