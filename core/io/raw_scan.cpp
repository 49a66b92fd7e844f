// Raw hybrid line-scanner CSV, streamed: the file is read in blocks, each block's lines are parsed in
// parallel parts (split at line ends) and appended in file order, so only the cloud and one block are
// in memory and the result does not depend on the thread count. A row in the writer's plain form
// (numbers separated by commas) takes a fast path; anything else (spaces, nan, a bad token) goes
// through the general tokeniser, which gives the error messages.
#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <exception>
#include <filesystem>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "core/common/error.h"
#include "core/common/text.h"
#include "core/io/cloud_io.h"
#include "core/io/read_text.h"

namespace stationreg {
namespace {

constexpr size_t kBlock = size_t(16) << 20;

struct FileCloser {
  void operator()(std::FILE* f) const {
    if (f) std::fclose(f);
  }
};

// Eq. (1) with the sines and cosines of repeated angles kept: consecutive rows share theta1 (one
// profile) and the profiles share their theta3 steps. The values are those of std::cos/std::sin.
class Eq1 {
 public:
  explicit Eq1(const HybridScanner& s) : s_(s) {}
  Eigen::Vector3d Point(int line, double t1, double t3, double r4) {
    if (t1 != last_t1_ || !have_t1_) {
      last_t1_ = t1;
      have_t1_ = true;
      c1_ = std::cos(t1);
      s1_ = std::sin(t1);
    }
    // Slots by angle: a profile's rows step through theta3 in order, so they read the slots in order.
    const size_t at = std::abs(t3) < 1e6 ? static_cast<size_t>(static_cast<int64_t>(std::floor(t3 * kSlotsPerRad))) : 0;
    Slot& slot = cache_[at & (kSlots - 1)];
    if (!slot.used || slot.t3 != t3 || std::signbit(slot.t3) != std::signbit(t3)) {
      slot.used = true;
      slot.t3 = t3;
      slot.c = std::cos(t3);
      slot.s = std::sin(t3);
    }
    const LineScannerMount& m = s_.lines[line];
    return {m.r2 * c1_ + m.d3 * s1_ + r4 * c1_ * slot.c, m.r2 * s1_ - m.d3 * c1_ + r4 * s1_ * slot.c,
            m.d1 + r4 * slot.s};
  }

 private:
  // About 0.4 mrad a slot: finer than the angular step of a survey scan's profile.
  static constexpr size_t kSlots = 16384;
  static constexpr double kSlotsPerRad = kSlots / 6.283185307179586;
  struct Slot {
    double t3 = 0, c = 1, s = 0;
    bool used = false;
  };
  const HybridScanner& s_;
  double last_t1_ = 0, c1_ = 1, s1_ = 0;
  bool have_t1_ = false;
  std::vector<Slot> cache_ = std::vector<Slot>(kSlots);
};

// Whether the eight characters at p are all decimal digits; if so, *value is their number.
inline bool AllDigits(const char* p, uint64_t* value) {
  uint64_t v;
  std::memcpy(&v, p, sizeof v);
  // Each byte within '0'..'9': its high nibble is 3, and adding 6 leaves it 3.
  if ((v & 0xF0F0F0F0F0F0F0F0ull) != 0x3030303030303030ull ||
      ((v + 0x0606060606060606ull) & 0xF0F0F0F0F0F0F0F0ull) != 0x3030303030303030ull)
    return false;
  v -= 0x3030303030303030ull;  // the digits, the first in the lowest byte (little-endian)
  v = (v * 10 + (v >> 8)) & 0x00FF00FF00FF00FFull;
  v = (v * 100 + (v >> 16)) & 0x0000FFFF0000FFFFull;
  v = (v * 10000 + (v >> 32)) & 0x00000000FFFFFFFFull;
  *value = v;
  return true;
}

// A decimal in the writer's plain form ("-12.345": a sign, at most 19 digits with one point, no exponent) whose
// digits as an integer m and count of decimals k have m <= 2^53 and k <= 22: m and 10^k are exact doubles, so
// m / 10^k, one correctly rounded division, is the correctly rounded value, the same as std::from_chars gives.
// Returns the end of the number, or nullptr when the text is in any other form (the caller then asks
// std::from_chars).
const char* PlainDecimal(const char* p, const char* e, double* v) {
  static constexpr double kPow10[23] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,  1e8,  1e9,  1e10, 1e11,
                                        1e12, 1e13, 1e14, 1e15, 1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};
  const bool negative = p != e && *p == '-';
  if (negative) ++p;
  uint64_t m = 0;
  int digits = 0, decimals = -1;
  for (; p != e; ++p) {
    // Eight digits at once where the text holds them (the same m as one digit at a time).
    uint64_t eight;
    if (e - p >= 8 && digits <= 11 && AllDigits(p, &eight)) {
      m = m * 100000000 + eight;
      digits += 8;
      if (decimals >= 0) decimals += 8;
      p += 7;
      continue;
    }
    const unsigned d = static_cast<unsigned>(*p - '0');
    if (d < 10) {
      if (++digits > 19) return nullptr;
      m = m * 10 + d;
      if (decimals >= 0) ++decimals;
    } else if (*p == '.' && decimals < 0) {
      decimals = 0;
    } else {
      break;
    }
  }
  if (digits == 0 || decimals == 0 || (p != e && (*p == 'e' || *p == 'E'))) return nullptr;
  if (decimals < 0) decimals = 0;
  if (m > (uint64_t{1} << 53) || decimals > 22) return nullptr;
  const double x = decimals == 0 ? static_cast<double>(m) : static_cast<double>(m) / kPow10[decimals];
  *v = negative ? -x : x;
  return p;
}

// One part of a block: its rows' points and intensities.
struct Part {
  std::vector<Eigen::Vector3f> positions;
  std::vector<float> intensity;
  std::exception_ptr error;
};

class RowParser {
 public:
  RowParser(const std::string& path, const HybridScanner& scanner, bool with_intensity)
      : path_(path), scanner_(scanner), with_intensity_(with_intensity), eq1_(scanner) {}

