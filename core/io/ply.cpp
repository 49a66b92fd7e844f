// PLY reader and writer. The reader maps the file and copies the vertex properties it knows into
// the cloud's arrays column by column; the common layouts (float x y z next to each other, uchar
// red green blue next to each other, native byte order) take a straight copy loop.
#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <functional>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

#include "core/common/atomic_file.h"
#include "core/common/error.h"
#include "core/common/text.h"
#include "core/io/cloud_io.h"
#include "core/io/cloud_stream.h"
#include "core/io/file_open.h"
#include "core/io/scan_files.h"

namespace stationreg {
static_assert(sizeof(Rgb) == 3, "a cloud's colours are read as packed bytes");

namespace {

// A file opened for reading: its first bytes (enough for the header) in memory, and the whole
// file mapped (or read) on request.
class FileBytes {
 public:
  explicit FileBytes(const std::string& path) : path_(path) {
    uint64_t size = 0;
    fd_ = io_detail::OpenRegularFile(path, &size);
    size_ = static_cast<size_t>(size);
    // The header: read a prefix that grows until it holds "end_header", the whole file or kMaxHeader
    // bytes (a damaged header is not searched for through the whole file).
    size_t want = std::min<size_t>(size_, 64 << 10);
    while (true) {
      ReadPrefix(want);
      const std::string_view view(reinterpret_cast<const char*>(buffer_.data()), buffer_.size());
      if (view.find("end_header") != std::string_view::npos || want == size_) break;
      if (want >= kMaxHeader) {
        ::close(fd_);
        throw InputError(path + ": PLY header has no 'end_header' within its first " +
                         std::to_string(kMaxHeader >> 20) + " MiB");
      }
      want = std::min({size_, want * 4, kMaxHeader});
    }
    data_ = buffer_.data();
    data_size_ = buffer_.size();
  }
  ~FileBytes() {
    if (map_) ::munmap(map_, size_);
    if (fd_ >= 0) ::close(fd_);
  }
  // A PLY header is a few lines per element and property; 4 MiB holds tens of thousands of comments.
  static constexpr size_t kMaxHeader = size_t(4) << 20;
  FileBytes(const FileBytes&) = delete;
  FileBytes& operator=(const FileBytes&) = delete;

  // Makes data() cover the whole file.
  void MapAll() {
    if (data_size_ == size_) return;
    void* p = ::mmap(nullptr, size_, PROT_READ, MAP_PRIVATE | MAP_POPULATE, fd_, 0);
    if (p != MAP_FAILED) {
      map_ = p;
      ::madvise(p, size_, MADV_SEQUENTIAL);
      data_ = static_cast<const uint8_t*>(p);
    } else {
      ReadPrefix(size_);
      data_ = buffer_.data();
    }
    data_size_ = size_;
  }
  const uint8_t* data() const { return data_; }
  // Bytes available at data(): the header prefix until MapAll().
  size_t size() const { return size_; }
  size_t available() const { return data_size_; }
  int fd() const { return fd_; }

 private:
  void ReadPrefix(size_t want) {
    size_t got = buffer_.size();
    buffer_.resize(want);
    while (got < want) {
      const ssize_t n = ::pread(fd_, buffer_.data() + got, want - got, static_cast<off_t>(got));
      if (n <= 0) throw InputError(path_ + ": read error at byte offset " + std::to_string(got));
      got += static_cast<size_t>(n);
    }
  }

