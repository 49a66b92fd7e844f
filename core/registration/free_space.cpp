// The free-space test from a sensor model (see free_space.h).
#include "core/registration/free_space.h"

#include <Eigen/Dense>
#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <numeric>
#include <unordered_map>

#include "core/common/error.h"
#include "core/common/parallel_for.h"

namespace stationreg {
namespace {

constexpr float kNone = std::numeric_limits<float>::infinity();
// The most direction bins a view holds (8 MB a view): below it, bins follow the cloud's angular spacing.
constexpr double kMaxBins = 1 << 21;

// Float coordinates resolve about 1e-7 of their magnitude; positions from scanner files are rounded to about
// 0.1 mm: the floor of any tolerance.
double ResolutionFloor(double range) { return 1e-4 + 1e-6 * range; }

double Median(std::vector<double> v) {
  if (v.empty()) return 0;
  const size_t m = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + m, v.end());
  return v[m];
}

// Union-find over cluster cells.
struct Dsu {
  std::vector<int> parent;
  explicit Dsu(size_t n) : parent(n) { std::iota(parent.begin(), parent.end(), 0); }
  int Find(int a) {
    while (parent[a] != a) a = parent[a] = parent[parent[a]];
    return a;
  }
  void Unite(int a, int b) {
    a = Find(a);
    b = Find(b);
    if (a != b) parent[std::max(a, b)] = std::min(a, b);  // the lower index is the root: deterministic
  }
};

uint64_t PackCell(int64_t x, int64_t y, int64_t z) {
  const uint64_t m = (uint64_t(1) << 21) - 1;
  return ((uint64_t(x) & m) << 42) | ((uint64_t(y) & m) << 21) | (uint64_t(z) & m);
}

}  // namespace

void FreeSpaceOptions::Check() const {
  auto req = [](bool ok, const char* what) {
    if (!ok) throw InputError(std::string("free-space options: ") + what);
  };
  req(std::isfinite(k_sigma) && k_sigma > 0, "k_sigma must be > 0");
  req(std::isfinite(max_incidence_deg) && max_incidence_deg > 0 && max_incidence_deg < 90,
      "max_incidence_deg must be in (0, 90)");
  req(max_points >= 100, "max_points must be >= 100");
  req(min_cluster_points >= 1, "min_cluster_points must be >= 1");
  req(std::isfinite(max_cluster_share) && max_cluster_share > 0 && max_cluster_share <= 1,
      "max_cluster_share must be in (0, 1]");
  req(std::isfinite(change_depth_factor) && change_depth_factor >= 1, "change_depth_factor must be >= 1");
}

