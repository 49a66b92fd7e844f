// PCD through PCL's reader and writer (the only place PCL's io headers are used).
#include <pcl/PCLPointCloud2.h>
#include <pcl/io/pcd_io.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <vector>

#include "core/common/atomic_file.h"
#include "core/common/error.h"
#include "core/io/cloud_io.h"

namespace stationreg {
namespace {

const pcl::PCLPointField* FindField(const pcl::PCLPointCloud2& blob, const char* name) {
  for (const auto& f : blob.fields)
    if (f.name == name) return &f;
  return nullptr;
}

double LoadField(const uint8_t* p, uint8_t datatype) {
  switch (datatype) {
    case pcl::PCLPointField::INT8: return *reinterpret_cast<const int8_t*>(p);
    case pcl::PCLPointField::UINT8: return *p;
    case pcl::PCLPointField::INT16: { int16_t v; std::memcpy(&v, p, 2); return v; }
    case pcl::PCLPointField::UINT16: { uint16_t v; std::memcpy(&v, p, 2); return v; }
    case pcl::PCLPointField::INT32: { int32_t v; std::memcpy(&v, p, 4); return v; }
    case pcl::PCLPointField::UINT32: { uint32_t v; std::memcpy(&v, p, 4); return v; }
    case pcl::PCLPointField::FLOAT32: { float v; std::memcpy(&v, p, 4); return v; }
    case pcl::PCLPointField::FLOAT64: { double v; std::memcpy(&v, p, 8); return v; }
    default: return std::nan("");
  }
}

// PCL's reader trusts the header; a file that is not a PCD file or is cut short can crash it. So
// the header is checked here first, and the body's size against it.
void CheckPcdFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path + ": cannot open");
  in.seekg(0, std::ios::end);
  const uint64_t file_size = static_cast<uint64_t>(in.tellg());
  in.seekg(0, std::ios::beg);
  std::vector<std::string> fields;
  std::vector<int> sizes, counts;
  std::vector<char> types;
  uint64_t width = 0, height = 1, points = 0;
  bool have_width = false, have_points = false;
  std::string data;
  std::string line;
  int line_no = 0;
  auto fail = [&](const std::string& what) {
    throw InputError(path + ": not a valid PCD file (header line " + std::to_string(line_no) + ": " + what + ")");
  };
  auto number = [&](const std::string& tok) -> uint64_t {
    char* end = nullptr;
    const unsigned long long v = std::strtoull(tok.c_str(), &end, 10);
    if (tok.empty() || *end != '\0' || tok[0] == '-') fail("'" + tok + "' is not a count");
    return v;
  };
  while (data.empty() && std::getline(in, line)) {
    ++line_no;
    if (line_no > 200 || line.size() > 100000) fail("no DATA line");
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty() || line[0] == '#') continue;
    std::istringstream ls(line);
    std::string key, tok;
    ls >> key;
    std::vector<std::string> toks;
    while (ls >> tok) toks.push_back(tok);
    if (key == "VERSION" || key == "VIEWPOINT") {
    } else if (key == "FIELDS") {
      fields = toks;
    } else if (key == "SIZE") {
      for (const auto& t : toks) {
        const uint64_t v = number(t);
        if (v != 1 && v != 2 && v != 4 && v != 8) fail("SIZE must be 1, 2, 4 or 8");
        sizes.push_back(int(v));
      }
    } else if (key == "TYPE") {
      for (const auto& t : toks) {
        if (t.size() != 1 || (t[0] != 'F' && t[0] != 'U' && t[0] != 'I')) fail("TYPE must be F, U or I");
        types.push_back(t[0]);
      }
    } else if (key == "COUNT") {
      for (const auto& t : toks) counts.push_back(int(number(t)));
    } else if (key == "WIDTH" && toks.size() == 1) {
      width = number(toks[0]);
      have_width = true;
    } else if (key == "HEIGHT" && toks.size() == 1) {
      height = number(toks[0]);
    } else if (key == "POINTS" && toks.size() == 1) {
      points = number(toks[0]);
      have_points = true;
    } else if (key == "DATA" && toks.size() == 1) {
      data = toks[0];
    } else {
      fail("unexpected '" + line.substr(0, 40) + "'");
    }
  }
  if (data.empty()) throw InputError(path + ": not a valid PCD file (no DATA line)");
  if (data != "ascii" && data != "binary" && data != "binary_compressed") fail("unknown DATA '" + data + "'");
  if (fields.empty()) fail("no FIELDS");
  if (sizes.size() != fields.size() || types.size() != fields.size()) fail("FIELDS, SIZE and TYPE differ in length");
  if (counts.empty()) counts.assign(fields.size(), 1);
  if (counts.size() != fields.size()) fail("FIELDS and COUNT differ in length");
  if (!have_width) fail("no WIDTH");
  if (!have_points) points = width * height;
  if (points != width * height) fail("POINTS is not WIDTH x HEIGHT");
  uint64_t point_size = 0;
  for (size_t i = 0; i < fields.size(); ++i) point_size += uint64_t(sizes[i]) * counts[i];
  const uint64_t body = static_cast<uint64_t>(in.tellg());
  if (data == "binary") {
    if (file_size < body + points * point_size) {
      throw InputError(path + ": PCD data is truncated: " + std::to_string(points) + " points of " +
                       std::to_string(point_size) + " bytes need " + std::to_string(body + points * point_size) +
                       " bytes, the file has " + std::to_string(file_size));
    }
  } else if (data == "binary_compressed") {
    uint32_t sizes2[2] = {0, 0};
    in.read(reinterpret_cast<char*>(sizes2), 8);
    if (!in || file_size < body + 8 + sizes2[0]) {
      throw InputError(path + ": PCD compressed data is truncated (at byte offset " + std::to_string(body) + ")");
    }
    if (uint64_t(sizes2[1]) != points * point_size) {
      throw InputError(path + ": PCD compressed data does not match the header (at byte offset " +
                       std::to_string(body) + ")");
    }
  }
}

}  // namespace