  std::string path_;
  int fd_ = -1;
  void* map_ = nullptr;
  size_t size_ = 0;
  const uint8_t* data_ = nullptr;
  size_t data_size_ = 0;
  std::vector<uint8_t> buffer_;
};

enum class Type { kInt8, kUint8, kInt16, kUint16, kInt32, kUint32, kFloat32, kFloat64 };

int TypeSize(Type t) {
  switch (t) {
    case Type::kInt8:
    case Type::kUint8: return 1;
    case Type::kInt16:
    case Type::kUint16: return 2;
    case Type::kInt32:
    case Type::kUint32:
    case Type::kFloat32: return 4;
    case Type::kFloat64: return 8;
  }
  return 0;
}

bool ParseType(const std::string& s, Type* t) {
  static const std::pair<const char*, Type> names[] = {
      {"char", Type::kInt8},     {"int8", Type::kInt8},       {"uchar", Type::kUint8},    {"uint8", Type::kUint8},
      {"short", Type::kInt16},   {"int16", Type::kInt16},     {"ushort", Type::kUint16},  {"uint16", Type::kUint16},
      {"int", Type::kInt32},     {"int32", Type::kInt32},     {"uint", Type::kUint32},    {"uint32", Type::kUint32},
      {"float", Type::kFloat32}, {"float32", Type::kFloat32}, {"double", Type::kFloat64}, {"float64", Type::kFloat64}};
  for (const auto& [n, ty] : names) {
    if (s == n) {
      *t = ty;
      return true;
    }
  }
  return false;
}

struct Property {
  std::string name;
  Type type = Type::kFloat32;
  bool is_list = false;
  Type count_type = Type::kUint8;
  int offset = -1;  // byte offset within the element when the element has a fixed size
};

struct Element {
  std::string name;
  size_t count = 0;
  std::vector<Property> props;
  bool fixed = true;
  int stride = 0;
};

enum class Encoding { kAscii, kLittle, kBig };

struct Header {
  Encoding encoding = Encoding::kAscii;
  std::vector<Element> elements;
  size_t data_offset = 0;
  size_t data_line = 0;  // 1-based line number where ASCII data starts
};

bool HostIsLittle() {
  const uint16_t one = 1;
  uint8_t b;
  std::memcpy(&b, &one, 1);
  return b == 1;
}

Header ParseHeader(const std::string& path, const uint8_t* data, size_t size) {
  Header h;
  size_t pos = 0;
  size_t line_no = 0;
  bool have_format = false;
  auto next_line = [&](std::string* line) -> bool {
    if (pos >= size) return false;
    const void* nl = std::memchr(data + pos, '\n', std::min<size_t>(size - pos, 1 << 20));
    if (!nl) return false;
    const size_t end = static_cast<const uint8_t*>(nl) - data;
    line->assign(reinterpret_cast<const char*>(data + pos), end - pos);
    if (!line->empty() && line->back() == '\r') line->pop_back();
    pos = end + 1;
    ++line_no;
    return true;
  };
  auto fail = [&](const std::string& what) -> void {
    throw InputError(path + ": PLY header line " + std::to_string(line_no) + ": " + what);
  };
  std::string line;
  if (!next_line(&line) || line != "ply") {
    throw InputError(path + ": not a PLY file (it does not start with 'ply')");
  }
  while (true) {
    if (!next_line(&line)) throw InputError(path + ": PLY header is truncated (no 'end_header')");
    std::vector<std::string> tok;
    {
      size_t i = 0;
      while (i < line.size()) {
        while (i < line.size() && (line[i] == ' ' || line[i] == '\t')) ++i;
        size_t j = i;
        while (j < line.size() && line[j] != ' ' && line[j] != '\t') ++j;
        if (j > i) tok.emplace_back(line.substr(i, j - i));
        i = j;
      }
    }
    if (tok.empty()) continue;
    const std::string& kw = tok[0];
    if (kw == "end_header") break;
    if (kw == "comment" || kw == "obj_info") continue;
    if (kw == "format") {
      if (have_format) fail("a second format line");
      if (tok.size() < 2) fail("format line without an encoding");
      if (tok[1] == "ascii") {
        h.encoding = Encoding::kAscii;
      } else if (tok[1] == "binary_little_endian") {
        h.encoding = Encoding::kLittle;
      } else if (tok[1] == "binary_big_endian") {
        h.encoding = Encoding::kBig;
      } else {
        fail("unknown encoding '" + Printable(tok[1]) + "'");
      }
      have_format = true;
    } else if (kw == "element") {
      if (tok.size() != 3) fail("an element line needs a name and a count");
      Element e;
      e.name = tok[1];
      const char* b = tok[2].data();
      const auto r = std::from_chars(b, b + tok[2].size(), e.count);
      if (r.ec != std::errc() || r.ptr != b + tok[2].size()) fail("bad element count '" + Printable(tok[2]) + "'");
      h.elements.push_back(std::move(e));
    } else if (kw == "property") {
      if (h.elements.empty()) fail("a property before any element");
      Property p;
      if (tok.size() >= 2 && tok[1] == "list") {
        if (tok.size() != 5) fail("a list property needs a count type, an item type and a name");
        if (!ParseType(tok[2], &p.count_type)) fail("unknown type '" + Printable(tok[2]) + "'");
        if (!ParseType(tok[3], &p.type)) fail("unknown type '" + Printable(tok[3]) + "'");
        if (p.count_type == Type::kFloat32 || p.count_type == Type::kFloat64)
          fail("a list count must be an integer type");
        p.is_list = true;
        p.name = tok[4];
      } else {
        if (tok.size() != 3) fail("a property needs a type and a name");
        if (!ParseType(tok[1], &p.type)) fail("unknown type '" + Printable(tok[1]) + "'");
        p.name = tok[2];
      }
      h.elements.back().props.push_back(std::move(p));
    } else {
      fail("unknown keyword '" + Printable(kw) + "'");
    }
  }
  if (!have_format) throw InputError(path + ": PLY header has no format line");
  h.data_offset = pos;
  h.data_line = line_no + 1;
  for (Element& e : h.elements) {
    int off = 0;
    for (Property& p : e.props) {
      if (p.is_list) {
        e.fixed = false;
        break;
      }
      p.offset = off;
      off += TypeSize(p.type);
    }
    e.stride = e.fixed ? off : 0;
  }
  return h;
}

std::string Lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

// The vertex properties the cloud keeps, by index into the element's properties (-1 when absent).
struct Fields {
  int x = -1, y = -1, z = -1, r = -1, g = -1, b = -1, intensity = -1, nx = -1, ny = -1, nz = -1;
  bool color() const { return r >= 0 && g >= 0 && b >= 0; }
  bool normal() const { return nx >= 0 && ny >= 0 && nz >= 0; }
};

Fields FindFields(const Element& e) {
  Fields f;
  for (size_t i = 0; i < e.props.size(); ++i) {
    const Property& p = e.props[i];
    if (p.is_list) continue;
    const std::string n = Lower(p.name);
    const int k = static_cast<int>(i);
    if (n == "x") f.x = k;
    else if (n == "y") f.y = k;
    else if (n == "z") f.z = k;
    else if (n == "red" || n == "diffuse_red" || n == "r") f.r = k;
    else if (n == "green" || n == "diffuse_green" || n == "g") f.g = k;
    else if (n == "blue" || n == "diffuse_blue" || n == "b") f.b = k;
    else if (n == "intensity" || n == "scalar_intensity" || n == "reflectance") {
      if (f.intensity < 0) f.intensity = k;
    } else if (n == "nx" || n == "normal_x") f.nx = k;
    else if (n == "ny" || n == "normal_y") f.ny = k;
    else if (n == "nz" || n == "normal_z") f.nz = k;
  }
  return f;
}

template <typename T>
inline T LoadSwapped(const uint8_t* p, bool swap) {
  T v;
  if (!swap) {
    std::memcpy(&v, p, sizeof(T));
  } else {
    uint8_t tmp[sizeof(T)];
    for (size_t i = 0; i < sizeof(T); ++i) tmp[i] = p[sizeof(T) - 1 - i];
    std::memcpy(&v, tmp, sizeof(T));
  }
  return v;
}

inline double LoadAsDouble(const uint8_t* p, Type t, bool swap) {
  switch (t) {
    case Type::kInt8: return static_cast<int8_t>(*p);
    case Type::kUint8: return *p;
    case Type::kInt16: return LoadSwapped<int16_t>(p, swap);
    case Type::kUint16: return LoadSwapped<uint16_t>(p, swap);
    case Type::kInt32: return LoadSwapped<int32_t>(p, swap);
    case Type::kUint32: return LoadSwapped<uint32_t>(p, swap);
    case Type::kFloat32: return LoadSwapped<float>(p, swap);
    case Type::kFloat64: return LoadSwapped<double>(p, swap);
  }
  return 0;
}

// Colour channels stored as uchar are copied; wider integers are scaled from their range, floats
// are taken as 0..1.
inline uint8_t ToColor(double v, Type t) {
  double s;
  switch (t) {
    case Type::kUint16: s = v / 257.0; break;
    case Type::kFloat32:
    case Type::kFloat64: s = v * 255.0; break;
    default: s = v; break;
  }
  if (!(s > 0)) return 0;
  if (s >= 255) return 255;
  return static_cast<uint8_t>(std::lround(s));
}

// Output arrays are allocated untouched and advised onto huge pages before the first write, so
// filling hundreds of megabytes costs a few hundred page faults rather than tens of thousands.
template <typename V>
void AllocateOutput(V* v, size_t n) {
  v->clear();
  v->shrink_to_fit();
  v->reserve(n);
  const size_t bytes = n * sizeof(typename V::value_type);
  if (bytes >= (size_t(4) << 20)) {
    const uintptr_t page = 4096;
    const uintptr_t b = (reinterpret_cast<uintptr_t>(v->data()) + page - 1) & ~(page - 1);
    const uintptr_t e = (reinterpret_cast<uintptr_t>(v->data()) + bytes) & ~(page - 1);
    if (e > b) ::madvise(reinterpret_cast<void*>(b), e - b, MADV_HUGEPAGE);
  }
  v->resize(n);
}

// Decodes `count` fixed-size records starting at `src` (record index `first`) into the cloud's
// arrays, which are already sized.
class RecordDecoder {
 public:
  // Positions are stored minus c->shift (set before decoding; see Cloud::shift).
  RecordDecoder(const Element& e, const Fields& f, bool swap, Cloud* c) : e_(e), f_(f), swap_(swap), c_(c) {
    const auto& P = e.props;
    xyz_fast_ = c->shift == Eigen::Vector3d::Zero() && !swap && P[f.x].type == Type::kFloat32 &&
                P[f.y].type == Type::kFloat32 && P[f.z].type == Type::kFloat32 && P[f.y].offset == P[f.x].offset + 4 &&
                P[f.z].offset == P[f.x].offset + 8;
    rgb_fast_ = f.color() && P[f.r].type == Type::kUint8 && P[f.g].type == Type::kUint8 &&
                P[f.b].type == Type::kUint8 && P[f.g].offset == P[f.r].offset + 1 && P[f.b].offset == P[f.r].offset + 2;
  }