RangeNoise EstimateRangeNoise(const Cloud& cloud, const Eigen::Vector3d& origin, const std::vector<Plane>& planes,
                              const RangeNoise& fallback) {
  // Residuals of plane inliers about the median of their patch (cells of kPatch on the plane): the noise of
  // single ranges, without the plane's flatness over metres. 10 cm is small against the waves of built
  // surfaces and holds several points of any survey scan.
  constexpr double kPatch = 0.10;
  constexpr size_t kPerPlane = 4000, kMinPerPatch = 4, kMinSamples = 200;
  // Up to 75 degrees from square-on: beyond it the footprint's spread swamps the range noise.
  constexpr double kMinCosIncidence = 0.26;
  // Within about 30 degrees the footprint adds little: the range model is fitted there.
  constexpr double kSquareOnCos = 0.85;
  struct Sample {
    double range, residual, tan_inc;
  };
  std::vector<Sample> samples;
  for (const Plane& pl : planes) {
    Vec3 e1, e2;
    {
      const Vec3 a = std::abs(pl.normal.x()) < 0.9 ? Vec3::UnitX() : Vec3::UnitY();
      e1 = pl.normal.cross(a).normalized();
      e2 = pl.normal.cross(e1);
    }
    const size_t step = std::max<size_t>(1, pl.inliers.size() / kPerPlane);
    std::unordered_map<uint64_t, std::vector<Sample>> patches;
    std::vector<uint64_t> order;  // patches in the order first met (deterministic)
    for (size_t k = 0; k < pl.inliers.size(); k += step) {
      const uint32_t i = pl.inliers[k];
      if (i >= cloud.size()) continue;
      const Vec3 p = cloud.positions[i].cast<double>();
      if (!p.allFinite()) continue;
      const Vec3 q = p - pl.centroid;
      const uint64_t key = PackCell(static_cast<int64_t>(std::floor(q.dot(e1) / kPatch)),
                                    static_cast<int64_t>(std::floor(q.dot(e2) / kPatch)), 0);
      // The noise is along the ray; off the plane it shows times the cosine of the incidence. Grazing returns
      // (where that cosine is small and the footprint's own spread dominates) are left out.
      const Vec3 ray = p - origin;
      const double range = ray.norm();
      if (!(range > 1e-6)) continue;
      const double cos_inc = std::abs(pl.normal.dot(ray)) / range;
      if (cos_inc < kMinCosIncidence) continue;
      auto& v = patches[key];
      if (v.empty()) order.push_back(key);
      v.push_back({range, pl.SignedDistance(p) / cos_inc, std::sqrt(1 - cos_inc * cos_inc) / cos_inc});
    }
    for (uint64_t key : order) {
      const auto& v = patches[key];
      if (v.size() < kMinPerPatch) continue;
      double mean = 0;
      for (const Sample& rr : v) mean += rr.residual;
      mean /= static_cast<double>(v.size());
      // Residual about the patch mean, scaled back for the mean's own share of the variance.
      const double scale = std::sqrt(static_cast<double>(v.size()) / (v.size() - 1));
      for (const Sample& rr : v) samples.push_back({rr.range, (rr.residual - mean) * scale, rr.tan_inc});
    }
  }
  std::vector<Sample> oblique;
  {
    std::vector<Sample> square_on;
    const double tan_square_on = std::sqrt(1 - kSquareOnCos * kSquareOnCos) / kSquareOnCos;
    for (const Sample& x : samples) (x.tan_inc <= tan_square_on ? square_on : oblique).push_back(x);
    samples.swap(square_on);
  }
  if (samples.size() < kMinSamples) {
    RangeNoise n = fallback;
    n.source = "default (" + std::to_string(samples.size()) + " plane points, too few to estimate)";
    return n;
  }
  std::sort(samples.begin(), samples.end(), [](const Sample& a, const Sample& b) {
    return a.range < b.range || (a.range == b.range && a.residual < b.residual);
  });
  // Robust spread (1.4826 x median absolute deviation) in up to eight range bands of equal counts.
  const size_t bands = std::min<size_t>(8, samples.size() / 100);
  std::vector<double> br, bs, bw;
  for (size_t b = 0; b < bands; ++b) {
    const size_t lo = samples.size() * b / bands, hi = samples.size() * (b + 1) / bands;
    std::vector<double> r, a;
    for (size_t i = lo; i < hi; ++i) {
      r.push_back(samples[i].range);
      a.push_back(std::abs(samples[i].residual));
    }
    br.push_back(Median(r));
    bs.push_back(1.4826 * Median(a));
    bw.push_back(static_cast<double>(hi - lo));
  }
  // Weighted least squares sigma = a + b r + c r^2 with every term >= 0: a time-of-flight or phase scanner's
  // noise grows about linearly with range, a triangulating depth camera's with its square (the disparity's
  // error spreads over z^2 / (focal length x baseline)); the data choose. Every subset of the three terms is
  // solved and the best fit whose coefficients are all >= 0 is kept (the non-negative least squares optimum).
  RangeNoise n;
  {
    double best_cost = std::numeric_limits<double>::infinity();
    Eigen::Vector3d best = Eigen::Vector3d::Zero();
    for (int mask = 1; mask < 8; ++mask) {
      std::vector<int> terms;
      for (int t = 0; t < 3; ++t)
        if (mask & (1 << t)) terms.push_back(t);
      if (terms.size() > br.size()) continue;
      Eigen::MatrixXd A(br.size(), terms.size());
      Eigen::VectorXd y(br.size());
      for (size_t b = 0; b < br.size(); ++b) {
        const double w = std::sqrt(bw[b]);
        for (size_t t = 0; t < terms.size(); ++t) A(b, t) = w * std::pow(br[b], terms[t]);
        y(b) = w * bs[b];
      }
      const Eigen::VectorXd x = A.colPivHouseholderQr().solve(y);
      if (!x.allFinite() || (x.array() < 0).any()) continue;
      const double cost = (A * x - y).squaredNorm();
      // A term adds to the fit only when it lowers the residual: ties keep the fewer terms (lower mask first).
      if (cost < best_cost * (1 - 1e-9)) {
        best_cost = cost;
        best.setZero();
        for (size_t t = 0; t < terms.size(); ++t) best(terms[t]) = x(t);
      }
    }
    n.sigma_m = best(0);
    n.per_m = best(1);
    n.per_m2 = best(2);
  }
  if (!n.Valid()) {
    n = fallback;
    n.source = "default (plane residuals are zero)";
    return n;
  }
  // The footprint's share from the oblique returns: their robust spread beyond the range model, against
  // r tan(incidence), in bands of equal counts; the median over the bands.
  if (oblique.size() >= kMinSamples) {
    std::sort(oblique.begin(), oblique.end(), [](const Sample& a, const Sample& b) {
      const double ua = a.range * a.tan_inc, ub = b.range * b.tan_inc;
      return ua < ub || (ua == ub && a.residual < b.residual);
    });
    const size_t ob = std::min<size_t>(8, oblique.size() / 100);
    std::vector<double> f;
    for (size_t b = 0; b < ob; ++b) {
      const size_t lo = oblique.size() * b / ob, hi = oblique.size() * (b + 1) / ob;
      std::vector<double> a, u, base;
      for (size_t i = lo; i < hi; ++i) {
        a.push_back(std::abs(oblique[i].residual));
        u.push_back(oblique[i].range * oblique[i].tan_inc);
        base.push_back(n.Sigma(oblique[i].range));
      }
      const double s = 1.4826 * Median(a), s0 = Median(base), um = Median(u);
      f.push_back(um > 0 && s > s0 ? std::sqrt(s * s - s0 * s0) / um : 0.0);
    }
    n.footprint_rad = Median(f);
  }
  n.source = "plane residuals, " + std::to_string(samples.size() + oblique.size()) + " points";
  return n;
}