  // Parses the lines of text (whole lines; the first is line number first_line) into *out.
  void Parse(std::string_view text, size_t first_line, Part* out) {
    io_detail::ForEachLine(text, [&](std::string_view line, size_t k) {
      Row(line, first_line + k - 1, out);
      return true;
    });
  }

 private:
  // The writer's plain form: "d,d,d,d[,d]" with nothing else on the line.
  bool Fast(std::string_view line, double* v, size_t want) const {
    const char* p = line.data();
    const char* e = p + line.size();
    for (size_t k = 0; k < want; ++k) {
      if (p == e || *p == '+' || *p == ' ' || *p == '\t') return false;
      if (const char* q = PlainDecimal(p, e, &v[k])) {
        p = q;
      } else {
        const auto r = std::from_chars(p, e, v[k]);
        if (r.ec != std::errc()) return false;
        p = r.ptr;
      }
      if (k + 1 < want) {
        if (p == e || *p != ',') return false;
        ++p;
      }
    }
    return p == e;
  }

  void Split(std::string_view line) {
    tok_.clear();
    size_t i = 0;
    while (true) {
      const size_t j = line.find(',', i);
      std::string_view t = line.substr(i, j == std::string_view::npos ? std::string_view::npos : j - i);
      while (!t.empty() && (t.front() == ' ' || t.front() == '\t')) t.remove_prefix(1);
      while (!t.empty() && (t.back() == ' ' || t.back() == '\t')) t.remove_suffix(1);
      tok_.push_back(t);
      if (j == std::string_view::npos) break;
      i = j + 1;
    }
  }