  // Returns false when a decoded position is not finite.
  bool Decode(const uint8_t* src, size_t first, size_t count) const {
    DecodeAttributes(src, first, count);
    const float* pos = c_->positions[0].data() + 3 * first;
    bool finite = true;
    for (size_t i = 0; i < 3 * count; ++i) finite &= std::isfinite(pos[i]);
    return finite;
  }

 private:
  void DecodeAttributes(const uint8_t* src, size_t first, size_t count) const {
    const auto& P = e_.props;
    const size_t stride = size_t(e_.stride);
    float* pos = c_->positions[0].data() + 3 * first;
    if (xyz_fast_) {
      const uint8_t* s = src + P[f_.x].offset;
      for (size_t i = 0; i < count; ++i, s += stride, pos += 3) std::memcpy(pos, s, 12);
    } else {
      const double sx = c_->shift.x(), sy = c_->shift.y(), sz = c_->shift.z();
      Column(src, count, P[f_.x], pos, 3, [sx](double v) { return static_cast<float>(v - sx); });
      Column(src, count, P[f_.y], pos + 1, 3, [sy](double v) { return static_cast<float>(v - sy); });
      Column(src, count, P[f_.z], pos + 2, 3, [sz](double v) { return static_cast<float>(v - sz); });
    }
    if (f_.color()) {
      uint8_t* col = reinterpret_cast<uint8_t*>(c_->colors.data() + first);  // Rgb is three packed bytes
      if (rgb_fast_) {
        const uint8_t* s = src + P[f_.r].offset;
        for (size_t i = 0; i < count; ++i, s += stride, col += 3) {
          col[0] = s[0];
          col[1] = s[1];
          col[2] = s[2];
        }
      } else {
        for (int k = 0; k < 3; ++k) {
          const Property& p = P[k == 0 ? f_.r : k == 1 ? f_.g : f_.b];
          const Type t = p.type;
          Column(src, count, p, col + k, 3, [t](double v) { return ToColor(v, t); });
        }
      }
    }
    if (f_.intensity >= 0) {
      Column(src, count, P[f_.intensity], c_->intensity.data() + first, 1,
             [](double v) { return static_cast<float>(v); });
    }
    if (f_.normal()) {
      float* nor = c_->normals[0].data() + 3 * first;
      auto id = [](double v) { return static_cast<float>(v); };
      Column(src, count, P[f_.nx], nor, 3, id);
      Column(src, count, P[f_.ny], nor + 1, 3, id);
      Column(src, count, P[f_.nz], nor + 2, 3, id);
    }
  }

