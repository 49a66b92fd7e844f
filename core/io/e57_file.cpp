// E57 pages: CRC-32C (Castagnoli), the paged reader with its checked window and the paged writer.
#include "core/io/e57_file.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <array>
#include <cerrno>
#include <cstring>

#include "core/common/error.h"
#include "core/io/file_open.h"

namespace stationreg::e57 {
namespace {

// Slice-by-8 tables of the reflected polynomial 0x82F63B78.
struct CrcTables {
  std::array<std::array<uint32_t, 256>, 8> t;
  CrcTables() {
    for (uint32_t i = 0; i < 256; ++i) {
      uint32_t c = i;
      for (int k = 0; k < 8; ++k) c = (c & 1) ? (c >> 1) ^ 0x82F63B78u : c >> 1;
      t[0][i] = c;
    }
    for (uint32_t i = 0; i < 256; ++i)
      for (int s = 1; s < 8; ++s) t[s][i] = (t[s - 1][i] >> 8) ^ t[0][t[s - 1][i] & 0xFF];
  }
};

uint32_t Crc32cTable(uint32_t crc, const uint8_t* p, size_t n) {
  static const CrcTables tables;
  const auto& t = tables.t;
  while (n >= 8) {
    uint64_t v;
    std::memcpy(&v, p, 8);
    v ^= crc;
    crc = t[7][v & 0xFF] ^ t[6][(v >> 8) & 0xFF] ^ t[5][(v >> 16) & 0xFF] ^ t[4][(v >> 24) & 0xFF] ^
          t[3][(v >> 32) & 0xFF] ^ t[2][(v >> 40) & 0xFF] ^ t[1][(v >> 48) & 0xFF] ^ t[0][v >> 56];
    p += 8;
    n -= 8;
  }
  while (n--) crc = (crc >> 8) ^ t[0][(crc ^ *p++) & 0xFF];
  return crc;
}

#if defined(__x86_64__)
__attribute__((target("sse4.2"))) uint32_t Crc32cSse42(uint32_t crc, const uint8_t* p, size_t n) {
  uint64_t c = crc;
  while (n >= 8) {
    uint64_t v;
    std::memcpy(&v, p, 8);
    c = __builtin_ia32_crc32di(c, v);
    p += 8;
    n -= 8;
  }
  uint32_t c32 = static_cast<uint32_t>(c);
  while (n--) c32 = __builtin_ia32_crc32qi(c32, *p++);
  return c32;
}
#endif

}  // namespace

uint32_t Crc32c(const uint8_t* data, size_t n) {
#if defined(__x86_64__)
  static const bool hw = __builtin_cpu_supports("sse4.2");
  if (hw) return ~Crc32cSse42(0xFFFFFFFFu, data, n);
#endif
  return ~Crc32cTable(0xFFFFFFFFu, data, n);
}

namespace {

constexpr uint64_t kWindowPages = 64;

uint64_t Le64(const uint8_t* p) {
  uint64_t v;
  std::memcpy(&v, p, 8);
  return v;
}
uint32_t Le32(const uint8_t* p) {
  uint32_t v;
  std::memcpy(&v, p, 4);
  return v;
}
uint32_t StoredCrc(const uint8_t* page) {
  return (uint32_t(page[1020]) << 24) | (uint32_t(page[1021]) << 16) | (uint32_t(page[1022]) << 8) | page[1023];
}

}  // namespace

PagedReader::PagedReader(const std::string& path) : path_(path) {
  fd_ = io_detail::OpenRegularFile(path, &size_);
  try {
    if (size_ < kPageSize)
      Fail("not an E57 file: " + std::to_string(size_) + " bytes, shorter than one 1024-byte page");
    uint8_t sig[8];
    if (::pread(fd_, sig, 8, 0) != 8) Fail("cannot read the file header", 0);
    if (std::memcmp(sig, "ASTM-E57", 8) != 0) Fail("not an E57 file (no ASTM-E57 signature)", 0);
    if (size_ % kPageSize != 0)
      Fail("truncated or extended: " + std::to_string(size_) + " bytes is not a whole number of 1024-byte pages");
    uint8_t h[kHeaderSize];
    Read(0, h, kHeaderSize);  // checks page 0's CRC
    header_.major = Le32(h + 8);
    header_.minor = Le32(h + 12);
    header_.physical_length = Le64(h + 16);
    header_.xml_physical_offset = Le64(h + 24);
    header_.xml_logical_length = Le64(h + 32);
    header_.page_size = Le64(h + 40);
    if (header_.major != 1 || header_.minor > 0)
      Fail("E57 version " + std::to_string(header_.major) + "." + std::to_string(header_.minor) +
               " is newer than 1.0, which this reader implements",
           8);
    if (header_.page_size != kPageSize)
      Fail("page size " + std::to_string(header_.page_size) + " in the header, the standard's is 1024", 40);
    if (header_.physical_length != size_)
      Fail("the header says the file has " + std::to_string(header_.physical_length) + " bytes but it has " +
               std::to_string(size_) + (header_.physical_length > size_ ? " (truncated)" : ""),
           16);
  } catch (...) {
    ::close(fd_);
    throw;
  }
}

PagedReader::~PagedReader() {
  if (fd_ >= 0) ::close(fd_);
}

void PagedReader::Fail(const std::string& message, uint64_t physical_offset) const {
  throw InputError(path_ + ": " + message + " (byte offset " + std::to_string(physical_offset) + ")");
}
void PagedReader::Fail(const std::string& message) const { throw InputError(path_ + ": " + message); }

void PagedReader::LoadWindow(uint64_t first_page) {
  const uint64_t total_pages = size_ / kPageSize;
  const uint64_t n = std::min<uint64_t>(kWindowPages, total_pages - first_page);
  raw_.resize(n * kPageSize);
  window_.resize(n * kPageData);
  size_t got = 0;
  while (got < raw_.size()) {
    const ssize_t r =
        ::pread(fd_, raw_.data() + got, raw_.size() - got, static_cast<off_t>(first_page * kPageSize + got));
    if (r < 0 && errno == EINTR) continue;
    if (r <= 0) {
      pages_ = 0;
      Fail(r < 0 ? std::string("read error: ") + std::strerror(errno) : "the file ended early (truncated)",
           first_page * kPageSize + got);
    }
    got += static_cast<size_t>(r);
  }
  for (uint64_t i = 0; i < n; ++i) {
    const uint8_t* page = raw_.data() + i * kPageSize;
    if (Crc32c(page, kPageData) != StoredCrc(page)) {
      pages_ = 0;
      Fail("bad checksum (CRC-32C) in the page starting at byte " + std::to_string((first_page + i) * kPageSize),
           (first_page + i) * kPageSize);
    }
    std::memcpy(window_.data() + i * kPageData, page, kPageData);
  }
  first_page_ = first_page;
  pages_ = n;
}

void PagedReader::Read(uint64_t logical, void* out, size_t n) {
  if (logical > logical_size() || n > logical_size() - logical)
    Fail("a structure runs past the end of the file (" + std::to_string(n) + " bytes at logical offset " +
             std::to_string(logical) + ", the file holds " + std::to_string(logical_size()) + ")",
         PhysicalFromLogical(logical));
  auto* dst = static_cast<uint8_t*>(out);
  while (n > 0) {
    const uint64_t page = logical / kPageData;
    if (pages_ == 0 || page < first_page_ || page >= first_page_ + pages_) LoadWindow(page);
    const uint64_t off = logical - first_page_ * kPageData;
    const size_t take = static_cast<size_t>(std::min<uint64_t>(n, window_.size() - off));
    std::memcpy(dst, window_.data() + off, take);
    dst += take;
    n -= take;
    logical += take;
  }
}

void PagedWriter::Write(const void* data, size_t n) {
  const auto* p = static_cast<const uint8_t*>(data);
  while (n > 0) {
    const size_t take = std::min<size_t>(n, kPageData - page_.size());
    page_.insert(page_.end(), p, p + take);
    p += take;
    n -= take;
    logical_ += take;
    if (page_.size() == kPageData) FlushPage();
  }
}

void PagedWriter::WriteZeros(size_t n) {
  static const uint8_t zeros[256] = {};
  while (n > 0) {
    const size_t take = std::min<size_t>(n, sizeof(zeros));
    Write(zeros, take);
    n -= take;
  }
}

void PagedWriter::FlushPage() {
  page_.resize(kPageData, 0);
  const uint32_t crc = Crc32c(page_.data(), kPageData);
  const uint8_t be[4] = {uint8_t(crc >> 24), uint8_t(crc >> 16), uint8_t(crc >> 8), uint8_t(crc)};
  page_.insert(page_.end(), be, be + 4);
  if (pages_written_ == 0) first_page_ = page_;
  if (std::fwrite(page_.data(), 1, page_.size(), f_) != page_.size()) throw InputError("write failed");
  ++pages_written_;
  page_.clear();
}

uint64_t PagedWriter::physical_length() const { return (pages_written_ + (page_.empty() ? 0 : 1)) * kPageSize; }

void PagedWriter::Finish(FileHeader h) {
  if (!page_.empty() || pages_written_ == 0) FlushPage();
  uint8_t buf[kHeaderSize] = {};
  std::memcpy(buf, "ASTM-E57", 8);
  std::memcpy(buf + 8, &h.major, 4);
  std::memcpy(buf + 12, &h.minor, 4);
  h.physical_length = pages_written_ * kPageSize;
  std::memcpy(buf + 16, &h.physical_length, 8);
  std::memcpy(buf + 24, &h.xml_physical_offset, 8);
  std::memcpy(buf + 32, &h.xml_logical_length, 8);
  std::memcpy(buf + 40, &h.page_size, 8);
  std::memcpy(first_page_.data(), buf, kHeaderSize);
  const uint32_t crc = Crc32c(first_page_.data(), kPageData);
  first_page_[1020] = uint8_t(crc >> 24);
  first_page_[1021] = uint8_t(crc >> 16);
  first_page_[1022] = uint8_t(crc >> 8);
  first_page_[1023] = uint8_t(crc);
  if (std::fflush(f_) != 0 || std::fseek(f_, 0, SEEK_SET) != 0 ||
      std::fwrite(first_page_.data(), 1, kPageSize, f_) != kPageSize || std::fflush(f_) != 0)
    throw InputError("write failed");
}

}  // namespace stationreg::e57