  void Row(std::string_view line, size_t line_no, Part* out) {
    const size_t want = with_intensity_ ? 5 : 4;
    double v[5];
    if (!Fast(line, v, want)) {
      std::string_view trimmed = line;
      while (!trimmed.empty() && (trimmed.front() == ' ' || trimmed.front() == '\t')) trimmed.remove_prefix(1);
      if (trimmed.empty() || trimmed.front() == '#') return;
      auto where = [&] { return path_ + ": line " + std::to_string(line_no); };
      Split(line);
      if (tok_.size() != want) {
        throw InputError(where() + ": expected " + std::to_string(want) + " comma-separated values, found " +
                         std::to_string(tok_.size()));
      }
      static const char* kNames[] = {"line", "theta1", "theta3", "r4", "intensity"};
      for (size_t k = 0; k < want; ++k) {
        if (!io_detail::ParseDouble(tok_[k], &v[k])) {
          throw InputError(where() + ": " + kNames[k] + " '" + Printable(tok_[k]) + "' is not a number");
        }
      }
    }
    if (!(v[0] >= 0) || v[0] != std::floor(v[0]) || v[0] >= double(scanner_.lines.size())) {
      Split(line);
      throw InputError(path_ + ": line " + std::to_string(line_no) + ": line '" + Printable(tok_[0]) +
                       "' is not a line of scanner '" + scanner_.id + "' (it has " +
                       std::to_string(scanner_.lines.size()) + ")");
    }
    if (!std::isfinite(v[1]) || !std::isfinite(v[2])) {
      throw InputError(path_ + ": line " + std::to_string(line_no) + ": theta1 and theta3 must be finite");
    }
    // No return from the line scanner.
    if (!(v[3] > 0) || !std::isfinite(v[3])) return;
    // A point beyond single precision is dropped here (as Cloud::RemoveNonFinite would drop it).
    const Eigen::Vector3f p = eq1_.Point(static_cast<int>(v[0]), v[1], v[2], v[3]).cast<float>();
    if (!p.allFinite()) return;
    out->positions.emplace_back(p);
    if (with_intensity_) out->intensity.push_back(static_cast<float>(v[4]));
  }

  const std::string& path_;
  const HybridScanner& scanner_;
  bool with_intensity_;
  Eq1 eq1_;
  std::vector<std::string_view> tok_;
};

}  // namespace

