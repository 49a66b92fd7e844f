// RGB texture mapping with a z-buffer. Per image: project every point (parallel over points; the blocks of
// consecutive points whose bounding box lies wholly outside a pinhole's view are skipped), sort
// the projected points by pixel row (counting sort, stable), build the z-buffer with small splats
// (parallel over bands of rows, so every pixel has one writer and the rows stay in cache), then test
// each point against the z-buffer at its pixel, keep the nearest visible projection per pixel and,
// when this image gives the point its best view so far, sample its colour. A point takes its colour
// from the visible image with the best view score. Per point only the best score and one pixel index
// are held beside the outputs, so colouring a large station costs little more than its colours.
// Every reduction is order-independent or runs in point-index order, so the result does not depend
// on the number of threads.
#include "core/station/texture.h"

#include <sys/mman.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <thread>

#include "core/common/error.h"

namespace stationreg {
namespace {

int ThreadCount(int requested) {
  if (requested > 0) return requested;
  return static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
}

// fn(task) for task in [0, tasks) on up to `threads` threads, tasks handed out in fixed blocks.
template <typename Fn>
void ParallelTasks(int tasks, int threads, Fn fn) {
  threads = std::max(1, std::min(threads, tasks));
  if (threads == 1) {
    for (int t = 0; t < tasks; ++t) fn(t);
    return;
  }
  std::vector<std::thread> pool;
  for (int w = 1; w < threads; ++w) {
    pool.emplace_back([&, w] {
      for (int t = w; t < tasks; t += threads) fn(t);
    });
  }
  for (int t = 0; t < tasks; t += threads) fn(t);
  for (auto& th : pool) th.join();
}

// Ranges of points for parallel loops.
struct Chunks {
  size_t n;
  int count;
  Chunks(size_t n_, int threads) : n(n_), count(std::max(1, std::min<int>(threads * 4, int(n_ / 4096) + 1))) {}
  size_t begin(int i) const { return n * size_t(i) / size_t(count); }
  size_t end(int i) const { return n * size_t(i + 1) / size_t(count); }
};

// A projected point: pixel position, camera depth and the pixel it falls in (row-major index), or
// pix = -1 when the point is not in the image.
struct Projection {
  float u, v, z;
  int32_t pix;
};

// A projected point in row order, with its index, so the row passes read memory sequentially.
struct RowPoint {
  Projection p;
  uint32_t index;
};

inline Rgb SampleBilinear(const cv::Mat& img, float u, float v) {
  const int w = img.cols, h = img.rows;
  const float uc = std::min(std::max(u, 0.0f), float(w - 1));
  const float vc = std::min(std::max(v, 0.0f), float(h - 1));
  const int x0 = std::min(int(uc), w - 1), y0 = std::min(int(vc), h - 1);
  const int x1 = std::min(x0 + 1, w - 1), y1 = std::min(y0 + 1, h - 1);
  const float ax = uc - x0, ay = vc - y0;
  const uint8_t* r0 = img.ptr<uint8_t>(y0);
  const uint8_t* r1 = img.ptr<uint8_t>(y1);
  Rgb out;
  for (int c = 0; c < 3; ++c) {
    // BGR in the image, RGB in the cloud.
    const int ch = 2 - c;
    const float top = r0[3 * x0 + ch] * (1 - ax) + r0[3 * x1 + ch] * ax;
    const float bot = r1[3 * x0 + ch] * (1 - ax) + r1[3 * x1 + ch] * ax;
    const float val = top * (1 - ay) + bot * ay;
    out[c] = static_cast<uint8_t>(std::min(255.0f, std::max(0.0f, val + 0.5f)));
  }
  return out;
}

// Sizes `v` to n copies of `value`. Large buffers are advised onto huge pages before they are
// first touched, so filling them takes a few faults instead of one per 4 KiB page.
template <typename T>
void AssignLarge(std::vector<T>* v, size_t n, const T& value) {
  if (v->capacity() < n) {
    std::vector<T>().swap(*v);
    v->reserve(n);
    const size_t bytes = n * sizeof(T);
    if (bytes >= (size_t(4) << 20)) {
      const uintptr_t page = 4096;
      const uintptr_t b = (reinterpret_cast<uintptr_t>(v->data()) + page - 1) & ~(page - 1);
      const uintptr_t e = (reinterpret_cast<uintptr_t>(v->data()) + bytes) & ~(page - 1);
      if (e > b) ::madvise(reinterpret_cast<void*>(b), e - b, MADV_HUGEPAGE);
    }
  }
  v->assign(n, value);
}

// A closed interval of doubles, for bounding a projection over a box of points.
struct Interval {
  double lo, hi;
};
Interval operator+(Interval a, Interval b) { return {a.lo + b.lo, a.hi + b.hi}; }
Interval operator*(Interval a, Interval b) {
  const double p[4] = {a.lo * b.lo, a.lo * b.hi, a.hi * b.lo, a.hi * b.hi};
  return {std::min({p[0], p[1], p[2], p[3]}), std::max({p[0], p[1], p[2], p[3]})};
}
Interval operator*(double k, Interval a) {
  return k >= 0 ? Interval{k * a.lo, k * a.hi} : Interval{k * a.hi, k * a.lo};
}
Interval operator+(double k, Interval a) { return {k + a.lo, k + a.hi}; }
Interval Square(Interval a) {
  if (a.lo >= 0) return {a.lo * a.lo, a.hi * a.hi};
  if (a.hi <= 0) return {a.hi * a.hi, a.lo * a.lo};
  return {0, std::max(a.lo * a.lo, a.hi * a.hi)};
}

// Consecutive points of a scan lie close together (a scanner's profile, a camera's rows): the cloud's points
// in blocks of kCullBlock, each with the bounding box of its points, let an image skip the blocks that lie
// wholly outside its view before projecting a point of them.
constexpr size_t kCullBlock = 256;
struct PointBox {
  Eigen::Vector3f lo, hi;
  bool finite;
};

std::vector<PointBox> BlockBoxes(const Cloud& cloud, int threads) {
  const size_t n = cloud.size(), blocks = (n + kCullBlock - 1) / kCullBlock;
  std::vector<PointBox> boxes(blocks);
  const Chunks chunks(blocks, threads);
  ParallelTasks(chunks.count, threads, [&](int ci) {
    for (size_t b = chunks.begin(ci); b < chunks.end(ci); ++b) {
      PointBox& box = boxes[b];
      box.lo = box.hi = cloud.positions[b * kCullBlock];
      box.finite = true;
      for (size_t i = b * kCullBlock, e = std::min(n, (b + 1) * kCullBlock); i < e; ++i) {
        const Eigen::Vector3f& p = cloud.positions[i];
        box.finite = box.finite && p.allFinite();
        box.lo = box.lo.cwiseMin(p);
        box.hi = box.hi.cwiseMax(p);
      }
    }
  });
  return boxes;
}

// Whether no point of `box` can fall inside pinhole camera `pin`'s W x H image under the projection of
// ColourStation (point pc = R p + t in the camera frame; z > 0; for a distorted camera x^2 + y^2 <= fov_limit2
// with x = pc.x / pc.z; the pixel inside (-0.5, W - 0.5) x (-0.5, H - 0.5)). Conservative: the box's
// extremes are bounded with margins far above the rounding of the per-point arithmetic (a relative 1e-9, a
// pixel on the image bounds), so a block it rejects holds no point that the projection would accept.
bool OutsideView(const PointBox& box, const Eigen::Matrix3d& R, const Eigen::Vector3d& t, const PinholeCamera& pin,
                 bool distorted, double fov_limit2, int W, int H) {
  if (!box.finite || !(pin.fx > 0) || !(pin.fy > 0)) return false;
  const Eigen::Vector3d lo = box.lo.cast<double>(), hi = box.hi.cast<double>();
  double zlo = std::numeric_limits<double>::infinity(), zhi = -zlo;
  Eigen::Vector3d corner[8];
  double scale = t.cwiseAbs().maxCoeff();
  for (int c = 0; c < 8; ++c) {
    const Eigen::Vector3d p((c & 1) ? hi.x() : lo.x(), (c & 2) ? hi.y() : lo.y(), (c & 4) ? hi.z() : lo.z());
    scale = std::max(scale, p.cwiseAbs().maxCoeff());
    corner[c] = R * p + t;
    zlo = std::min(zlo, corner[c].z());
    zhi = std::max(zhi, corner[c].z());
  }
  // A coordinate is linear in the point: its extremes over the box are at corners, up to rounding.
  const double eps = 1e-9 * (1 + 2 * scale);
  if (zhi < -eps) return true;  // wholly behind the camera
  if (!(zlo > eps)) return false;
  // x = pc.x / pc.z with pc.z > 0 is linear-fractional: its extremes over the box are at corners too.
  Interval x{std::numeric_limits<double>::infinity(), -std::numeric_limits<double>::infinity()}, y = x;
  for (const Eigen::Vector3d& c : corner) {
    const double cx = c.x() / c.z(), cy = c.y() / c.z();
    x = {std::min(x.lo, cx), std::max(x.hi, cx)};
    y = {std::min(y.lo, cy), std::max(y.hi, cy)};
  }
  auto widen = [](Interval a) {
    const double m = 1e-9 * (1 + std::max(std::abs(a.lo), std::abs(a.hi)));
    return Interval{a.lo - m, a.hi + m};
  };
  x = widen(x);
  y = widen(y);
  if (!std::isfinite(x.lo) || !std::isfinite(x.hi) || !std::isfinite(y.lo) || !std::isfinite(y.hi)) return false;
  Interval u, v;
  if (distorted) {
    // Only points within the field-of-view limit are projected.
    if (Square(x).lo + Square(y).lo > fov_limit2 * (1 + 1e-9)) return true;
    const double a = std::sqrt(fov_limit2) * (1 + 1e-9);
    x = {std::max(x.lo, -a), std::min(x.hi, a)};
    y = {std::max(y.lo, -a), std::min(y.hi, a)};
    if (x.lo > x.hi || y.lo > y.hi) return true;
    const double k1 = pin.distortion[0], k2 = pin.distortion[1], p1 = pin.distortion[2], p2 = pin.distortion[3],
                 k3 = pin.distortion[4];
    const Interval x2 = Square(x), y2 = Square(y), xy = x * y;
    const Interval r2 = x2 + y2;
    const Interval radial = 1.0 + r2 * (k1 + r2 * (k2 + k3 * r2));
    const Interval xd = x * radial + (2 * p1) * xy + p2 * (r2 + 2.0 * x2);
    const Interval yd = y * radial + p1 * (r2 + 2.0 * y2) + (2 * p2) * xy;
    u = pin.cx + pin.fx * widen(xd);
    v = pin.cy + pin.fy * widen(yd);
  } else {
    u = pin.cx + pin.fx * x;
    v = pin.cy + pin.fy * y;
  }
  return u.hi < -1.5 || v.hi < -1.5 || u.lo > W + 0.5 || v.lo > H + 0.5;
}

}  // namespace

void PixelPointMap::Reset(int width, int height) {
  width_ = std::max(0, width);
  height_ = std::max(0, height);
  AssignLarge(&index_, size_t(width_) * height_, int32_t(-1));
  AssignLarge(&depth_, size_t(width_) * height_, std::numeric_limits<float>::infinity());
}

void TextureOptions::Check() const {
  auto bad = [](const std::string& what) { throw InputError("texture options: " + what); };
  if (!(occlusion_abs_m >= 0) || !std::isfinite(occlusion_abs_m)) bad("occlusion_abs_m must be >= 0");
  if (!(occlusion_rel >= 0) || !std::isfinite(occlusion_rel)) bad("occlusion_rel must be >= 0");
  if (splat_radius_px < 0 || splat_radius_px > 16) bad("splat_radius_px must be between 0 and 16");
  if (!(lookup_radius_px >= 0) || !std::isfinite(lookup_radius_px)) bad("lookup_radius_px must be >= 0");
  if (threads < 0) bad("threads must be 0 (all cores) or positive");
}

int32_t PixelPointMap::PointAt(double u, double v, double radius_px) const {
  if (width_ <= 0 || height_ <= 0 || !std::isfinite(u) || !std::isfinite(v)) return -1;
  const int cx = static_cast<int>(std::floor(u + 0.5)), cy = static_cast<int>(std::floor(v + 0.5));
  if (cx >= 0 && cy >= 0 && cx < width_ && cy < height_) {
    const int32_t here = index_[size_t(cy) * width_ + cx];
    if (here >= 0) return here;
  }
  if (!(radius_px > 0)) return -1;
  const int r = static_cast<int>(std::ceil(radius_px));
  const double r2 = radius_px * radius_px;
  int32_t best = -1;
  double best_d2 = std::numeric_limits<double>::infinity();
  for (int y = std::max(0, cy - r); y <= std::min(height_ - 1, cy + r); ++y) {
    for (int x = std::max(0, cx - r); x <= std::min(width_ - 1, cx + r); ++x) {
      const int32_t idx = index_[size_t(y) * width_ + x];
      if (idx < 0) continue;
      const double d2 = (x - u) * (x - u) + (y - v) * (y - v);
      if (d2 <= r2 && d2 < best_d2) {
        best_d2 = d2;
        best = idx;
      }
    }
  }
  return best;
}

TextureMaps ColourStation(const Project& project, Station& station, const TextureOptions& options, JobControl* job) {
  options.Check();
  Cloud& cloud = station.cloud;
  const size_t n = cloud.size();
  const size_t n_images = station.images.size();
  const int threads = ThreadCount(options.threads);
  if (n >= size_t(std::numeric_limits<int32_t>::max())) {
    throw InputError("station '" + station.id + "': too many points to colour (" + std::to_string(n) + ")");
  }

  // Check every image before any work.
  std::vector<const Camera*> cams(n_images, nullptr);
  for (size_t k = 0; k < n_images; ++k) {
    const StationImage& im = station.images[k];
    if (im.scan_grid) {
      if (station.grid.empty()) {
        throw InputError("station '" + station.id + "': image " + std::to_string(k) +
                         " is the scan's grid, but the station's cloud has none");
      }
      continue;
    }
    const std::string who = "station '" + station.id + "': image " + im.path;
    auto it = project.cameras.find(im.camera);
    if (it == project.cameras.end()) throw InputError(who + ": unknown camera '" + im.camera + "'");
    cams[k] = &it->second;
    if (im.image.empty()) throw InputError(who + ": the image is not loaded");
    if (im.image.type() != CV_8UC3) throw InputError(who + ": the image must be 8-bit BGR");
    if (im.image.cols != cams[k]->width() || im.image.rows != cams[k]->height()) {
      throw InputError(who + " is " + std::to_string(im.image.cols) + "x" + std::to_string(im.image.rows) +
                       " but camera '" + im.camera + "' is " + std::to_string(cams[k]->width()) + "x" +
                       std::to_string(cams[k]->height()));
    }
  }

  TextureMaps maps;
  const bool point_maps = options.point_maps;
  if (point_maps) {
    AssignLarge(&maps.point_image, n, int32_t(-1));
    AssignLarge(&maps.point_u, n, std::numeric_limits<float>::quiet_NaN());
    AssignLarge(&maps.point_v, n, std::numeric_limits<float>::quiet_NaN());
  }
  maps.image_maps.resize(n_images);
  maps.visible_points.assign(n_images, 0);
  std::vector<float> best_score;
  AssignLarge(&best_score, n, -std::numeric_limits<float>::infinity());
  // Each chunk keeps its projected points (projection and index, in index order) between the passes, so a
  // point is projected once an image; the chunks' buffers are reused from image to image.
  const Chunks chunks(n, threads);
  std::vector<std::vector<RowPoint>> projected(chunks.count);
  const std::vector<PointBox> boxes = BlockBoxes(cloud, threads);
  const float tol_abs = static_cast<float>(options.occlusion_abs_m);
  const float tol_rel = static_cast<float>(options.occlusion_rel);
  const int splat = options.splat_radius_px;
  const bool has_normals = cloud.HasNormals();
  const float inf = std::numeric_limits<float>::infinity();
  // Work buffers reused across images.
  std::vector<RowPoint> order;
  std::vector<float> best_d2;
  // Points no image sees keep their colour, or get grey. The cloud changes only at the end, so a
  // cancelled job leaves it as it was.
  std::vector<Rgb> colors = cloud.HasColors() ? cloud.colors : std::vector<Rgb>(n, Rgb{128, 128, 128});

  for (size_t k = 0; k < n_images; ++k) {
    CheckCancel(job);
    ReportProgress(job, double(k) / std::max<size_t>(1, n_images), "colouring station " + station.id);
    if (station.images[k].scan_grid) {
      // The scan's own grid: every pixel is its point, seen by construction.
      ScanPanorama pano = MakeScanPanorama(cloud, station.grid);
      maps.image_maps[k] = std::move(pano.map);
      const PixelPointMap& m = maps.image_maps[k];
      size_t seen = 0;
      for (int y = 0; y < m.height(); ++y)
        for (int x = 0; x < m.width() - pano.wrap_columns; ++x) seen += m.At(x, y) >= 0 ? 1 : 0;
      maps.visible_points[k] = seen;
      continue;
    }
    const Camera& cam = *cams[k];
    const int W = cam.width(), H = cam.height();
    const Mat4 camera_from_station = InverseRigid(station.images[k].station_from_camera);
    // Poses are in the file's frame; the points are held minus the cloud's shift.
    const Eigen::Matrix3d R = camera_from_station.topLeftCorner<3, 3>();
    const Eigen::Vector3d t = camera_from_station.topRightCorner<3, 1>() + R * cloud.shift;
    const PinholeCamera* pin = cam.pinhole();
    const bool distorted = pin && pin->HasDistortion();
    const double fov_limit2 =
        pin ? 4.0 * ((double(W) * W) / (pin->fx * pin->fx) + (double(H) * H) / (pin->fy * pin->fy)) : 0.0;
    // Point i's projection into this image; false when it does not fall inside it. The depth is
    // what the model's z-buffer compares (z for the pinhole, the range for the panoramas).
    auto project = [&](size_t i, Projection* pr) {
      const Eigen::Vector3d pc = R * cloud.positions[i].cast<double>() + t;
      double u, v, depth;
      if (pin) {
        if (!(pc.z() > 0)) return false;
        const double x = pc.x() / pc.z(), y = pc.y() / pc.z();
        if (distorted) {
          // Far outside the field of view the distortion polynomial folds back; reject those.
          if (x * x + y * y > fov_limit2) return false;
          const Eigen::Vector2d px = pin->NormalizedToPixel({x, y});
          u = px.x();
          v = px.y();
        } else {
          u = pin->fx * x + pin->cx;
          v = pin->fy * y + pin->cy;
        }
        depth = pc.z();
      } else {
        Eigen::Vector2d px;
        if (!cam.Project(pc, &px, &depth)) return false;
        u = px.x();
        v = px.y();
      }
      if (!(u > -0.5 && v > -0.5 && u < W - 0.5 && v < H - 0.5)) return false;
      pr->u = static_cast<float>(u);
      pr->v = static_cast<float>(v);
      pr->z = static_cast<float>(depth);
      const int px = std::min(W - 1, int(u + 0.5)), py = std::min(H - 1, int(v + 0.5));
      pr->pix = py * W + px;
      return true;
    };

    // 1. Project (the blocks wholly outside a pinhole's view skipped), and count the projected points per
    //    pixel row in each chunk.
    std::vector<std::vector<uint32_t>> row_hist(chunks.count);
    ParallelTasks(chunks.count, threads, [&](int ci) {
      std::vector<uint32_t>& hist = row_hist[ci];
      hist.assign(H, 0);
      std::vector<RowPoint>& mine = projected[ci];
      mine.clear();
      Projection pr;
      for (size_t i = chunks.begin(ci), e = chunks.end(ci); i < e;) {
        const size_t block = i / kCullBlock, block_end = std::min(e, (block + 1) * kCullBlock);
        if (pin && OutsideView(boxes[block], R, t, *pin, distorted, fov_limit2, W, H)) {
          i = block_end;
          continue;
        }
        for (; i < block_end; ++i) {
          if (!project(i, &pr)) continue;
          mine.push_back(RowPoint{pr, static_cast<uint32_t>(i)});
          ++hist[pr.pix / W];
        }
      }
    });
    CheckCancel(job);

    // 2. Order the projected points by pixel row (then by index), so that the z-buffer and the
    //    maps are filled row by row with the rows in cache.
    std::vector<uint32_t> row_begin(H + 1);
    std::vector<std::vector<uint32_t>> chunk_start(chunks.count, std::vector<uint32_t>(H));
    {
      uint32_t running = 0;
      for (int y = 0; y < H; ++y) {
        row_begin[y] = running;
        for (int ci = 0; ci < chunks.count; ++ci) {
          chunk_start[ci][y] = running;
          running += row_hist[ci][y];
        }
      }
      row_begin[H] = running;
    }
    order.resize(row_begin[H]);
    ParallelTasks(chunks.count, threads, [&](int ci) {
      std::vector<uint32_t>& next = chunk_start[ci];
      for (const RowPoint& rp : projected[ci]) order[next[rp.p.pix / W]++] = rp;
    });
    // Bands of rows holding similar numbers of points, one task each.
    const int bands = std::max(1, std::min(H, threads * 2));
    std::vector<int> band_y(bands + 1, H);
    band_y[0] = 0;
    for (int b = 1, y = 0; b < bands; ++b) {
      const uint64_t target = uint64_t(row_begin[H]) * b / bands;
      while (y < H && row_begin[y] < target) ++y;
      band_y[b] = std::max(y, band_y[b - 1]);
    }

    // 3. Z-buffer: each band writes only its own rows, from the points whose splat reaches them.
    PixelPointMap& map = maps.image_maps[k];
    map.Reset(W, H);
    std::vector<float>& zbuf = map.depth();
    ParallelTasks(bands, threads, [&](int b) {
      const int y0 = band_y[b], y1 = band_y[b + 1];
      if (y0 >= y1) return;
      const uint32_t first = row_begin[std::max(0, y0 - splat)], last = row_begin[std::min(H, y1 + splat)];
      for (uint32_t o = first; o < last; ++o) {
        const Projection& pr = order[o].p;
        const int py = pr.pix / W, px = pr.pix - py * W;
        const int ya = std::max(y0, py - splat), yb = std::min(y1 - 1, py + splat);
        const int xa = std::max(0, px - splat), xb = std::min(W - 1, px + splat);
        for (int y = ya; y <= yb; ++y) {
          float* row = zbuf.data() + size_t(y) * W;
          for (int x = xa; x <= xb; ++x) row[x] = std::min(row[x], pr.z);
        }
      }
    });
    CheckCancel(job);

    // 4. Visibility and pixel -> point: the visible point whose projection is nearest the pixel
    //    centre (lower index on ties, as points come in index order within a row). Best view per
    //    point: the score is 1 at the image centre, 0 at the corners, scaled by how frontal the
    //    view is when the cloud has normals; strictly better wins, so the lower image index keeps a
    //    tie. A point lies in one row, so one band writes it.
    AssignLarge(&best_d2, size_t(W) * H, inf);
    std::vector<size_t> band_visible(bands, 0);
    const cv::Mat& image = station.images[k].image;
    const Eigen::Vector3d cam_centre = station.images[k].station_from_camera.topRightCorner<3, 1>() - cloud.shift;
    ParallelTasks(bands, threads, [&](int b) {
      size_t count = 0;
      for (uint32_t o = row_begin[band_y[b]]; o < row_begin[band_y[b + 1]]; ++o) {
        const uint32_t i = order[o].index;
        const Projection& pr = order[o].p;
        const float front = zbuf[pr.pix];
        if (pr.z > front + tol_abs + tol_rel * front) continue;
        ++count;
        const int py = pr.pix / W, px = pr.pix - py * W;
        const float du = pr.u - px, dv = pr.v - py;
        const float d2 = du * du + dv * dv;
        if (d2 < best_d2[pr.pix]) {
          best_d2[pr.pix] = d2;
          map.At(px, py) = static_cast<int32_t>(i);
        }
        double score = cam.Centrality(Eigen::Vector2d(pr.u, pr.v));
        if (has_normals) {
          const Eigen::Vector3d ray = (cam_centre - cloud.positions[i].cast<double>()).normalized();
          const double c = std::abs(ray.dot(cloud.normals[i].cast<double>().normalized()));
          if (std::isfinite(c)) score *= 0.25 + 0.75 * c;
        }
        const float sc = static_cast<float>(score);
        if (sc > best_score[i]) {
          best_score[i] = sc;
          if (point_maps) {
            maps.point_image[i] = static_cast<int32_t>(k);
            maps.point_u[i] = pr.u;
            maps.point_v[i] = pr.v;
          }
          // Sampled here, in row order, while the image rows are in cache.
          colors[i] = SampleBilinear(image, pr.u, pr.v);
        }
      }
      band_visible[b] = count;
    });
    for (size_t v : band_visible) maps.visible_points[k] += v;
  }
  CheckCancel(job);

  // A point an image sees has a finite score (Centrality is finite inside the image).
  for (float sc : best_score) maps.coloured_points += sc > -inf ? 1 : 0;
  cloud.colors.swap(colors);
  ReportProgress(job, 1.0, "colouring station " + station.id);
  return maps;
}

}  // namespace stationreg