  // dst[i * dst_stride] = conv(value of property p in record i).
  template <typename Dst, typename Conv>
  void Column(const uint8_t* base, size_t n, const Property& p, Dst* dst, size_t dst_stride, Conv conv) const {
    const size_t stride = size_t(e_.stride);
    const uint8_t* src = base + p.offset;
    switch (p.type) {
#define STATIONREG_PLY_CASE(TY, CT)                                  \
  case Type::TY:                                                     \
    for (size_t i = 0; i < n; ++i, src += stride, dst += dst_stride) \
      *dst = conv(static_cast<double>(LoadSwapped<CT>(src, swap_))); \
    break;
      STATIONREG_PLY_CASE(kInt8, int8_t)
      STATIONREG_PLY_CASE(kUint8, uint8_t)
      STATIONREG_PLY_CASE(kInt16, int16_t)
      STATIONREG_PLY_CASE(kUint16, uint16_t)
      STATIONREG_PLY_CASE(kInt32, int32_t)
      STATIONREG_PLY_CASE(kUint32, uint32_t)
      STATIONREG_PLY_CASE(kFloat32, float)
      STATIONREG_PLY_CASE(kFloat64, double)
#undef STATIONREG_PLY_CASE
    }
  }

  const Element& e_;
  const Fields& f_;
  bool swap_;
  Cloud* c_;
  bool xyz_fast_ = false, rgb_fast_ = false;
};

// The shift for a cloud whose first vertex is the record at `rec` (Cloud::shift).
Eigen::Vector3d FirstVertexShift(const Element& e, const Fields& f, const uint8_t* rec, bool swap) {
  const auto& P = e.props;
  const Eigen::Vector3d p(LoadAsDouble(rec + P[f.x].offset, P[f.x].type, swap),
                          LoadAsDouble(rec + P[f.y].offset, P[f.y].type, swap),
                          LoadAsDouble(rec + P[f.z].offset, P[f.z].type, swap));
  return RoundedShift(p);
}

void AllocateCloud(const Element& e, const Fields& f, Cloud* c) {
  AllocateOutput(&c->positions, e.count);
  if (f.color()) AllocateOutput(&c->colors, e.count);
  if (f.intensity >= 0) AllocateOutput(&c->intensity, e.count);
  if (f.normal()) AllocateOutput(&c->normals, e.count);
}

int DecodeThreads(size_t n) {
  if (n < (size_t(1) << 18)) return 1;
  return static_cast<int>(std::min(4u, std::max(1u, std::thread::hardware_concurrency())));
}

// Decodes the records of a fixed-size vertex element that are all in memory.
void ReadBinaryFixed(const Element& e, const Fields& f, const uint8_t* base, bool swap, Cloud* c) {
  AllocateCloud(e, f, c);
  if (e.count == 0) return;
  c->shift = FirstVertexShift(e, f, base, swap);
  const RecordDecoder dec(e, f, swap, c);
  const int threads = DecodeThreads(e.count);
  std::vector<std::thread> pool;
  for (int t = 0; t < threads; ++t) {
    const size_t b = e.count * t / threads, en = e.count * (t + 1) / threads;
    auto job = [&, b, en] { dec.Decode(base + b * size_t(e.stride), b, en - b); };
    if (t + 1 < threads) pool.emplace_back(job);
    else job();
  }
  for (auto& th : pool) th.join();
}

// Decodes a fixed-size vertex element straight from the file with positioned reads into small
// per-thread buffers that stay in cache: no mapping of the whole file and no page faults on it.
// Returns false when some position is not finite.
bool StreamBinaryFixed(const std::string& path, int fd, size_t offset, const Element& e, const Fields& f, bool swap,
                       Cloud* c) {
  AllocateCloud(e, f, c);
  if (e.count == 0) return true;
  {
    std::vector<uint8_t> first(size_t(e.stride));
    if (::pread(fd, first.data(), first.size(), static_cast<off_t>(offset)) != static_cast<ssize_t>(first.size())) {
      throw InputError(path + ": read error at byte offset " + std::to_string(offset));
    }
    c->shift = FirstVertexShift(e, f, first.data(), swap);
  }
  const RecordDecoder dec(e, f, swap, c);
  const int threads = DecodeThreads(e.count);
  const size_t stride = size_t(e.stride);
  const size_t per_chunk = std::max<size_t>(1, (size_t(2) << 20) / stride);
  std::vector<std::string> errors(threads);
  std::vector<char> finite(threads, 1);
  std::vector<std::thread> pool;
  for (int t = 0; t < threads; ++t) {
    const size_t b = e.count * t / threads, en = e.count * (t + 1) / threads;
    auto job = [&, b, en, t] {
      std::vector<uint8_t> buf(per_chunk * stride);
      for (size_t i = b; i < en; i += per_chunk) {
        const size_t n = std::min(per_chunk, en - i);
        const size_t want = n * stride;
        size_t got = 0;
        while (got < want) {
          const ssize_t r = ::pread(fd, buf.data() + got, want - got, static_cast<off_t>(offset + i * stride + got));
          if (r <= 0) {
            errors[t] = path + ": read error at byte offset " + std::to_string(offset + i * stride + got);
            return;
          }
          got += size_t(r);
        }
        if (!dec.Decode(buf.data(), i, n)) finite[t] = 0;
      }
    };
    if (t + 1 < threads) pool.emplace_back(job);
    else job();
  }
  for (auto& th : pool) th.join();
  for (const auto& err : errors)
    if (!err.empty()) throw InputError(err);
  return std::all_of(finite.begin(), finite.end(), [](char v) { return v != 0; });
}

// Size in bytes of one item of an element with list properties starting at p, or 0 when it runs
// past `end`.
size_t VariableItemSize(const Element& e, const uint8_t* p, const uint8_t* end, bool swap) {
  const size_t avail = size_t(end - p);
  size_t sz = 0;
  for (const Property& pr : e.props) {
    if (!pr.is_list) {
      sz += TypeSize(pr.type);
      continue;
    }
    const size_t cs = size_t(TypeSize(pr.count_type));
    if (sz + cs > avail) return 0;
    const double cnt = LoadAsDouble(p + sz, pr.count_type, swap);
    if (cnt < 0) return 0;
    sz += cs;
    const double bytes = cnt * TypeSize(pr.type);
    if (bytes > double(avail - sz)) return 0;
    sz += size_t(bytes);
  }
  if (sz > avail) return 0;
  return sz;
}

// The fewest bytes one item of `e` can take: its fixed-size properties and list counts (binary), or
// one character and one separator per value (ASCII).
size_t MinItemBytes(const Element& e, bool ascii) {
  size_t n = 0;
  for (const Property& p : e.props) n += ascii ? 2 : size_t(TypeSize(p.is_list ? p.count_type : p.type));
  return n;
}

// Binary: the header's counts of the elements up to the vertices must fit in the data the file has,
// checked before anything is allocated or read, in 128 bits so that no count near 2^64 wraps.
// (ASCII data is bounded as it is read: each item takes tokens from the text, the reservation is capped by
// the text's length, and an element without properties takes no time.)
void CheckBinaryClaims(const std::string& path, const std::vector<Element>& elements, int vertex_el, size_t data_offset,
                       size_t data_bytes) {
  unsigned __int128 need = 0;
  for (int i = 0; i <= vertex_el; ++i) {
    const Element& e = elements[i];
    const unsigned __int128 before = need;
    need += static_cast<unsigned __int128>(e.count) * MinItemBytes(e, false);
    if (need > static_cast<unsigned __int128>(data_bytes)) {
      const unsigned __int128 at = before + data_offset;
      throw InputError(path + ": PLY data is truncated (or the header corrupt): the header claims " +
                       std::to_string(e.count) + " '" + Printable(e.name) + "' items of at least " +
                       std::to_string(MinItemBytes(e, false)) + " bytes each from offset " +
                       (at > SIZE_MAX ? std::string("beyond 2^64") : std::to_string(size_t(at))) + ", more than the " +
                       std::to_string(data_bytes) + " bytes of data the file has");
    }
  }
}

void ThrowTruncated(const std::string& path, const Element& e, size_t item, size_t offset, size_t file_size) {
  throw InputError(path + ": PLY data is truncated: element '" + e.name + "' item " + std::to_string(item) + " of " +
                   std::to_string(e.count) + " needs bytes beyond offset " + std::to_string(offset) + " (file has " +
                   std::to_string(file_size) + " bytes)");
}

Cloud ReadBinary(const std::string& path, const Header& h, const uint8_t* data, size_t size, int vertex_el) {
  const bool swap = (h.encoding == Encoding::kBig) == HostIsLittle();
  size_t pos = h.data_offset;
  const uint8_t* end = data + size;
  // Skip the elements before the vertices.
  for (int ei = 0; ei < vertex_el; ++ei) {
    const Element& e = h.elements[ei];
    if (e.fixed) {
      const size_t need = e.count * size_t(e.stride);
      if (need > size - pos) ThrowTruncated(path, e, (size - pos) / std::max(1, e.stride), size, size);
      pos += need;
    } else {
      for (size_t i = 0; i < e.count; ++i) {
        const size_t s = VariableItemSize(e, data + pos, end, swap);
        if (s == 0) ThrowTruncated(path, e, i, pos, size);
        pos += s;
      }
    }
  }
  const Element& v = h.elements[vertex_el];
  const Fields f = FindFields(v);
  Cloud c;
  if (v.fixed) {
    const size_t need = v.count * size_t(v.stride);
    if (v.stride > 0 && need / size_t(v.stride) != v.count) ThrowTruncated(path, v, 0, pos, size);
    if (need > size - pos) {
      ThrowTruncated(path, v, (size - pos) / std::max(1, v.stride),
                     pos + ((size - pos) / std::max(1, v.stride)) * v.stride, size);
    }
    ReadBinaryFixed(v, f, data + pos, swap, &c);
    return c;
  }
  // Vertices with list properties: walk item by item (the count is backed by the file's size:
  // CheckBinaryClaims).
  c.Reserve(v.count, f.color(), f.intensity >= 0, f.normal());
  std::vector<size_t> offs(v.props.size());
  for (size_t i = 0; i < v.count; ++i) {
    const size_t s = VariableItemSize(v, data + pos, end, swap);
    if (s == 0) ThrowTruncated(path, v, i, pos, size);
    size_t o = 0;
    for (size_t k = 0; k < v.props.size(); ++k) {
      offs[k] = o;
      const Property& pr = v.props[k];
      if (pr.is_list) {
        const double cnt = LoadAsDouble(data + pos + o, pr.count_type, swap);
        o += TypeSize(pr.count_type) + size_t(cnt) * TypeSize(pr.type);
      } else {
        o += TypeSize(pr.type);
      }
    }
    auto get = [&](int k) { return LoadAsDouble(data + pos + offs[k], v.props[k].type, swap); };
    const Eigen::Vector3d xyz(get(f.x), get(f.y), get(f.z));
    if (i == 0) c.shift = RoundedShift(xyz);
    const Eigen::Vector3d q = xyz - c.shift;
    c.positions.emplace_back(float(q.x()), float(q.y()), float(q.z()));
    if (f.color()) {
      c.colors.push_back({ToColor(get(f.r), v.props[f.r].type), ToColor(get(f.g), v.props[f.g].type),
                          ToColor(get(f.b), v.props[f.b].type)});
    }
    if (f.intensity >= 0) c.intensity.push_back(float(get(f.intensity)));
    if (f.normal()) c.normals.emplace_back(float(get(f.nx)), float(get(f.ny)), float(get(f.nz)));
    pos += s;
  }
  return c;
}

// Token reader over ASCII PLY data that keeps the line number for messages.
class AsciiTokens {
 public:
  AsciiTokens(const std::string& path, const char* p, const char* end, size_t line)
      : path_(path), p_(p), end_(end), line_(line) {}
  size_t line() const { return line_; }
  size_t remaining() const { return size_t(end_ - p_); }
  // Returns false at the end of the data.
  bool Next(const char** b, const char** e) {
    while (p_ < end_ && (*p_ == ' ' || *p_ == '\t' || *p_ == '\r' || *p_ == '\n')) {
      if (*p_ == '\n') ++line_;
      ++p_;
    }
    if (p_ >= end_) return false;
    *b = p_;
    last_line_ = line_;
    while (p_ < end_ && *p_ != ' ' && *p_ != '\t' && *p_ != '\r' && *p_ != '\n') ++p_;
    *e = p_;
    return true;
  }
  double Number(const char* what) {
    const char *b, *e;
    if (!Next(&b, &e)) {
      throw InputError(path_ + ": PLY data is truncated after line " + std::to_string(last_line_) + " (expected " +
                       Printable(what) + ")");
    }
    double v;
    const char* s = b;
    if (*s == '+' && s + 1 < e && s[1] != '-' && s[1] != '+') ++s;  // "+1", never "+-1"
    auto r = std::from_chars(s, e, v);
    if (r.ec == std::errc::result_out_of_range) {
      v = std::strtod(std::string(b, e).c_str(), nullptr);
    } else if (r.ec != std::errc() || r.ptr != e) {
      const std::string tok(b, e);
      if (Lower(tok) == "nan" || Lower(tok) == "-nan") return std::nan("");
      if (Lower(tok) == "inf" || Lower(tok) == "+inf") return HUGE_VAL;
      if (Lower(tok) == "-inf") return -HUGE_VAL;
      throw InputError(path_ + ": PLY line " + std::to_string(line_) + ": '" + Printable(tok) +
                       "' is not a number (property '" + Printable(what) + "')");
    }
    return v;
  }