Cloud ReadRawLineScan(const std::string& path, const HybridScanner& scanner) {
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) throw InputError(path + ": file not found");
  if (!std::filesystem::is_regular_file(path, ec)) throw InputError(path + ": not a regular file");
  std::unique_ptr<std::FILE, FileCloser> file(std::fopen(path.c_str(), "rb"));
  if (!file) throw InputError(path + ": cannot open (" + std::strerror(errno) + ")");
  size_t file_size = 0;
  if (std::fseek(file.get(), 0, SEEK_END) == 0) {
    const long at = std::ftell(file.get());
    if (at > 0) file_size = static_cast<size_t>(at);
    std::fseek(file.get(), 0, SEEK_SET);
  }
  const unsigned hc = std::thread::hardware_concurrency();
  const int threads = static_cast<int>(std::max(1u, std::min(hc == 0 ? 1u : hc, 8u)));

  Cloud c;
  bool header_seen = false;
  bool with_intensity = false;
  size_t line_no = 0;  // lines consumed so far
  // The unparsed tail of the previous block, then the next block (not zero-filled: only bytes read are used).
  std::unique_ptr<char[]> buf;
  size_t buf_cap = 0, buf_size = 0;
  std::vector<std::unique_ptr<RowParser>> parsers;
  std::vector<Part> parts(threads);
  bool eof = false;
  // A small file is read in one block of its own size (a 16 MiB block is not zero-filled for it).
  const size_t block = std::min(kBlock, std::max<size_t>(file_size + 1, size_t(64) << 10));
  while (!eof) {
    if (buf_size + block > buf_cap) {
      // Room for a tail of up to a block; a longer line doubles it.
      const size_t cap = std::max({buf_size + block, 2 * block, 2 * buf_size});
      std::unique_ptr<char[]> grown(new char[cap]);
      if (buf_size > 0) std::memcpy(grown.get(), buf.get(), buf_size);
      buf = std::move(grown);
      buf_cap = cap;
    }
    const size_t got = std::fread(buf.get() + buf_size, 1, block, file.get());
    buf_size += got;
    const std::string_view held(buf.get(), buf_size);
    if (got < block) {
      if (std::ferror(file.get())) throw InputError(path + ": read error");
      eof = true;
    }
    // Whole lines only (at the end of the file, the last line without its '\n' too).
    size_t end = held.rfind('\n');
    end = end == std::string_view::npos ? 0 : end + 1;
    if (eof) end = buf_size;
    std::string_view text(buf.get(), end);
    // The header: the first line that is neither blank nor a comment.
    while (!header_seen && !text.empty()) {
      const size_t nl = text.find('\n');
      std::string_view line = text.substr(0, nl);
      text.remove_prefix(nl == std::string_view::npos ? text.size() : nl + 1);
      if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
      ++line_no;
      std::string_view trimmed = line;
      while (!trimmed.empty() && (trimmed.front() == ' ' || trimmed.front() == '\t')) trimmed.remove_prefix(1);
      if (trimmed.empty() || trimmed.front() == '#') continue;
      std::vector<std::string> names;
      size_t i = 0;
      while (true) {
        const size_t j = line.find(',', i);
        std::string_view t = line.substr(i, j == std::string_view::npos ? std::string_view::npos : j - i);
        while (!t.empty() && (t.front() == ' ' || t.front() == '\t')) t.remove_prefix(1);
        while (!t.empty() && (t.back() == ' ' || t.back() == '\t')) t.remove_suffix(1);
        std::string s(t);
        for (char& ch : s) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
        names.push_back(s);
        if (j == std::string_view::npos) break;
        i = j + 1;
      }
      const bool base =
          names.size() >= 4 && names[0] == "line" && names[1] == "theta1" && names[2] == "theta3" && names[3] == "r4";
      if (!base || names.size() > 5 || (names.size() == 5 && names[4] != "intensity")) {
        throw InputError(path + ": line " + std::to_string(line_no) +
                         ": expected the header 'line,theta1,theta3,r4[,intensity]'");
      }
      with_intensity = names.size() == 5;
      header_seen = true;
      // Rows are at least 16 bytes in the writer's form; the reserve stays untouched beyond the rows.
      c.Reserve(file_size / 32, false, with_intensity, false);
      for (int t = 0; t < threads; ++t) parsers.push_back(std::make_unique<RowParser>(path, scanner, with_intensity));
    }
    if (header_seen && !text.empty()) {
      // Parts split at line ends; each knows its first line number.
      std::vector<size_t> cut(threads + 1, text.size());
      cut[0] = 0;
      for (int t = 1; t < threads; ++t) {
        size_t at = std::max(cut[t - 1], text.size() * t / threads);
        if (at < text.size()) {
          const size_t nl = text.find('\n', at);
          at = nl == std::string_view::npos ? text.size() : nl + 1;
        }
        cut[t] = std::max(at, cut[t - 1]);
      }
      // Each part's lines counted in parallel, then each part's first line number.
      std::vector<size_t> piece_lines(threads, 0);
      auto count = [&](int t) {
        const std::string_view piece = text.substr(cut[t], cut[t + 1] - cut[t]);
        piece_lines[t] = static_cast<size_t>(std::count(piece.begin(), piece.end(), '\n'));
        if (t + 1 == threads && !piece.empty() && piece.back() != '\n') ++piece_lines[t];
      };
      {
        std::vector<std::thread> pool;
        for (int t = 1; t < threads; ++t)
          if (cut[t + 1] > cut[t]) pool.emplace_back(count, t);
        count(0);
        for (auto& th : pool) th.join();
      }
      std::vector<size_t> first(threads, line_no + 1);
      size_t lines_in_text = 0;
      for (int t = 0; t < threads; ++t) {
        first[t] = line_no + lines_in_text + 1;
        lines_in_text += piece_lines[t];
      }
      auto work = [&](int t) {
        Part& part = parts[t];
        part.positions.clear();
        part.intensity.clear();
        part.error = nullptr;
        try {
          parsers[t]->Parse(text.substr(cut[t], cut[t + 1] - cut[t]), first[t], &part);
        } catch (...) {
          part.error = std::current_exception();
        }
      };
      std::vector<std::thread> pool;
      for (int t = 1; t < threads; ++t)
        if (cut[t + 1] > cut[t]) pool.emplace_back(work, t);
      work(0);
      for (auto& th : pool) th.join();
      for (int t = 0; t < threads; ++t) {
        if (cut[t + 1] <= cut[t]) continue;
        if (parts[t].error) std::rethrow_exception(parts[t].error);
        c.positions.insert(c.positions.end(), parts[t].positions.begin(), parts[t].positions.end());
        c.intensity.insert(c.intensity.end(), parts[t].intensity.begin(), parts[t].intensity.end());
      }
      line_no += lines_in_text;
    } else if (!text.empty()) {
      line_no += static_cast<size_t>(std::count(text.begin(), text.end(), '\n'));
    }
    if (end < buf_size) std::memmove(buf.get(), buf.get() + end, buf_size - end);
    buf_size -= end;
  }
  if (!header_seen) throw InputError(path + ": empty raw scan (no header 'line,theta1,theta3,r4[,intensity]')");
  return c;
}

}  // namespace stationreg