Cloud ReadPcd(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) throw InputError(path + ": file not found");
  if (std::filesystem::file_size(path, ec) == 0) throw InputError(path + ": file is empty");
  CheckPcdFile(path);
  pcl::PCLPointCloud2 blob;
  pcl::PCDReader reader;
  int result = -1;
  try {
    result = reader.read(path, blob);
  } catch (const std::exception& e) {
    throw InputError(path + ": cannot read PCD file (" + e.what() + ")");
  }
  if (result < 0) throw InputError(path + ": cannot read PCD file (corrupt, truncated or not a PCD file)");
  const auto* fx = FindField(blob, "x");
  const auto* fy = FindField(blob, "y");
  const auto* fz = FindField(blob, "z");
  if (!fx || !fy || !fz) throw InputError(path + ": PCD file has no x, y and z fields");
  const auto* frgb = FindField(blob, "rgb");
  if (!frgb) frgb = FindField(blob, "rgba");
  const auto* fi = FindField(blob, "intensity");
  const auto* fnx = FindField(blob, "normal_x");
  const auto* fny = FindField(blob, "normal_y");
  const auto* fnz = FindField(blob, "normal_z");
  const bool normals = fnx && fny && fnz;
  const size_t n = size_t(blob.width) * blob.height;
  if (blob.data.size() < n * blob.point_step) {
    throw InputError(path + ": PCD data is truncated (" + std::to_string(blob.data.size()) + " bytes for " +
                     std::to_string(n) + " points of " + std::to_string(blob.point_step) + " bytes)");
  }
  Cloud c;
  c.Reserve(n, frgb != nullptr, fi != nullptr, normals);
  for (size_t i = 0; i < n; ++i) {
    const uint8_t* p = blob.data.data() + i * blob.point_step;
    c.positions.emplace_back(float(LoadField(p + fx->offset, fx->datatype)), float(LoadField(p + fy->offset, fy->datatype)),
                             float(LoadField(p + fz->offset, fz->datatype)));
    if (frgb) {
      uint32_t packed;
      std::memcpy(&packed, p + frgb->offset, 4);
      c.colors.push_back({uint8_t((packed >> 16) & 0xff), uint8_t((packed >> 8) & 0xff), uint8_t(packed & 0xff)});
    }
    if (fi) c.intensity.push_back(float(LoadField(p + fi->offset, fi->datatype)));
    if (normals) {
      c.normals.emplace_back(float(LoadField(p + fnx->offset, fnx->datatype)),
                             float(LoadField(p + fny->offset, fny->datatype)),
                             float(LoadField(p + fnz->offset, fnz->datatype)));
    }
  }
  c.RemoveNonFinite();
  return c;
}

void WritePcd(const std::string& path, const Cloud& cloud) {
  pcl::PCLPointCloud2 blob;
  uint32_t off = 0;
  auto add = [&](const char* name, uint8_t type) {
    pcl::PCLPointField f;
    f.name = name;
    f.offset = off;
    f.datatype = type;
    f.count = 1;
    blob.fields.push_back(f);
    off += 4;
  };
  add("x", pcl::PCLPointField::FLOAT32);
  add("y", pcl::PCLPointField::FLOAT32);
  add("z", pcl::PCLPointField::FLOAT32);
  if (cloud.HasColors()) add("rgb", pcl::PCLPointField::FLOAT32);
  if (cloud.HasIntensity()) add("intensity", pcl::PCLPointField::FLOAT32);
  if (cloud.HasNormals()) {
    add("normal_x", pcl::PCLPointField::FLOAT32);
    add("normal_y", pcl::PCLPointField::FLOAT32);
    add("normal_z", pcl::PCLPointField::FLOAT32);
  }
  blob.point_step = off;
  blob.width = static_cast<uint32_t>(cloud.size());
  blob.height = 1;
  blob.row_step = blob.point_step * blob.width;
  blob.is_dense = true;
  blob.data.resize(size_t(blob.row_step));
  for (size_t i = 0; i < cloud.size(); ++i) {
    uint8_t* p = blob.data.data() + i * blob.point_step;
    std::memcpy(p, cloud.positions[i].data(), 12);
    size_t o = 12;
    if (cloud.HasColors()) {
      const Rgb& c = cloud.colors[i];
      const uint32_t packed = (uint32_t(c[0]) << 16) | (uint32_t(c[1]) << 8) | uint32_t(c[2]);
      std::memcpy(p + o, &packed, 4);
      o += 4;
    }
    if (cloud.HasIntensity()) {
      std::memcpy(p + o, &cloud.intensity[i], 4);
      o += 4;
    }
    if (cloud.HasNormals()) std::memcpy(p + o, cloud.normals[i].data(), 12);
  }
  WriteFileAtomicallyByName(path, [&](const std::string& tmp) {
    pcl::PCDWriter writer;
    if (writer.writeBinary(tmp, blob) < 0) throw InputError(path + ": cannot write PCD file");
  });
}

}  // namespace stationreg