namespace stationreg {
namespace {

constexpr double kTwoPi = 6.28318530717958647692;

double WrapAngle(double a) {
  while (a > kTwoPi / 2) a -= kTwoPi;
  while (a <= -kTwoPi / 2) a += kTwoPi;
  return a;
}

// A representative direction per grid line: the first measured point's angle along it.
struct GridOrientation {
  bool flip_rows = false;       // row 0 is the bottom: flip so that up is up
  bool mirror_columns = false;  // azimuth grows with the column: mirror so that it falls to the right
  bool full_circle = false;
};

GridOrientation Orient(const Cloud& cloud, const ScanGrid& g) {
  GridOrientation o;
  auto az = [&](int32_t i) {
    const auto& p = cloud.positions[i];
    return std::atan2(double(p.y()), double(p.x()));
  };
  auto el = [&](int32_t i) {
    const auto& p = cloud.positions[i];
    return std::atan2(double(p.z()), std::hypot(double(p.x()), double(p.y())));
  };
  // Rows: elevation against row index, summed over the columns.
  double drow = 0;
  const int cstep = std::max(1, g.columns / 256);
  for (int c = 0; c < g.columns; c += cstep) {
    int32_t first = -1, last = -1;
    int rf = 0, rl = 0;
    for (int r = 0; r < g.rows; ++r) {
      const int32_t i = g.At(r, c);
      if (i < 0) continue;
      if (first < 0) {
        first = i;
        rf = r;
      }
      last = i;
      rl = r;
    }
    if (first >= 0 && rl > rf) drow += el(last) - el(first);
  }
  o.flip_rows = drow > 0;
  // Columns: the azimuth's wrapped steps between consecutive columns with a point in a common row.
  double turn = 0;
  int steps = 0;
  double prev = 0;
  bool have_prev = false;
  int prev_c = 0;
  for (int c = 0; c < g.columns; ++c) {
    int32_t any = -1;
    for (int r = g.rows / 2, k = 0; k < g.rows && any < 0; ++k) {
      const int rr = (r + ((k & 1) ? -(k + 1) / 2 : k / 2) + g.rows) % g.rows;
      any = g.At(rr, c);
    }
    if (any < 0) continue;
    const double a = az(any);
    if (have_prev) {
      // Steps over gaps are spread over the columns they span.
      turn += WrapAngle(a - prev);
      steps += c - prev_c;
    }
    prev = a;
    prev_c = c;
    have_prev = true;
  }
  o.mirror_columns = turn > 0;
  if (steps > 0) {
    const double per = std::abs(turn) / steps;
    // Full circle: the columns at that step span 360 degrees (within one percent).
    o.full_circle = per * g.columns >= kTwoPi * 0.99;
  }
  return o;
}

}  // namespace

ScanPanorama MakeScanPanorama(const Cloud& cloud, const ScanGrid& g) {
  ScanPanorama out;
  if (g.empty()) return out;
  const GridOrientation o = Orient(cloud, g);
  out.wrap_columns = o.full_circle ? std::min(128, g.columns / 4) : 0;
  const int W = g.columns + out.wrap_columns, H = g.rows;
  out.map.Reset(W, H);
  out.image = cv::Mat(H, W, CV_8UC3, cv::Scalar(0, 0, 0));

  // Grey levels: intensity stretched over its 1st-99th percentile, else colour, else log range.
  const size_t n = cloud.size();
  std::vector<float> value;
  const bool use_intensity = cloud.HasIntensity();
  const bool use_colour = !use_intensity && cloud.HasColors();
  if (!use_colour) {
    value.resize(n);
    for (size_t i = 0; i < n; ++i) {
      value[i] = use_intensity ? cloud.intensity[i] : std::log1p(cloud.positions[i].norm());
    }
  }
  float lo = 0, hi = 1;
  if (!value.empty()) {
    std::vector<float> sample;
    const size_t step = std::max<size_t>(1, n / 100000);
    for (size_t i = 0; i < n; i += step)
      if (std::isfinite(value[i])) sample.push_back(value[i]);
    if (!sample.empty()) {
      auto at = [&](double q) {
        const size_t k = std::min(sample.size() - 1, size_t(q * (sample.size() - 1)));
        std::nth_element(sample.begin(), sample.begin() + k, sample.end());
        return sample[k];
      };
      lo = at(0.01);
      hi = at(0.99);
      if (!(hi > lo)) hi = lo + 1;
    }
  }
  std::vector<float>& depth = out.map.depth();
  for (int y = 0; y < H; ++y) {
    const int r = o.flip_rows ? g.rows - 1 - y : y;
    uint8_t* row = out.image.ptr<uint8_t>(y);
    for (int x = 0; x < W; ++x) {
      const int xc = x % g.columns;
      const int c = o.mirror_columns ? g.columns - 1 - xc : xc;
      const int32_t i = g.At(r, c);
      if (i < 0 || size_t(i) >= n) continue;
      out.map.At(x, y) = i;
      depth[size_t(y) * W + x] = cloud.positions[i].norm();
      if (use_colour) {
        const Rgb& rgb = cloud.colors[i];
        row[3 * x] = rgb[2];
        row[3 * x + 1] = rgb[1];
        row[3 * x + 2] = rgb[0];
      } else {
        const float t = std::clamp((value[i] - lo) / (hi - lo), 0.0f, 1.0f);
        const uint8_t v = static_cast<uint8_t>(1 + std::lround(t * 254));  // 0 stays "no return"
        row[3 * x] = row[3 * x + 1] = row[3 * x + 2] = v;
      }
    }
  }
  return out;
}

}  // namespace stationreg
