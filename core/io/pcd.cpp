// PCD reader (ASCII, binary, binary_compressed with LZF). Every count in the header is checked
// against the bytes the file has before anything is allocated: WIDTH x HEIGHT, COUNT and SIZE in
// 64 bits with overflow checks, the compressed sizes against the file and the LZF stream walked once
// to confirm that it expands to exactly the size the header claims. The writer is in pcd_pcl.cpp.
#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstring>
#include <new>
#include <string>
#include <string_view>
#include <vector>

#include "core/common/error.h"
#include "core/common/text.h"
#include "core/io/cloud_io.h"
#include "core/io/file_open.h"
#include "core/io/pcd_detail.h"
#include "core/io/read_text.h"

namespace stationreg {
namespace pcd_detail {

size_t LzfExpandedSize(const uint8_t* in, size_t in_len, size_t limit) {
  size_t ip = 0, op = 0;
  while (ip < in_len) {
    const unsigned ctrl = in[ip++];
    size_t len;
    if (ctrl < 32) {
      len = ctrl + 1;
      if (len > in_len - ip) return kLzfInvalid;
      ip += len;
    } else {
      len = ctrl >> 5;
      if (len == 7) {
        if (ip >= in_len) return kLzfInvalid;
        len += in[ip++];
      }
      if (ip >= in_len) return kLzfInvalid;
      const size_t back = ((size_t(ctrl) & 0x1f) << 8) + in[ip++] + 1;
      if (back > op) return kLzfInvalid;
      len += 2;
    }
    if (len > limit - op) return kLzfInvalid;
    op += len;
  }
  return op;
}

bool LzfDecompress(const uint8_t* in, size_t in_len, uint8_t* out, size_t out_len) {
  size_t ip = 0, op = 0;
  while (ip < in_len) {
    const unsigned ctrl = in[ip++];
    if (ctrl < 32) {
      const size_t len = ctrl + 1;
      if (len > in_len - ip || len > out_len - op) return false;
      std::memcpy(out + op, in + ip, len);
      ip += len;
      op += len;
    } else {
      size_t len = ctrl >> 5;
      if (len == 7) {
        if (ip >= in_len) return false;
        len += in[ip++];
      }
      if (ip >= in_len) return false;
      const size_t back = ((size_t(ctrl) & 0x1f) << 8) + in[ip++] + 1;
      len += 2;
      if (back > op || len > out_len - op) return false;
      // The reference may overlap the bytes it produces: copy forward byte by byte.
      const uint8_t* src = out + op - back;
      for (size_t k = 0; k < len; ++k) out[op + k] = src[k];
      op += len;
    }
  }
  return op == out_len;
}

}  // namespace pcd_detail

namespace {

using pcd_detail::kLzfInvalid;

// The file mapped read-only.
class MappedFile {
 public:
  explicit MappedFile(const std::string& path) {
    uint64_t size = 0;
    fd_ = io_detail::OpenRegularFile(path, &size);
    size_ = static_cast<size_t>(size);
    if (size_ == 0) {
      ::close(fd_);
      throw InputError(path + ": file is empty");
    }
    void* p = ::mmap(nullptr, size_, PROT_READ, MAP_PRIVATE, fd_, 0);
    if (p == MAP_FAILED) {
      const int err = errno;
      ::close(fd_);
      throw InputError(path + ": cannot map the file (" + std::strerror(err) + ")");
    }
    ::madvise(p, size_, MADV_SEQUENTIAL);
    data_ = static_cast<const uint8_t*>(p);
  }
  ~MappedFile() {
    ::munmap(const_cast<uint8_t*>(data_), size_);
    ::close(fd_);
  }
  MappedFile(const MappedFile&) = delete;
  MappedFile& operator=(const MappedFile&) = delete;
  const uint8_t* data() const { return data_; }
  size_t size() const { return size_; }

