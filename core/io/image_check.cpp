#include "core/io/image_check.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <new>
#include <opencv2/imgcodecs.hpp>
#include <vector>

#include "core/common/error.h"
#include "core/io/file_open.h"

namespace stationreg {
namespace {

// Positioned reads of a file.
class File {
 public:
  explicit File(const std::string& path) : path_(path) { fd_ = io_detail::OpenRegularFile(path, &size_); }
  ~File() { ::close(fd_); }
  File(const File&) = delete;
  File& operator=(const File&) = delete;
  uint64_t size() const { return size_; }
  // Reads n bytes at offset; false when the file ends first.
  bool Read(uint64_t offset, size_t n, uint8_t* out) const {
    if (offset > size_ || n > size_ - offset) return false;
    size_t got = 0;
    while (got < n) {
      const ssize_t r = ::pread(fd_, out + got, n - got, off_t(offset + got));
      if (r <= 0) return false;
      got += size_t(r);
    }
    return true;
  }

 private:
  std::string path_;
  int fd_ = -1;
  uint64_t size_ = 0;
};

uint32_t Be32(const uint8_t* p) { return uint32_t(p[0]) << 24 | uint32_t(p[1]) << 16 | uint32_t(p[2]) << 8 | p[3]; }
uint16_t Be16(const uint8_t* p) { return uint16_t(p[0] << 8 | p[1]); }

ImageHeader ReadPng(const std::string& path, const File& f) {
  ImageHeader h;
  h.format = "png";
  uint8_t ihdr[8 + 13];
  if (!f.Read(8, sizeof(ihdr), ihdr) || Be32(ihdr) != 13 || std::memcmp(ihdr + 4, "IHDR", 4) != 0) {
    throw InputError(path + ": damaged PNG header (no IHDR chunk)");
  }
  const uint32_t w = Be32(ihdr + 8), hh = Be32(ihdr + 12);
  if (w == 0 || hh == 0 || w > 0x7fffffffu || hh > 0x7fffffffu) {
    throw InputError(path + ": damaged PNG header (size " + std::to_string(w) + "x" + std::to_string(hh) + ")");
  }
  h.width = int(w);
  h.height = int(hh);
  h.bit_depth = ihdr[16];
  switch (ihdr[17]) {
    case 0: h.channels = 1; break;
    case 2: h.channels = 3; break;
    case 3: h.channels = 3; break;
    case 4: h.channels = 2; break;
    case 6: h.channels = 4; break;
    default: throw InputError(path + ": damaged PNG header (colour type " + std::to_string(ihdr[17]) + ")");
  }
  // Walk the chunks to IEND: the image data present, and no chunk past the end of the file.
  uint64_t pos = 8, idat = 0;
  bool end = false;
  while (!end) {
    uint8_t ch[8];
    if (!f.Read(pos, 8, ch)) throw InputError(path + ": PNG is truncated (no IEND chunk)");
    const uint64_t len = Be32(ch);
    if (len > 0x7fffffffu || pos + 12 + len > f.size()) {
      throw InputError(path + ": PNG is truncated (a chunk runs past the end of the file at byte " +
                       std::to_string(pos) + ")");
    }
    if (std::memcmp(ch + 4, "IDAT", 4) == 0) idat += len;
    if (std::memcmp(ch + 4, "IEND", 4) == 0) end = true;
    pos += 12 + len;
  }
  // Deflate's longest match (258 bytes) costs at least two bits: 1032 bytes out per byte in.
  const double row = 1.0 + std::ceil(double(w) * h.channels * h.bit_depth / 8.0);
  const double raw_per_pixel = row / double(w);
  h.max_pixels = (1032.0 * double(idat) + 1032.0) / raw_per_pixel;
  return h;
}

ImageHeader ReadJpeg(const std::string& path, const File& f) {
  ImageHeader h;
  h.format = "jpeg";
  uint64_t pos = 2;
  while (true) {
    uint8_t m[2];
    if (!f.Read(pos, 2, m)) throw InputError(path + ": damaged JPEG header (no frame header before the end)");
    if (m[0] != 0xff) throw InputError(path + ": damaged JPEG header (no marker at byte " + std::to_string(pos) + ")");
    if (m[1] == 0xff) {  // fill byte
      ++pos;
      continue;
    }
    const uint8_t marker = m[1];
    pos += 2;
    if ((marker >= 0xd0 && marker <= 0xd7) || marker == 0x01) continue;  // no length
    if (marker == 0xd9 || marker == 0xda) {
      throw InputError(path + ": damaged JPEG header (image data before a frame header)");
    }
    uint8_t l[2];
    if (!f.Read(pos, 2, l) || Be16(l) < 2) throw InputError(path + ": damaged JPEG header (a segment is cut short)");
    const uint16_t len = Be16(l);
    const bool sof = marker >= 0xc0 && marker <= 0xcf && marker != 0xc4 && marker != 0xc8 && marker != 0xcc;
    if (!sof) {
      pos += len;
      continue;
    }
    std::vector<uint8_t> s(len);
    if (len < 8 || !f.Read(pos, len, s.data()))
      throw InputError(path + ": damaged JPEG header (frame header cut short)");
    h.bit_depth = s[2];
    h.height = Be16(&s[3]);
    h.width = Be16(&s[5]);
    h.channels = s[7];
    if (h.width == 0 || h.height == 0) {
      throw InputError(path + ": JPEG header gives no image size (" + std::to_string(h.width) + "x" +
                       std::to_string(h.height) + ")");
    }
    if (h.channels == 0 || len < 8 + 3 * h.channels) throw InputError(path + ": damaged JPEG frame header");
    int hmax = 1, vmax = 1, finest = 1;
    for (int c = 0; c < h.channels; ++c) {
      const int hs = std::max(1, s[9 + 3 * c] >> 4), vs = std::max(1, s[9 + 3 * c] & 15);
      hmax = std::max(hmax, hs);
      vmax = std::max(vmax, vs);
      finest = std::max(finest, hs * vs);
    }
    // One bit per block of the most finely sampled component, each block 64 of its samples.
    const double pixels_per_block = 64.0 * double(hmax * vmax) / double(finest);
    h.max_pixels = pixels_per_block * 8.0 * double(f.size());
    return h;
  }
}

std::string Size(int w, int h) { return std::to_string(w) + "x" + std::to_string(h); }

}  // namespace

ImageHeader ReadImageHeader(const std::string& path) {
  const File f(path);
  uint8_t sig[8] = {};
  if (!f.Read(0, std::min<uint64_t>(8, f.size()), sig) || f.size() < 4) {
    throw InputError(path + ": not an image (the file is too short)");
  }
  static const uint8_t kPng[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  ImageHeader h;
  if (f.size() >= 8 && std::memcmp(sig, kPng, 8) == 0) h = ReadPng(path, f);
  else if (sig[0] == 0xff && sig[1] == 0xd8) h = ReadJpeg(path, f);
  else throw InputError(path + ": not a PNG or JPEG image (the formats photos and depth images are read in)");
  h.file_bytes = f.size();
  return h;
}

cv::Mat ReadImageChecked(const std::string& path, int flags, int expected_width, int expected_height,
                         const std::string& camera) {
  const ImageHeader h = ReadImageHeader(path);
  if (expected_width > 0 && expected_height > 0 && (h.width != expected_width || h.height != expected_height)) {
    throw InputError(path + " is " + Size(h.width, h.height) + " but camera '" + camera + "' is " +
                     Size(expected_width, expected_height) + " (from the " + h.format + " header, before decoding)");
  }
  if (double(h.width) * h.height > h.max_pixels) {
    throw InputError(path + ": its " + h.format + " header claims " + Size(h.width, h.height) +
                     " pixels, more than a file of " + std::to_string(h.file_bytes) + " bytes can hold (at most " +
                     std::to_string(uint64_t(h.max_pixels)) + "); the file is damaged or truncated");
  }
  cv::Mat m;
  try {
    m = cv::imread(path, flags);
  } catch (const cv::Exception& e) {
    throw InputError(path + ": cannot decode the image (" + e.what() + ")");
  } catch (const std::bad_alloc&) {
    throw InputError(path + ": not enough memory to decode the " + Size(h.width, h.height) + " image");
  }
  if (m.empty()) throw InputError(path + ": cannot decode the image (corrupt or unsupported " + h.format + ")");
  return m;
}

}  // namespace stationreg