StationView::StationView(const Cloud& cloud, const Eigen::Vector3d& origin, const RangeNoise& noise,
                         double viewpoint_spread_m)
    : origin_(origin), noise_(noise), viewpoint_spread_(std::max(0.0, viewpoint_spread_m)) {
  // The statistics of the view (mean direction, covered solid angle) come from an even share of a large cloud
  // (every stride-th point, at least kStatPoints of them); the bins' nearest ranges from every point.
  constexpr size_t kStatPoints = size_t{1} << 21;
  const size_t stride = std::max<size_t>(1, cloud.size() / kStatPoints);
  auto valid = [&](const Eigen::Vector3f& pf, Vec3* d, double* r) {
    *d = pf.cast<double>() - origin_;
    *r = d->norm();
    return *r > 1e-6 && std::isfinite(*r);
  };
  // A directional sensor (a depth camera looks along its z) is turned so that its mean direction lies on the
  // equator of the spherical bins, where they are square; a scanner that sees all around keeps its frame.
  Vec3 mean = Vec3::Zero();
  size_t n = 0, sampled = 0;
  for (size_t i = 0; i < cloud.size(); i += stride) {
    Vec3 d;
    double r;
    if (!valid(cloud.positions[i], &d, &r)) continue;
    mean += d / r;
    ++sampled;
  }
  if (stride == 1) {
    n = sampled;
  } else {
    for (const auto& pf : cloud.positions) {
      const Vec3 d = pf.cast<double>() - origin_;
      const double r2 = d.squaredNorm();
      n += r2 > 1e-12 && std::isfinite(r2) ? 1 : 0;
    }
  }
  // Directional: nearly every return within 80 degrees of the mean direction (a scanner that sees all
  // around, whose mean direction merely leans towards the ground, keeps its frame, poles up and down).
  bool directional = false;
  if (sampled > 0 && mean.norm() > 1e-9) {
    const Vec3 m = mean.normalized();
    size_t outside = 0;
    for (size_t i = 0; i < cloud.size(); i += stride) {
      Vec3 d;
      double r;
      if (!valid(cloud.positions[i], &d, &r)) continue;
      if (d.dot(m) < std::cos(80.0 * M_PI / 180) * r) ++outside;
    }
    directional = outside <= sampled / 100;
  }
  if (directional) {
    const Vec3 x = mean.normalized();
    Vec3 up = std::abs(x.z()) < 0.9 ? Vec3::UnitZ() : Vec3::UnitY();
    const Vec3 y = up.cross(x).normalized();
    const Vec3 z = x.cross(y);
    view_from_station_.row(0) = x.transpose();
    view_from_station_.row(1) = y.transpose();
    view_from_station_.row(2) = z.transpose();
  }
  // Angular spacing: the solid angle the cloud covers (occupied 1-degree cells) over its point count.
  {
    const int ca = 360, ce = 180;
    std::vector<char> occ(ca * ce, 0);
    for (size_t i = 0; i < cloud.size(); i += stride) {
      const Vec3 d = view_from_station_ * (cloud.positions[i].cast<double>() - origin_);
      const double r = d.norm();
      if (!(r > 1e-6) || !std::isfinite(r)) continue;
      const int a = std::clamp(static_cast<int>((std::atan2(d.y(), d.x()) + M_PI) / (2 * M_PI) * ca), 0, ca - 1);
      const int e =
          std::clamp(static_cast<int>((std::asin(std::clamp(d.z() / r, -1.0, 1.0)) + M_PI / 2) / M_PI * ce), 0, ce - 1);
      occ[e * ca + a] = 1;
    }
    double omega = 0;
    const double cell = M_PI / 180;
    for (int e = 0; e < ce; ++e) {
      const double el = -M_PI / 2 + (e + 0.5) * cell;
      for (int a = 0; a < ca; ++a)
        if (occ[e * ca + a]) omega += std::cos(el) * cell * cell;
    }
    spacing_ = n > 0 ? std::sqrt(std::max(omega, 1e-12) / static_cast<double>(n)) : cell;
  }
  // Bins of 1.5 spacings hold about two rays each; no finer than kMaxBins allows over the sphere.
  bin_ = std::max(1.5 * spacing_, std::sqrt(4 * M_PI / kMaxBins));
  bin_ = std::min(bin_, 5 * M_PI / 180);
  naz_ = static_cast<int>(std::ceil(2 * M_PI / bin_));
  nel_ = static_cast<int>(std::ceil(M_PI / bin_));
  nearest_.assign(static_cast<size_t>(naz_) * nel_, kNone);
  {
    // Each chunk its own minima, merged (a minimum is the same in any order).
    const int chunks = std::max(1, std::min(ResolveThreads(0), 8));
    std::vector<std::vector<float>> part(chunks);
    ParallelChunks(
        cloud.size(), chunks,
        [&](size_t b, size_t e, int c) {
          std::vector<float>& mine = c == 0 ? nearest_ : part[c];
          if (c != 0) mine.assign(nearest_.size(), kNone);
          for (size_t i = b; i < e; ++i) {
            const Vec3 d = cloud.positions[i].cast<double>() - origin_;
            const int bin = Bin(d);
            if (bin < 0) continue;
            mine[bin] = std::min(mine[bin], static_cast<float>(d.norm()));
          }
        },
        size_t{1} << 18);
    for (int c = 1; c < chunks; ++c)
      if (!part[c].empty())
        for (size_t k = 0; k < nearest_.size(); ++k) nearest_[k] = std::min(nearest_[k], part[c][k]);
  }
  lo_.assign(nearest_.size(), kNone);
  hi_.assign(nearest_.size(), -kNone);
  for (int e = 0; e < nel_; ++e)
    for (int a = 0; a < naz_; ++a) {
      float lo = kNone, hi = -kNone;
      for (int de = -1; de <= 1; ++de) {
        const int ee = e + de;
        if (ee < 0 || ee >= nel_) continue;
        for (int da = -1; da <= 1; ++da) {
          const int aa = (a + da + naz_) % naz_;
          const float v = nearest_[static_cast<size_t>(ee) * naz_ + aa];
          if (v == kNone) continue;
          lo = std::min(lo, v);
          hi = std::max(hi, v);
        }
      }
      lo_[static_cast<size_t>(e) * naz_ + a] = lo;
      hi_[static_cast<size_t>(e) * naz_ + a] = hi;
    }
}