 private:
  std::string path_;
  const char* p_;
  const char* end_;
  size_t line_;
  size_t last_line_ = 0;
};

Cloud ReadAscii(const std::string& path, const Header& h, const uint8_t* data, size_t size, int vertex_el) {
  AsciiTokens tok(path, reinterpret_cast<const char*>(data + h.data_offset), reinterpret_cast<const char*>(data + size),
                  h.data_line);
  auto skip_item = [&](const Element& e) {
    for (const Property& p : e.props) {
      if (p.is_list) {
        const double cnt = tok.Number("list count");
        if (!(cnt >= 0) || cnt != std::floor(cnt) || cnt > double(tok.remaining())) {
          throw InputError(path + ": PLY line " + std::to_string(tok.line()) + ": bad list count");
        }
        for (size_t k = 0; k < size_t(cnt); ++k) tok.Number("list item");
      } else {
        tok.Number("value");
      }
    }
  };
  for (int ei = 0; ei < vertex_el; ++ei) {
    const Element& e = h.elements[ei];
    if (e.props.empty()) continue;  // items without values take no text, whatever their count
    for (size_t i = 0; i < e.count; ++i) skip_item(e);
  }
  const Element& v = h.elements[vertex_el];
  const Fields f = FindFields(v);
  Cloud c;
  // Each vertex takes at least one character and a separator a value: no more are reserved than the text
  // left can hold (a claim beyond it ends as "truncated" at the line where the text runs out).
  c.Reserve(std::min(v.count, tok.remaining() / MinItemBytes(v, true) + 1), f.color(), f.intensity >= 0, f.normal());
  std::vector<double> vals(v.props.size());
  for (size_t i = 0; i < v.count; ++i) {
    for (size_t k = 0; k < v.props.size(); ++k) {
      const Property& p = v.props[k];
      if (p.is_list) {
        const double cnt = tok.Number("list count");
        if (!(cnt >= 0) || cnt != std::floor(cnt) || cnt > double(tok.remaining())) {
          throw InputError(path + ": PLY line " + std::to_string(tok.line()) + ": bad list count");
        }
        for (size_t q = 0; q < size_t(cnt); ++q) tok.Number("list item");
        vals[k] = 0;
      } else {
        vals[k] = tok.Number(p.name.c_str());
      }
    }
    const Eigen::Vector3d xyz(vals[f.x], vals[f.y], vals[f.z]);
    if (i == 0) c.shift = RoundedShift(xyz);
    const Eigen::Vector3d q = xyz - c.shift;
    c.positions.emplace_back(float(q.x()), float(q.y()), float(q.z()));
    if (f.color()) {
      c.colors.push_back({ToColor(vals[f.r], v.props[f.r].type), ToColor(vals[f.g], v.props[f.g].type),
                          ToColor(vals[f.b], v.props[f.b].type)});
    }
    if (f.intensity >= 0) c.intensity.push_back(float(vals[f.intensity]));
    if (f.normal()) c.normals.emplace_back(float(vals[f.nx]), float(vals[f.ny]), float(vals[f.nz]));
  }
  return c;
}

// Writes a PLY body into `out` through a buffer.
class BufferedOut {
 public:
  explicit BufferedOut(std::ostream& out) : out_(out) { buf_.reserve(kSize + 256); }
  ~BufferedOut() { Flush(); }
  void Bytes(const void* p, size_t n) {
    const char* c = static_cast<const char*>(p);
    buf_.insert(buf_.end(), c, c + n);
    if (buf_.size() >= kSize) Flush();
  }
  template <typename T>
  void Scalar(T v, bool big) {
    uint8_t b[sizeof(T)];
    std::memcpy(b, &v, sizeof(T));
    if (big == HostIsLittle()) std::reverse(b, b + sizeof(T));
    Bytes(b, sizeof(T));
  }
  void Text(const char* p, size_t n) { Bytes(p, n); }
  void Float(float v) {
    char tmp[32];
    auto r = std::to_chars(tmp, tmp + sizeof(tmp), v);
    Bytes(tmp, r.ptr - tmp);
  }
  void Int(int v) {
    char tmp[16];
    auto r = std::to_chars(tmp, tmp + sizeof(tmp), v);
    Bytes(tmp, r.ptr - tmp);
  }
  void Flush() {
    if (!buf_.empty()) out_.write(buf_.data(), static_cast<std::streamsize>(buf_.size()));
    buf_.clear();
  }