 private:
  int fd_ = -1;
  const uint8_t* data_ = nullptr;
  size_t size_ = 0;
};

struct Field {
  std::string name;
  int size = 4;
  char type = 'F';
  uint64_t count = 1;
  uint64_t offset = 0;  // bytes into a point (binary); values into a point (ASCII: value_index)
  uint64_t value_index = 0;
};

enum class Data { kAscii, kBinary, kCompressed };

struct Header {
  std::vector<Field> fields;
  uint64_t points = 0;
  uint64_t point_size = 0;  // bytes
  uint64_t values = 0;      // values per point (ASCII)
  Data data = Data::kAscii;
  size_t body = 0;  // byte offset of the data
};

// A PCD header is a dozen short lines; a field list of thousands still fits in this.
constexpr size_t kMaxHeaderBytes = size_t(1) << 20;

bool Mul(uint64_t a, uint64_t b, uint64_t* r) { return !__builtin_mul_overflow(a, b, r); }
bool Add(uint64_t a, uint64_t b, uint64_t* r) { return !__builtin_add_overflow(a, b, r); }

Header ParseHeader(const std::string& path, const uint8_t* bytes, size_t size) {
  Header h;
  std::vector<std::string> names, sizes, types, counts;
  bool have[10] = {};
  enum { kVersion, kFields, kSize, kType, kCount, kWidth, kHeight, kViewpoint, kPoints, kData };
  uint64_t width = 0, height = 0, points = 0;
  std::string data;
  size_t pos = 0, line_no = 0;
  const std::string_view text(reinterpret_cast<const char*>(bytes), std::min(size, kMaxHeaderBytes));
  auto fail = [&](const std::string& what) {
    throw InputError(path + ": not a valid PCD file (header line " + std::to_string(line_no) + ": " + what + ")");
  };
  auto count = [&](const std::string& tok) -> uint64_t {
    uint64_t v = 0;
    const auto r = std::from_chars(tok.data(), tok.data() + tok.size(), v);
    if (tok.empty() || r.ec != std::errc() || r.ptr != tok.data() + tok.size()) {
      fail("'" + Printable(tok) + "' is not a count" + (r.ec == std::errc::result_out_of_range ? " (too large)" : ""));
    }
    return v;
  };
  while (data.empty()) {
    const size_t nl = text.find('\n', pos);
    if (nl == std::string_view::npos) {
      if (size > kMaxHeaderBytes) {
        throw InputError(path + ": not a valid PCD file (no DATA line within the first 1 MiB)");
      }
      throw InputError(path + ": not a valid PCD file (no DATA line)");
    }
    std::string_view line = text.substr(pos, nl - pos);
    pos = nl + 1;
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    std::vector<std::string> tok;
    for (size_t i = 0; i < line.size();) {
      while (i < line.size() && (line[i] == ' ' || line[i] == '\t')) ++i;
      size_t j = i;
      while (j < line.size() && line[j] != ' ' && line[j] != '\t') ++j;
      if (j > i) tok.emplace_back(line.substr(i, j - i));
      i = j;
    }
    if (tok.empty() || tok[0][0] == '#') continue;
    static const char* kKeys[] = {"VERSION", "FIELDS", "SIZE",      "TYPE",   "COUNT",
                                  "WIDTH",   "HEIGHT", "VIEWPOINT", "POINTS", "DATA"};
    int key = -1;
    for (int k = 0; k < 10; ++k)
      if (tok[0] == kKeys[k]) key = k;
    if (key < 0) fail("unexpected '" + Printable(line, 40) + "'");
    if (have[key]) fail("a second " + tok[0] + " line");
    have[key] = true;
    std::vector<std::string> v(tok.begin() + 1, tok.end());
    auto one = [&] {
      if (v.size() != 1) fail(tok[0] + " takes one value");
      return v[0];
    };
    switch (key) {
      case kFields: names = v; break;
      case kSize: sizes = v; break;
      case kType: types = v; break;
      case kCount: counts = v; break;
      case kWidth: width = count(one()); break;
      case kHeight: height = count(one()); break;
      case kPoints: points = count(one()); break;
      case kData: data = one(); break;
      default: break;
    }
  }
  h.body = pos;
  if (data == "ascii") h.data = Data::kAscii;
  else if (data == "binary") h.data = Data::kBinary;
  else if (data == "binary_compressed") h.data = Data::kCompressed;
  else fail("unknown DATA '" + Printable(data) + "' (ascii, binary or binary_compressed)");
  if (names.empty()) fail("no FIELDS");
  if (sizes.size() != names.size() || types.size() != names.size()) fail("FIELDS, SIZE and TYPE differ in length");
  if (counts.empty()) counts.assign(names.size(), "1");
  if (counts.size() != names.size()) fail("FIELDS and COUNT differ in length");
  if (!have[kWidth]) fail("no WIDTH");
  if (!have[kHeight]) height = 1;
  uint64_t wh = 0;
  if (!Mul(width, height, &wh)) fail("WIDTH x HEIGHT overflows");
  if (!have[kPoints]) points = wh;
  if (points != wh) fail("POINTS " + std::to_string(points) + " is not WIDTH x HEIGHT " + std::to_string(wh));
  h.points = points;
  for (size_t i = 0; i < names.size(); ++i) {
    Field f;
    f.name = names[i];
    const uint64_t s = count(sizes[i]);
    if (s != 1 && s != 2 && s != 4 && s != 8) fail("SIZE must be 1, 2, 4 or 8");
    f.size = int(s);
    if (types[i].size() != 1 || (types[i][0] != 'F' && types[i][0] != 'U' && types[i][0] != 'I'))
      fail("TYPE must be F, U or I");
    f.type = types[i][0];
    if (f.type == 'F' && f.size != 4 && f.size != 8) fail("a TYPE F field must have SIZE 4 or 8");
    f.count = count(counts[i]);
    if (f.count == 0) fail("COUNT must be at least 1");
    uint64_t bytes = 0;
    f.offset = h.point_size;
    f.value_index = h.values;
    if (!Mul(f.count, uint64_t(f.size), &bytes) || !Add(h.point_size, bytes, &h.point_size) ||
        !Add(h.values, f.count, &h.values)) {
      fail("the point size overflows (COUNT too large)");
    }
    h.fields.push_back(f);
  }
  return h;
}

// The header's point count against the bytes the file has: nothing is allocated before this.
void CheckClaims(const std::string& path, const Header& h, const uint8_t* bytes, size_t size, uint64_t* compressed,
                 uint64_t* uncompressed) {
  const uint64_t body = size - h.body;
  auto claims = [&](const std::string& why) {
    throw InputError(path + ": PCD data is truncated (or the header corrupt): the header claims " +
                     std::to_string(h.points) + " points of " + std::to_string(h.point_size) + " bytes, " + why);
  };
  const unsigned __int128 need = static_cast<unsigned __int128>(h.points) * h.point_size;
  switch (h.data) {
    case Data::kAscii:
      // Each value takes at least one character and one separator.
      if (static_cast<unsigned __int128>(h.points) * h.values * 2 > static_cast<unsigned __int128>(body) + 1)
        claims("more than the " + std::to_string(body) + " bytes of text after the header can hold");
      break;
    case Data::kBinary:
      if (need > body) claims("but only " + std::to_string(body) + " bytes of data follow the header");
      break;
    case Data::kCompressed: {
      if (body < 8) throw InputError(path + ": PCD compressed data is truncated (no sizes after the header)");
      uint32_t s[2];
      std::memcpy(s, bytes + h.body, 8);
      *compressed = s[0];
      *uncompressed = s[1];
      if (*compressed > body - 8) {
        throw InputError(path + ": PCD compressed data is truncated: " + std::to_string(*compressed) +
                         " compressed bytes claimed, " + std::to_string(body - 8) + " present");
      }
      if (need != *uncompressed) {
        throw InputError(path + ": PCD compressed data does not match the header: " + std::to_string(*uncompressed) +
                         " bytes uncompressed, the header's points need " +
                         std::to_string(static_cast<unsigned long long>(need > UINT64_MAX ? UINT64_MAX : need)));
      }
      // The stream is walked once without output: it must expand to exactly the claimed size.
      if (pcd_detail::LzfExpandedSize(bytes + h.body + 8, *compressed, *uncompressed) != *uncompressed) {
        throw InputError(path + ": PCD compressed data is corrupt (it does not expand to the " +
                         std::to_string(*uncompressed) + " bytes the header claims)");
      }
      break;
    }
  }
}

double Load(const uint8_t* p, int size, char type) {
  switch (type) {
    case 'F':
      if (size == 4) {
        float v;
        std::memcpy(&v, p, 4);
        return v;
      } else {
        double v;
        std::memcpy(&v, p, 8);
        return v;
      }
    case 'U':
      switch (size) {
        case 1: return *p;
        case 2: {
          uint16_t v;
          std::memcpy(&v, p, 2);
          return v;
        }
        case 4: {
          uint32_t v;
          std::memcpy(&v, p, 4);
          return v;
        }
        default: {
          uint64_t v;
          std::memcpy(&v, p, 8);
          return double(v);
        }
      }
    default:
      switch (size) {
        case 1: return int8_t(*p);
        case 2: {
          int16_t v;
          std::memcpy(&v, p, 2);
          return v;
        }
        case 4: {
          int32_t v;
          std::memcpy(&v, p, 4);
          return v;
        }
        default: {
          int64_t v;
          std::memcpy(&v, p, 8);
          return double(v);
        }
      }
  }
}

struct Wanted {
  int x = -1, y = -1, z = -1, rgb = -1, intensity = -1, nx = -1, ny = -1, nz = -1;
};

Wanted FindFields(const std::string& path, const Header& h) {
  Wanted w;
  for (size_t i = 0; i < h.fields.size(); ++i) {
    const std::string& n = h.fields[i].name;
    const int k = int(i);
    if (n == "x") w.x = k;
    else if (n == "y") w.y = k;
    else if (n == "z") w.z = k;
    else if ((n == "rgb" || n == "rgba") && w.rgb < 0) w.rgb = k;
    else if (n == "intensity") w.intensity = k;
    else if (n == "normal_x") w.nx = k;
    else if (n == "normal_y") w.ny = k;
    else if (n == "normal_z") w.nz = k;
  }
  if (w.x < 0 || w.y < 0 || w.z < 0) throw InputError(path + ": PCD file has no x, y and z fields");
  if (w.rgb >= 0 && h.fields[w.rgb].size != 4) w.rgb = -1;  // a packed colour is 4 bytes
  return w;
}

// Packed 0x00RRGGBB from a value of an rgb field (a float's bits or an integer).
Rgb Unpack(uint32_t packed) {
  return {uint8_t((packed >> 16) & 0xff), uint8_t((packed >> 8) & 0xff), uint8_t(packed & 0xff)};
}

void AllocateCloud(const Wanted& w, size_t n, Cloud* c) {
  c->positions.resize(n);
  if (w.rgb >= 0) c->colors.resize(n);
  if (w.intensity >= 0) c->intensity.resize(n);
  if (w.nx >= 0 && w.ny >= 0 && w.nz >= 0) c->normals.resize(n);
}

// Binary layouts: value of field f of point i at base + i * point_stride + field_base[f].
void DecodeBinary(const Header& h, const Wanted& w, const uint8_t* base, bool soa, Cloud* c) {
  const size_t n = size_t(h.points);
  std::vector<uint64_t> field_base(h.fields.size());
  std::vector<uint64_t> stride(h.fields.size());
  for (size_t f = 0; f < h.fields.size(); ++f) {
    const uint64_t bytes = h.fields[f].count * uint64_t(h.fields[f].size);
    // Compressed data holds each field for all points, one after the other.
    field_base[f] = soa ? h.fields[f].offset * h.points : h.fields[f].offset;
    stride[f] = soa ? bytes : h.point_size;
  }
  auto column = [&](int f, auto&& put) {
    if (f < 0) return;
    const Field& fd = h.fields[f];
    const uint8_t* p = base + field_base[f];
    const size_t s = size_t(stride[f]);
    for (size_t i = 0; i < n; ++i, p += s) put(i, p, fd);
  };
  const bool fast_xyz = !soa && h.fields[w.x].type == 'F' && h.fields[w.x].size == 4 && h.fields[w.y].type == 'F' &&
                        h.fields[w.y].size == 4 && h.fields[w.z].type == 'F' && h.fields[w.z].size == 4 &&
                        h.fields[w.y].offset == h.fields[w.x].offset + 4 &&
                        h.fields[w.z].offset == h.fields[w.x].offset + 8;
  if (fast_xyz) {
    column(w.x, [&](size_t i, const uint8_t* p, const Field&) { std::memcpy(c->positions[i].data(), p, 12); });
  } else {
    for (int k = 0; k < 3; ++k) {
      column(
          k == 0   ? w.x
          : k == 1 ? w.y
                   : w.z,
          [&](size_t i, const uint8_t* p, const Field& fd) { c->positions[i][k] = float(Load(p, fd.size, fd.type)); });
    }
  }
  column(w.rgb, [&](size_t i, const uint8_t* p, const Field&) {
    uint32_t packed;
    std::memcpy(&packed, p, 4);
    c->colors[i] = Unpack(packed);
  });
  column(w.intensity,
         [&](size_t i, const uint8_t* p, const Field& fd) { c->intensity[i] = float(Load(p, fd.size, fd.type)); });
  if (!c->normals.empty()) {
    for (int k = 0; k < 3; ++k) {
      column(k == 0   ? w.nx
             : k == 1 ? w.ny
                      : w.nz,
             [&](size_t i, const uint8_t* p, const Field& fd) { c->normals[i][k] = float(Load(p, fd.size, fd.type)); });
    }
  }
}

bool ParseInteger(std::string_view t, char type, int size, double* v) {
  if (type == 'U') {
    uint64_t u = 0;
    const auto r = std::from_chars(t.data(), t.data() + t.size(), u);
    if (r.ec != std::errc() || r.ptr != t.data() + t.size()) return false;
    if (size < 8 && u >= (uint64_t(1) << (8 * size))) return false;
    *v = double(u);
  } else {
    int64_t s = 0;
    const auto r = std::from_chars(t.data(), t.data() + t.size(), s);
    if (r.ec != std::errc() || r.ptr != t.data() + t.size()) return false;
    if (size < 8 && (s >= (int64_t(1) << (8 * size - 1)) || s < -(int64_t(1) << (8 * size - 1)))) return false;
    *v = double(s);
  }
  return true;
}

void DecodeAscii(const std::string& path, const Header& h, const Wanted& w, const char* text, size_t size, Cloud* c) {
  const size_t n = size_t(h.points);
  std::vector<double> vals(size_t(h.values));
  std::vector<char> value_type(vals.size());
  std::vector<int> value_size(vals.size());
  for (const Field& f : h.fields) {
    for (uint64_t k = 0; k < f.count; ++k) {
      value_type[f.value_index + k] = f.type;
      value_size[f.value_index + k] = f.size;
    }
  }
  std::string_view body(text + h.body, size - h.body);
  size_t point = 0;
  size_t line = 0;  // the header's lines come first, for line numbers in messages
  for (size_t i = 0; i < h.body; ++i) line += text[i] == '\n';
  size_t pos = 0;
  while (pos < body.size()) {
    size_t end = body.find('\n', pos);
    if (end == std::string_view::npos) end = body.size();
    std::string_view row = body.substr(pos, end - pos);
    pos = end + 1;
    ++line;
    if (!row.empty() && row.back() == '\r') row.remove_suffix(1);
    size_t i = 0, v = 0;
    auto where = [&] { return path + ": PCD line " + std::to_string(line); };
    while (i < row.size()) {
      while (i < row.size() && (row[i] == ' ' || row[i] == '\t')) ++i;
      if (i >= row.size()) break;
      size_t j = i;
      while (j < row.size() && row[j] != ' ' && row[j] != '\t') ++j;
      const std::string_view tok = row.substr(i, j - i);
      i = j;
      if (v >= vals.size()) {
        throw InputError(where() + ": more than the " + std::to_string(vals.size()) + " values a point has");
      }
      // A packed rgb written as a float is read as the float's bits below; every token must be a number.
      bool ok = value_type[v] == 'F' ? io_detail::ParseDouble(tok, &vals[v])
                                     : ParseInteger(tok, value_type[v], value_size[v], &vals[v]);
      if (!ok) throw InputError(where() + ": '" + Printable(tok) + "' is not a number of the field's type");
      ++v;
    }
    if (v == 0) continue;  // blank line
    if (v != vals.size()) {
      throw InputError(where() + ": " + std::to_string(v) + " values, a point has " + std::to_string(vals.size()));
    }
    if (point >= n) throw InputError(where() + ": more points than the header's " + std::to_string(n));
    auto val = [&](int f) { return vals[size_t(h.fields[f].value_index)]; };
    c->positions[point] = Eigen::Vector3f(float(val(w.x)), float(val(w.y)), float(val(w.z)));
    if (w.rgb >= 0) {
      const double x = val(w.rgb);
      uint32_t packed = 0;
      if (h.fields[w.rgb].type == 'F') {
        const float f = float(x);
        std::memcpy(&packed, &f, 4);
      } else {
        packed = uint32_t(int64_t(x));
      }
      c->colors[point] = Unpack(packed);
    }
    if (w.intensity >= 0) c->intensity[point] = float(val(w.intensity));
    if (!c->normals.empty()) c->normals[point] = Eigen::Vector3f(float(val(w.nx)), float(val(w.ny)), float(val(w.nz)));
    ++point;
  }
  if (point != n) {
    throw InputError(path + ": PCD data is truncated: " + std::to_string(point) + " of the header's " +
                     std::to_string(n) + " points");
  }
}

}  // namespace

Cloud ReadPcd(const std::string& path) {
  const MappedFile file(path);
  const Header h = ParseHeader(path, file.data(), file.size());
  const Wanted w = FindFields(path, h);
  uint64_t compressed = 0, uncompressed = 0;
  CheckClaims(path, h, file.data(), file.size(), &compressed, &uncompressed);
  Cloud c;
  try {
    AllocateCloud(w, size_t(h.points), &c);
    switch (h.data) {
      case Data::kAscii: DecodeAscii(path, h, w, reinterpret_cast<const char*>(file.data()), file.size(), &c); break;
      case Data::kBinary: DecodeBinary(h, w, file.data() + h.body, false, &c); break;
      case Data::kCompressed: {
        std::vector<uint8_t> raw(static_cast<size_t>(uncompressed));
        if (!pcd_detail::LzfDecompress(file.data() + h.body + 8, size_t(compressed), raw.data(), raw.size())) {
          throw InputError(path + ": PCD compressed data is corrupt");
        }
        DecodeBinary(h, w, raw.data(), true, &c);
        break;
      }
    }
  } catch (const std::bad_alloc&) {
    throw InputError(path + ": not enough memory for the PCD file's " + std::to_string(h.points) + " points");
  }
  c.RemoveNonFinite();
  return c;
}

}  // namespace stationreg