int StationView::Bin(const Eigen::Vector3d& station_d) const {
  const Vec3 d = view_from_station_ * station_d;
  const double r = d.norm();
  if (!(r > 1e-6) || !std::isfinite(r)) return -1;
  const double az = std::atan2(d.y(), d.x());
  const double el = std::asin(std::clamp(d.z() / r, -1.0, 1.0));
  const int a = std::clamp(static_cast<int>((az + M_PI) / (2 * M_PI) * naz_), 0, naz_ - 1);
  const int e = std::clamp(static_cast<int>((el + M_PI / 2) / M_PI * nel_), 0, nel_ - 1);
  return e * naz_ + a;
}

Eigen::Vector3d StationView::BinPoint(int e, int a) const {
  const double az = (a + 0.5) / naz_ * 2 * M_PI - M_PI, el = (e + 0.5) / nel_ * M_PI - M_PI / 2;
  const Vec3 d(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
  return origin_ +
         view_from_station_.transpose() * d * static_cast<double>(nearest_[static_cast<size_t>(e) * naz_ + a]);
}

StationView::Surface StationView::SurfaceAt(const Eigen::Vector3d& p) const {
  Surface out;
  const int b = Bin(p - origin_);
  if (b < 0 || nearest_[b] == kNone) return out;
  const int e = b / naz_, a = b % naz_;
  const float r0 = nearest_[b];
  // Neighbours on the same surface: within what a surface at 85 degrees incidence changes over one bin
  // (tan 85 = 11.4), plus the noise.
  const double reach = 12.0 * bin_ * r0 + 6 * noise_.Sigma(r0);
  std::vector<Vec3> pts;
  for (int de = -1; de <= 1; ++de)
    for (int da = -1; da <= 1; ++da) {
      const int ee = e + de, aa = (a + da + naz_) % naz_;
      if (ee < 0 || ee >= nel_) continue;
      const float v = nearest_[static_cast<size_t>(ee) * naz_ + aa];
      if (v == kNone || std::abs(v - r0) > reach) continue;
      pts.push_back(BinPoint(ee, aa));
    }
  if (pts.size() < 5) return out;
  Vec3 mean = Vec3::Zero();
  for (const Vec3& q : pts) mean += q;
  mean /= static_cast<double>(pts.size());
  Mat3 C = Mat3::Zero();
  for (const Vec3& q : pts) C += (q - mean) * (q - mean).transpose();
  C /= static_cast<double>(pts.size());
  Eigen::SelfAdjointEigenSolver<Mat3> es(C);
  if (!(es.eigenvalues()(1) > 0)) return out;
  out.known = true;
  out.normal = es.eigenvectors().col(0);
  const Vec3 ray = (mean - origin_).normalized();
  out.cos_incidence = std::max(1e-3, std::abs(out.normal.dot(ray)));
  // Off the local plane by more than the noise and the bins' own sampling (a bin's nearest return lies
  // up to half a bin from its centre, r bin tan(incidence) / 2 in range) allow: no surface, but returns
  // from within a volume (vegetation) or mixed over an edge.
  const double tan_inc = std::sqrt(1 - out.cos_incidence * out.cos_incidence) / out.cos_incidence;
  const double allowed = 3 * noise_.Sigma(r0, out.cos_incidence) + 0.5 * bin_ * r0 * tan_inc;
  out.rough = std::sqrt(std::max(0.0, es.eigenvalues()(0))) > allowed;
  return out;
}

StationView::Look StationView::At(const Eigen::Vector3d& p, double max_incidence_deg, double k_sigma) const {
  Look look;
  const Vec3 d = p - origin_;
  const int b = Bin(d);
  if (b < 0 || lo_[b] == kNone) return look;
  look.seen = true;
  look.range = d.norm();
  look.nearest = lo_[b];
  // Over the neighbourhood (about two bins across) a surface at incidence theta changes range by about
  // 2 bin R tan(theta), plus the noise; more than a surface at max_incidence_deg can give is a depth edge.
  const double R = lo_[b];
  const double spread = std::max(0.0, static_cast<double>(hi_[b] - lo_[b]) - 2 * k_sigma * noise_.Sigma(R));
  const double tan_inc = spread / (2 * bin_ * std::max(R, 1e-6));
  look.cos_incidence = 1.0 / std::sqrt(1 + tan_inc * tan_inc);
  look.edge = tan_inc > std::tan(max_incidence_deg * M_PI / 180);
  return look;
}

FreeSpaceResult FreeSpaceTest(const StationView& target_view, const Cloud& target, const std::string& target_id,
                              const StationView& source_view, const Cloud& source, const std::string& source_id,
                              const Mat4& target_from_source, const RangeNoise& pose, const FreeSpaceOptions& options) {
  options.Check();
  FreeSpaceResult res;
  res.target_noise = target_view.noise();
  res.source_noise = source_view.noise();
  res.predicted = 0.5 * std::erfc(options.k_sigma / std::sqrt(2.0));
  const double k = options.k_sigma;
  std::vector<double> tolerances;

  struct Violation {
    Vec3 at;  // target frame
    double depth, tol, own_range;
  };
  // Points of `cloud` (own view `own`, moved into the other's frame by other_from_own) against `other`.
  auto direction = [&](const Cloud& cloud, const StationView& own, const StationView& other, const Mat4& other_from_own,
                       const Mat4& target_from_own, const std::string& station) {
    const Mat3 R = other_from_own.topLeftCorner<3, 3>(), Rt = target_from_own.topLeftCorner<3, 3>();
    const Vec3 t = other_from_own.topRightCorner<3, 1>(), tt = target_from_own.topRightCorner<3, 1>();
    const size_t stride = std::max<size_t>(1, (cloud.size() + options.max_points - 1) / options.max_points);
    std::vector<Violation> viol;
    std::vector<Vec3> tested_at;
    for (size_t i = 0; i < cloud.size(); i += stride) {
      const Vec3 p = cloud.positions[i].cast<double>();
      if (!p.allFinite()) continue;
      const StationView::Look mine = own.At(p, options.max_incidence_deg, k);
      const Vec3 q = R * p + t;
      const StationView::Look look = other.At(q, options.max_incidence_deg, k);
      if (!look.seen) continue;
      if (mine.edge || look.edge) {
        ++res.untestable;
        continue;
      }
      // The other scanner's ray meets the point's own surface (its normal from this station's view): at a
      // grazing angle it would have returned little or nothing there.
      double cos_other = look.cos_incidence, cos_own = mine.cos_incidence;
      const StationView::Surface surface = own.SurfaceAt(p);
      if (surface.rough) {
        ++res.untestable;
        continue;
      }
      if (surface.known) {
        cos_own = surface.cos_incidence;
        const Vec3 ray = (q - other.origin()).normalized();
        const double c = std::abs((R * surface.normal).dot(ray));
        if (c < std::cos(options.max_incidence_deg * M_PI / 180)) {
          ++res.untestable;
          continue;
        }
        cos_other = std::min(cos_other, c);
      }
      // Parallax of a view whose rays start off its origin: on a surface at incidence theta the range along
      // the view's direction differs by up to spread tan(theta) from what the ray measured (a bound, taken
      // as a three-sigma one).
      const auto parallax = [&](const StationView& v, double c) {
        c = std::clamp(c, 1e-3, 1.0);
        return v.viewpoint_spread_m() * std::sqrt(1 - c * c) / c / 3.0;
      };
      const double st = std::hypot(other.noise().Sigma(look.nearest, cos_other), parallax(other, cos_other));
      const double ss = std::hypot(own.noise().Sigma(mine.range, cos_own), parallax(own, cos_own));
      const double sp = pose.Sigma(mine.range);
      const double tol = k * std::sqrt(st * st + ss * ss + sp * sp) + ResolutionFloor(look.nearest);
      const double depth = look.nearest - look.range;
      // Behind the other's surface: hidden from its scanner, so neither evidence for nor against the pose.
      if (depth < -tol) {
        ++res.hidden;
        continue;
      }
      ++res.tested;
      if (tolerances.size() < 4096) tolerances.push_back(tol);
      const Vec3 at = Rt * p + tt;
      tested_at.push_back(at);
      if (depth > tol) viol.push_back({at, depth, tol, mine.range});
    }
    res.violations += static_cast<int>(viol.size());
    if (viol.empty()) return;
    // Scene extent: the tested points' 2nd-98th percentile box.
    double extent = 0;
    {
      Vec3 lo, hi;
      for (int a = 0; a < 3; ++a) {
        std::vector<double> v;
        for (const Vec3& p : tested_at) v.push_back(p(a));
        std::sort(v.begin(), v.end());
        lo(a) = v[v.size() * 2 / 100];
        hi(a) = v[std::min(v.size() - 1, v.size() * 98 / 100)];
      }
      extent = (hi - lo).norm();
    }
    // Cells for linking violations: a few sample spacings at their range (the sample's spacing is the cloud's
    // angular spacing times the stride's square root).
    std::vector<double> ranges;
    for (const auto& v : viol) ranges.push_back(v.own_range);
    const double link =
        std::max(3.0 * Median(ranges) * own.spacing_rad() * std::sqrt(static_cast<double>(stride)), 1e-3);
    std::unordered_map<uint64_t, int> cell_index;
    std::vector<uint64_t> cells;
    std::vector<int> cell_of(viol.size());
    auto cell_key = [&](const Vec3& p, int dx, int dy, int dz) {
      return PackCell(static_cast<int64_t>(std::floor(p.x() / link)) + dx,
                      static_cast<int64_t>(std::floor(p.y() / link)) + dy,
                      static_cast<int64_t>(std::floor(p.z() / link)) + dz);
    };
    for (size_t i = 0; i < viol.size(); ++i) {
      const uint64_t key = cell_key(viol[i].at, 0, 0, 0);
      auto it = cell_index.find(key);
      if (it == cell_index.end()) {
        it = cell_index.emplace(key, static_cast<int>(cells.size())).first;
        cells.push_back(key);
      }
      cell_of[i] = it->second;
    }
    Dsu dsu(cells.size());
    for (size_t i = 0; i < viol.size(); ++i)
      for (int dx = -1; dx <= 1; ++dx)
        for (int dy = -1; dy <= 1; ++dy)
          for (int dz = -1; dz <= 1; ++dz) {
            auto it = cell_index.find(cell_key(viol[i].at, dx, dy, dz));
            if (it != cell_index.end()) dsu.Unite(cell_of[i], it->second);
          }
    std::map<int, std::vector<size_t>> groups;  // root cell (lowest index) -> violations
    for (size_t i = 0; i < viol.size(); ++i) groups[dsu.Find(cell_of[i])].push_back(i);
    for (const auto& [root, members] : groups) {
      if (static_cast<int>(members.size()) < options.min_cluster_points) continue;
      ChangeCluster c;
      c.station = station;
      c.box_min = Vec3::Constant(std::numeric_limits<double>::infinity());
      c.box_max = -c.box_min;
      std::vector<double> depth, tol;
      for (size_t i : members) {
        c.centroid += viol[i].at;
        c.box_min = c.box_min.cwiseMin(viol[i].at);
        c.box_max = c.box_max.cwiseMax(viol[i].at);
        depth.push_back(viol[i].depth);
        tol.push_back(viol[i].tol);
      }
      c.centroid /= static_cast<double>(members.size());
      c.points = static_cast<int>(members.size());
      c.depth_m = Median(depth);
      const bool compact = (c.box_max - c.box_min).norm() <= options.max_cluster_share * extent;
      const bool in_front = c.depth_m >= options.change_depth_factor * Median(tol);
      if (!compact || !in_front) continue;
      res.in_changes += c.points;
      res.changes.push_back(c);
    }
  };
  const Mat4 source_from_target = InverseRigid(target_from_source);
  direction(source, source_view, target_view, target_from_source, target_from_source, source_id);
  direction(target, target_view, source_view, source_from_target, Mat4::Identity(), target_id);
  std::stable_sort(res.changes.begin(), res.changes.end(),
                   [](const ChangeCluster& a, const ChangeCluster& b) { return a.points > b.points; });
  res.conflict = res.tested ? static_cast<double>(res.violations) / res.tested : 0.0;
  res.spread = res.tested ? static_cast<double>(res.violations - res.in_changes) / res.tested : 0.0;
  res.median_tolerance_m = Median(tolerances);
  return res;
}

}  // namespace stationreg