 private:
  static constexpr size_t kSize = 1 << 20;
  std::ostream& out_;
  std::vector<char> buf_;
};

// A PLY file's header and where its vertices are: the vertex element, its x/y/z (and other) fields and,
// when every element before it has fixed-size records, the byte offset of its first record.
struct VertexLayout {
  Header header;
  int vertex_el = -1;
  Fields fields;
  bool fixed = false;  // the vertex records and every element's before them have a fixed size
  size_t offset = 0;   // with `fixed`: the first vertex record's byte offset
};

VertexLayout FindVertices(const std::string& path, const FileBytes& file) {
  if (file.size() == 0) throw InputError(path + ": file is empty");
  VertexLayout l;
  l.header = ParseHeader(path, file.data(), file.available());
  const Header& h = l.header;
  for (size_t i = 0; i < h.elements.size(); ++i) {
    if (h.elements[i].name == "vertex") {
      l.vertex_el = static_cast<int>(i);
      break;
    }
  }
  if (l.vertex_el < 0) throw InputError(path + ": PLY file has no 'vertex' element");
  l.fields = FindFields(h.elements[l.vertex_el]);
  if (l.fields.x < 0 || l.fields.y < 0 || l.fields.z < 0)
    throw InputError(path + ": PLY vertices have no x, y and z properties");
  l.fixed = h.elements[l.vertex_el].fixed;
  l.offset = h.data_offset;
  for (int i = 0; i < l.vertex_el && l.fixed; ++i) {
    l.fixed = h.elements[i].fixed;
    l.offset += h.elements[i].count * size_t(h.elements[i].stride);
  }
  return l;
}

}  // namespace

Cloud ReadPly(const std::string& path) {
  FileBytes file(path);
  const VertexLayout l = FindVertices(path, file);
  const Header& h = l.header;
  const int vertex_el = l.vertex_el;
  const Fields& f = l.fields;
  if (h.encoding != Encoding::kAscii) {
    CheckBinaryClaims(path, h.elements, vertex_el, h.data_offset, file.size() - h.data_offset);
  }
  Cloud c;
  if (h.encoding == Encoding::kAscii) {
    file.MapAll();
    c = ReadAscii(path, h, file.data(), file.size(), vertex_el);
  } else {
    // Fixed-size records after fixed-size elements: stream them from the file.
    const size_t offset = l.offset;
    const Element& v = h.elements[vertex_el];
    if (l.fixed && offset <= file.size()) {
      const size_t stride = std::max(1, v.stride);
      const size_t avail = (file.size() - offset) / stride;
      if (v.count > avail) {
        ThrowTruncated(path, v, avail, offset + avail * stride, file.size());
      }
      const bool swap = (h.encoding == Encoding::kBig) == HostIsLittle();
      if (!StreamBinaryFixed(path, file.fd(), offset, v, f, swap, &c)) c.RemoveNonFinite();
      return c;
    } else {
      file.MapAll();
      c = ReadBinary(path, h, file.data(), file.size(), vertex_el);
    }
  }
  c.RemoveNonFinite();
  return c;
}

void WritePly(const std::string& path, const Cloud& cloud, PlyFormat format) {
  const size_t n = cloud.size();
  if ((cloud.HasColors() && cloud.colors.size() != n) || (cloud.HasIntensity() && cloud.intensity.size() != n) ||
      (cloud.HasNormals() && cloud.normals.size() != n)) {
    throw InputError(path + ": cannot write a cloud whose attributes do not match its point count");
  }
  const bool color = cloud.HasColors(), intens = cloud.HasIntensity(), normal = cloud.HasNormals();
  // A shifted cloud is written at its file coordinates, in double (single precision would lose its
  // millimetres there).
  const bool shifted = cloud.shift != Eigen::Vector3d::Zero();
  auto at = [&](size_t i, int k) { return double(cloud.positions[i][k]) + cloud.shift[k]; };
  WriteFileAtomically(path, [&](std::ostream& os) {
    std::string hdr = "ply\nformat ";
    hdr += format == PlyFormat::kAscii             ? "ascii"
           : format == PlyFormat::kBinaryBigEndian ? "binary_big_endian"
                                                   : "binary_little_endian";
    hdr += " 1.0\ncomment written by stationreg\nelement vertex " + std::to_string(n) +
           (shifted ? "\nproperty double x\nproperty double y\nproperty double z\n"
                    : "\nproperty float x\nproperty float y\nproperty float z\n");
    if (color) hdr += "property uchar red\nproperty uchar green\nproperty uchar blue\n";
    if (intens) hdr += "property float intensity\n";
    if (normal) hdr += "property float nx\nproperty float ny\nproperty float nz\n";
    hdr += "end_header\n";
    BufferedOut out(os);
    out.Text(hdr.data(), hdr.size());
    if (format == PlyFormat::kAscii) {
      for (size_t i = 0; i < n; ++i) {
        const auto& p = cloud.positions[i];
        for (int k = 0; k < 3; ++k) {
          if (k) out.Text(" ", 1);
          if (shifted) {
            char tmp[48];
            const int len = std::snprintf(tmp, sizeof(tmp), "%.5f", at(i, k));
            out.Text(tmp, size_t(len));
          } else {
            out.Float(p[k]);
          }
        }
        if (color) {
          for (int k = 0; k < 3; ++k) {
            out.Text(" ", 1);
            out.Int(cloud.colors[i][k]);
          }
        }
        if (intens) {
          out.Text(" ", 1);
          out.Float(cloud.intensity[i]);
        }
        if (normal) {
          for (int k = 0; k < 3; ++k) {
            out.Text(" ", 1);
            out.Float(cloud.normals[i][k]);
          }
        }
        out.Text("\n", 1);
      }
    } else {
      const bool big = format == PlyFormat::kBinaryBigEndian;
      if (!big && HostIsLittle() && !shifted) {
        // Native layout: pack records directly.
        const size_t rec = 12 + (color ? 3 : 0) + (intens ? 4 : 0) + (normal ? 12 : 0);
        std::vector<uint8_t> chunk;
        const size_t per = 65536;
        chunk.resize(per * rec);
        for (size_t b = 0; b < n; b += per) {
          const size_t e = std::min(n, b + per);
          uint8_t* d = chunk.data();
          for (size_t i = b; i < e; ++i) {
            std::memcpy(d, cloud.positions[i].data(), 12);
            d += 12;
            if (color) {
              std::memcpy(d, cloud.colors[i].data(), 3);
              d += 3;
            }
            if (intens) {
              std::memcpy(d, &cloud.intensity[i], 4);
              d += 4;
            }
            if (normal) {
              std::memcpy(d, cloud.normals[i].data(), 12);
              d += 12;
            }
          }
          out.Bytes(chunk.data(), size_t(d - chunk.data()));
        }
      } else {
        for (size_t i = 0; i < n; ++i) {
          for (int k = 0; k < 3; ++k) {
            if (shifted) out.Scalar<double>(at(i, k), big);
            else out.Scalar<float>(cloud.positions[i][k], big);
          }
          if (color) out.Bytes(cloud.colors[i].data(), 3);
          if (intens) out.Scalar<float>(cloud.intensity[i], big);
          if (normal)
            for (int k = 0; k < 3; ++k) out.Scalar<float>(cloud.normals[i][k], big);
        }
      }
    }
    out.Flush();
  });
}

void ForEachCloudChunk(const std::string& path, size_t chunk_points, const std::function<void(const Cloud&)>& sink) {
  chunk_points = std::max<size_t>(chunk_points, 1);
  auto whole = [&](const Cloud& c) {
    Cloud part;
    part.shift = c.shift;
    for (size_t b = 0; b < c.size(); b += chunk_points) {
      const size_t e = std::min(c.size(), b + chunk_points);
      part.positions.assign(c.positions.begin() + b, c.positions.begin() + e);
      if (c.HasColors()) part.colors.assign(c.colors.begin() + b, c.colors.begin() + e);
      if (c.HasIntensity()) part.intensity.assign(c.intensity.begin() + b, c.intensity.begin() + e);
      if (c.HasNormals()) part.normals.assign(c.normals.begin() + b, c.normals.begin() + e);
      sink(part);
    }
  };
  if (Lower(std::filesystem::path(path).extension().string()) != ".ply") {
    whole(ReadCloudFile(path));
    return;
  }
  FileBytes file(path);
  const VertexLayout l = FindVertices(path, file);
  const Header& h = l.header;
  const int vertex_el = l.vertex_el;
  const Fields& f = l.fields;
  const size_t offset = l.offset;
  if (h.encoding == Encoding::kAscii || !l.fixed || offset > file.size()) {
    whole(ReadPly(path));
    return;
  }
  CheckBinaryClaims(path, h.elements, vertex_el, h.data_offset, file.size() - h.data_offset);
  const Element& v = h.elements[vertex_el];
  const size_t stride = std::max(1, v.stride);
  const size_t avail = (file.size() - offset) / stride;
  if (v.count > avail) ThrowTruncated(path, v, avail, offset + avail * stride, file.size());
  if (v.count == 0) return;
  const bool swap = (h.encoding == Encoding::kBig) == HostIsLittle();
  Cloud chunk;
  {
    std::vector<uint8_t> first(stride);
    if (::pread(file.fd(), first.data(), first.size(), static_cast<off_t>(offset)) !=
        static_cast<ssize_t>(first.size())) {
      throw InputError(path + ": read error at byte offset " + std::to_string(offset));
    }
    chunk.shift = FirstVertexShift(v, f, first.data(), swap);
  }
  const Eigen::Vector3d shift = chunk.shift;
  std::vector<uint8_t> buf;
  for (size_t i = 0; i < v.count; i += chunk_points) {
    const size_t n = std::min(chunk_points, v.count - i);
    buf.resize(n * stride);
    size_t got = 0;
    while (got < buf.size()) {
      const ssize_t r =
          ::pread(file.fd(), buf.data() + got, buf.size() - got, static_cast<off_t>(offset + i * stride + got));
      if (r <= 0) throw InputError(path + ": read error at byte offset " + std::to_string(offset + i * stride + got));
      got += size_t(r);
    }
    chunk.shift = shift;
    chunk.positions.resize(n);
    if (f.color()) chunk.colors.resize(n);
    if (f.intensity >= 0) chunk.intensity.resize(n);
    if (f.normal()) chunk.normals.resize(n);
    const RecordDecoder dec(v, f, swap, &chunk);
    if (!dec.Decode(buf.data(), 0, n)) chunk.RemoveNonFinite();
    sink(chunk);
  }
}

}  // namespace stationreg
