// Point-to-plane ICP on whole clouds (see icp.h). Correspondences use a uniform grid whose cell is
// the current maximum distance, so the 27 cells around a point hold every candidate.
#include "core/registration/icp.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numeric>

#include "core/common/error.h"
#include "core/geometry/point_ops.h"
#include "core/registration/plane_util.h"

namespace stationreg {

namespace {

using Vec6 = Eigen::Matrix<double, 6, 1>;
using Mat6 = Eigen::Matrix<double, 6, 6>;

std::string Direction(int kind, Vec3 v) {
  int big = 0;
  for (int k = 1; k < 3; ++k)
    if (std::abs(v(k)) > std::abs(v(big))) big = k;
  if (v(big) < 0) v = -v;  // an axis has no sign; print it the same way every time
  for (int k = 0; k < 3; ++k)
    if (std::abs(v(k)) < 0.005) v(k) = 0;
  char buf[96];
  std::snprintf(buf, sizeof buf, "%s (%.2f, %.2f, %.2f)", kind == 0 ? "rotation about" : "translation along", v.x(),
                v.y(), v.z());
  return buf;
}

}  // namespace

void IcpOptions::Check() const {
  auto req = [](bool ok, const std::string& what) {
    if (!ok) throw InputError("ICP options: " + what);
  };
  req(std::isfinite(voxel_m) && voxel_m > 0, "voxel_m must be > 0");
  req(std::isfinite(normal_radius_m) && normal_radius_m > voxel_m, "normal_radius_m must exceed voxel_m");
  req(max_source_points >= 100, "max_source_points must be >= 100");
  req(std::isfinite(max_distance_end_m) && max_distance_end_m > 0, "max_distance_end_m must be > 0");
  req(std::isfinite(max_distance_start_m) && max_distance_start_m >= max_distance_end_m,
      "max_distance_start_m must be >= max_distance_end_m");
  req(std::isfinite(distance_shrink) && distance_shrink > 0 && distance_shrink <= 1,
      "distance_shrink must be in (0, 1]");
  req(std::isfinite(trim_fraction) && trim_fraction > 0 && trim_fraction <= 1, "trim_fraction must be in (0, 1]");
  req(max_iterations >= 1, "max_iterations must be >= 1");
  req(std::isfinite(convergence_rotation_deg) && convergence_rotation_deg > 0, "convergence_rotation_deg must be > 0");
  req(std::isfinite(convergence_translation_m) && convergence_translation_m > 0,
      "convergence_translation_m must be > 0");
  req(std::isfinite(min_conditioning) && min_conditioning >= 0 && min_conditioning < 1,
      "min_conditioning must be in [0, 1)");
  req(std::isfinite(min_fitness) && min_fitness >= 0 && min_fitness <= 1, "min_fitness must be in [0, 1]");
  req(std::isfinite(max_rmse_m) && max_rmse_m > 0, "max_rmse_m must be > 0");
}

IcpResult PointToPlaneIcp(const Cloud& target, const Cloud& source, const Mat4& initial, const IcpOptions& options,
                          JobControl* job) {
  options.Check();
  IcpResult res;
  res.target_from_source = initial;
  ReportProgress(job, 0.0, "ICP: subsampling");
  const std::vector<Eigen::Vector3f> tp = VoxelAverage(target.positions, options.voxel_m);
  std::vector<Eigen::Vector3f> sp_all = VoxelAverage(source.positions, options.voxel_m);
  std::vector<Vec3> sp;
  {
    const size_t n = sp_all.size(), m = std::min<size_t>(n, options.max_source_points);
    for (size_t k = 0; k < m; ++k) sp.push_back(sp_all[k * n / m].cast<double>());
  }
  res.target_points = static_cast<int>(tp.size());
  res.source_points = static_cast<int>(sp.size());
  if (tp.size() < 100 || sp.size() < 100) {
    res.reason = std::string("too few points for ICP in the ") + (tp.size() < 100 ? "target" : "source");
    return res;
  }
  CheckCancel(job);

  // Target normals (PCA); points whose neighbourhood is not a surface get none and are not matched. A normal
  // is computed when a correspondence first reaches its point (a pure function of the neighbourhood, so the
  // order does not matter): only the target points near the source are ever needed.
  ReportProgress(job, 0.1, "ICP: normals");
  std::vector<Vec3> tn(tp.size(), Vec3::Zero());
  std::vector<char> has_n(tp.size(), 0), normal_done(tp.size(), 0);
  planes_detail::PointGrid ng(tp, options.normal_radius_m);
  const double nr2 = options.normal_radius_m * options.normal_radius_m;
  std::vector<uint32_t> nb;
  // Fills tn/has_n of target point i; *sv, *nv: the flat neighbourhood's surface and normal variances.
  auto normal_of = [&](size_t i, double* sv, double* nv) {
    normal_done[i] = 1;
    nb.clear();
    ng.ForNeighbourCells(tp[i], [&](uint32_t j) {
      if ((tp[j] - tp[i]).squaredNorm() <= nr2) nb.push_back(j);
    });
    if (nb.size() < 5) return false;
    Vec3 mean = Vec3::Zero();
    for (uint32_t j : nb) mean += tp[j].cast<double>();
    mean /= static_cast<double>(nb.size());
    Mat3 C = Mat3::Zero();
    for (uint32_t j : nb) {
      const Vec3 d = tp[j].cast<double>() - mean;
      C += d * d.transpose();
    }
    Eigen::SelfAdjointEigenSolver<Mat3> es(C);
    const Vec3 ev = es.eigenvalues();
    if (!(ev(1) > 0) || ev(0) > 0.3 * ev(1)) return false;  // not locally flat
    tn[i] = es.eigenvectors().col(0);
    has_n[i] = 1;
    const double k = static_cast<double>(nb.size());
    *sv = std::max(0.0, ev(0)) / k * k / std::max(1.0, k - 3);
    *nv = std::max(0.0, ev(0)) / (k * ev(1));
    return true;
  };
  auto ensure_normal = [&](size_t i) {
    double sv, nv;
    if (!normal_done[i]) normal_of(i, &sv, &nv);
  };
  // The noise as the target's own neighbourhoods show it: per flat neighbourhood, the spread off its plane
  // (sigma^2 = smallest eigenvalue) and the variance of its normal's direction (about that over the number
  // of points times the in-plane spread); over every target point, or over an even spread of kNoiseSample
  // of them in a larger cloud (a median over that many is as good as over all).
  constexpr size_t kNoiseSample = 200000;
  std::vector<double> surface_var, normal_var;
  {
    const size_t n = tp.size(), m = std::min(n, kNoiseSample);
    for (size_t k = 0; k < m; ++k) {
      const size_t i = m == n ? k : k * n / m;
      double sv, nv;
      if (normal_of(i, &sv, &nv)) {
        surface_var.push_back(sv);
        normal_var.push_back(nv);
      }
    }
  }
  // Rotation is parametrised about the source centroid and scaled by its radius of gyration, so
  // the six unknowns share a unit (metres of motion at the surface).
  Vec3 sc = Vec3::Zero();
  for (const Vec3& p : sp) sc += p;
  sc /= static_cast<double>(sp.size());
  double gyr = 0;
  for (const Vec3& p : sp) gyr += (p - sc).squaredNorm();
  gyr = std::sqrt(gyr / sp.size());
  if (!(gyr > 1e-6)) {
    res.reason = "the source points are all in one place";
    return res;
  }

  struct Corr {
    double r;
    Vec6 J;
    double d2;
    Vec3 p = Vec3::Zero(), n = Vec3::Zero();  // the source point under the pose, and its target normal
  };
  std::vector<Corr> corr;
  corr.reserve(sp.size());
  // Correspondences of the source under T within distance d, trimmed.
  auto collect = [&](const Mat4& T, double d, const planes_detail::PointGrid& grid, bool trim) {
    corr.clear();
    const Mat3 R = T.topLeftCorner<3, 3>();
    const Vec3 t = T.topRightCorner<3, 1>();
    const Vec3 c = R * sc + t;
    const double d2max = d * d;
    for (const Vec3& p0 : sp) {
      const Vec3 p = R * p0 + t;
      const int bj = grid.Nearest(tp, p, d2max);
      if (bj < 0) continue;
      ensure_normal(bj);
      if (!has_n[bj]) {
        // Still an overlap point, but without a plane to slide on: counted, not used.
        corr.push_back({0, Vec6::Zero(), -1});
        continue;
      }
      const Vec3& n = tn[bj];
      Corr k;
      k.r = n.dot(p - tp[bj].cast<double>());
      k.J << ((p - c).cross(n)) / gyr, n;
      k.d2 = (tp[bj].cast<double>() - p).squaredNorm();
      k.p = p;
      k.n = n;
      corr.push_back(k);
    }
    size_t matched = corr.size();
    corr.erase(std::remove_if(corr.begin(), corr.end(), [](const Corr& k) { return k.d2 < 0; }), corr.end());
    if (trim && options.trim_fraction < 1 && !corr.empty()) {
      const size_t keep = std::max<size_t>(1, static_cast<size_t>(std::ceil(options.trim_fraction * corr.size())));
      if (keep < corr.size()) {
        std::vector<size_t> idx(corr.size());
        std::iota(idx.begin(), idx.end(), 0);
        std::stable_sort(idx.begin(), idx.end(),
                         [&](size_t a, size_t b) { return std::abs(corr[a].r) < std::abs(corr[b].r); });
        std::vector<Corr> kept;
        kept.reserve(keep);
        idx.resize(keep);
        std::sort(idx.begin(), idx.end());
        for (size_t i : idx) kept.push_back(corr[i]);
        corr.swap(kept);
      }
    }
    return matched;
  };

  const auto median = [](std::vector<double> v) {
    if (v.empty()) return 0.0;
    std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
    return v[v.size() / 2];
  };
  res.surface_sigma_m = std::sqrt(median(surface_var));
  res.normal_sigma_rad = std::sqrt(median(normal_var));

  Mat4 T = initial;
  double d = options.max_distance_start_m;
  planes_detail::PointGrid grid(tp, d);
  // Step sizes at the final distance, in metres of motion at the surface (rotation times the radius of
  // gyration, plus translation).
  std::vector<double> steps;
  std::vector<Mat4> poses;  // the pose after each of those steps
  double last_rmse = 0;
  int last_n = 0;
  // The steps' ratio over the last few at the final distance (1 when too few): below 1 the motion decays
  // geometrically, and last step x q / (1 - q) is what is still to come.
  const auto decay = [&]() {
    if (steps.size() < 4) return 1.0;
    const size_t m = std::min<size_t>(5, steps.size() - 1);
    const double last = steps.back(), before = steps[steps.size() - 1 - m];
    return before > 0 ? std::pow(last / before, 1.0 / m) : 1.0;
  };
  // max_iterations bounds the approach; past it, an ICP whose steps still shrink geometrically keeps going
  // (up to kExtension times as many iterations in all), so that convergence is judged by the size of its
  // steps against the data's precision and not by the count. A step that stops shrinking ends it.
  constexpr int kExtension = 5;
  constexpr size_t kWander = 10;  // steps over which a wandering estimate's net motion is measured
  const int hard_limit = kExtension * options.max_iterations;
  for (int it = 0; it < hard_limit; ++it) {
    if (it >= options.max_iterations) {
      // At the end of the approach, a decay that leaves less motion to come than the noise is convergence
      // already; otherwise only a decay that goes on is followed.
      const double q = decay();
      if (!(q < 1)) break;
      if (steps.back() * q / (1 - q) < std::max(last_rmse, res.surface_sigma_m)) break;
    }
    CheckCancel(job);
    ReportProgress(job, 0.2 + 0.7 * std::min(1.0, static_cast<double>(it) / hard_limit), "ICP");
    collect(T, d, grid, true);
    res.iterations = it + 1;
    if (corr.size() < 6) {
      res.reason = "ICP lost its correspondences (the clouds do not overlap under the estimate)";
      return res;
    }
    Mat6 H = Mat6::Zero();
    Vec6 g = Vec6::Zero();
    double ss = 0;
    for (const Corr& k : corr) {
      H.noalias() += k.J * k.J.transpose();
      g.noalias() += k.J * k.r;
      ss += k.r * k.r;
    }
    last_rmse = std::sqrt(ss / corr.size());
    last_n = static_cast<int>(corr.size());
    const Vec6 delta = -H.ldlt().solve(g);
    if (!delta.allFinite()) {
      res.reason = "ICP normal equations are singular";
      return res;
    }
    const Vec3 w = delta.head<3>() / gyr;
    const Mat3 dR = w.norm() > 0 ? Eigen::AngleAxisd(w.norm(), w.normalized()).toRotationMatrix() : Mat3::Identity();
    const Mat3 R = T.topLeftCorner<3, 3>();
    const Vec3 t = T.topRightCorner<3, 1>();
    const Vec3 c = R * sc + t;
    // p' = dR (p - c) + c + dt
    T = MakeRigid(ProjectToRotation(dR * R), dR * (t - c) + c + delta.tail<3>());
    const bool at_end = d <= options.max_distance_end_m * (1 + 1e-9);
    if (at_end) {
      // Converged when a step moves the surface less than the data can resolve: the residual over the
      // square root of the correspondences (the pose's statistical precision), or the fixed floors.
      const double motion = delta.head<3>().norm() + delta.tail<3>().norm();
      steps.push_back(motion);
      poses.push_back(T);
      const bool below_floor = w.norm() * 180.0 / M_PI < options.convergence_rotation_deg &&
                               delta.tail<3>().norm() < options.convergence_translation_m;
      if (below_floor || motion < last_rmse / std::sqrt(std::max(1, last_n))) {
        res.converged = true;
        break;
      }
    }
    const double nd = std::max(options.max_distance_end_m, d * options.distance_shrink);
    if (nd < d) {
      d = nd;
      grid.Build(tp, d);
    }
  }
  res.target_from_source = T;
  // Out of iterations: a slow but true convergence (steps shrinking geometrically) is accepted when the
  // motion still to come (last step x q / (1 - q), q the steps' ratio over the last few) is below the noise.
  if (!res.converged && steps.size() >= 4) {
    const double last = steps.back(), q = decay();
    res.last_step_m = last;
    res.remaining_m = q < 1 ? last * q / (1 - q) : std::numeric_limits<double>::infinity();
    const double noise = std::max(last_rmse, res.surface_sigma_m);
    if (res.remaining_m < noise) {
      res.converged = true;
      res.slow_convergence = true;
    } else if (poses.size() > kWander) {
      // Steps that no longer shrink but cancel out: the discrete correspondences make the estimate wander
      // about its optimum. Over the last kWander steps the net motion of the surface (the source centroid's
      // displacement plus the rotation at the radius of gyration) is then well below the path the steps
      // walked (a drift walks straight: its net motion is its path). Converged within the noise when that net
      // motion is below the noise and under half the path.
      const Mat4& T0 = poses[poses.size() - 1 - kWander];
      const Mat3 dR = T.topLeftCorner<3, 3>() * T0.topLeftCorner<3, 3>().transpose();
      const Vec3 c0 = T0.topLeftCorner<3, 3>() * sc + T0.topRightCorner<3, 1>(),
                 c1 = T.topLeftCorner<3, 3>() * sc + T.topRightCorner<3, 1>();
      const double net = Eigen::AngleAxisd(dR).angle() * gyr + (c1 - c0).norm();
      double path = 0;
      for (size_t k = steps.size() - kWander; k < steps.size(); ++k) path += steps[k];
      if (net < noise && net < 0.5 * path) {
        res.converged = true;
        res.slow_convergence = true;
        res.remaining_m = net;
      }
    }
  } else if (!steps.empty()) {
    res.last_step_m = steps.back();
    res.remaining_m = res.converged ? 0 : std::numeric_limits<double>::infinity();
  }

  // Result metrics at the final distance, without trimming.
  ReportProgress(job, 0.95, "ICP: conditioning");
  if (d > options.max_distance_end_m) grid.Build(tp, options.max_distance_end_m);
  const size_t matched = collect(T, options.max_distance_end_m, grid, false);
  res.fitness = static_cast<double>(matched) / sp.size();
  res.correspondences = static_cast<int>(corr.size());
  if (corr.size() < 6) {
    res.reason = "ICP result has too few correspondences to judge";
    return res;
  }
  // The conditioning is read with rotation about the correspondences' own centroid, scaled by their own
  // radius of gyration: the surfaces that hold the fit are the overlapping ones, and where they are a small
  // patch of the source (a few per cent of a street station's points, metres from its centre) the whole
  // cloud's extent would make every rotation about the patch look weak beside the translations.
  Vec3 cc = Vec3::Zero();
  for (const Corr& k : corr) cc += k.p;
  cc /= static_cast<double>(corr.size());
  double gc = 0;
  for (const Corr& k : corr) gc += (k.p - cc).squaredNorm();
  gc = std::sqrt(gc / static_cast<double>(corr.size()));
  if (!(gc > 1e-6)) {
    res.reason = "the ICP's correspondences are all in one place";
    return res;
  }
  Mat6 H = Mat6::Zero();
  double ss = 0;
  for (const Corr& k : corr) {
    Vec6 J;
    J << ((k.p - cc).cross(k.n)) / gc, k.n;
    H.noalias() += J * J.transpose();
    ss += k.r * k.r;
  }
  res.rmse_m = std::sqrt(ss / corr.size());
  H /= static_cast<double>(corr.size());
  Eigen::SelfAdjointEigenSolver<Mat6> es(H);
  const Vec6 ev = es.eigenvalues();
  const double lmax = ev(5);
  if (!(lmax > 0)) {
    res.reason = "ICP normal matrix is zero";
    return res;
  }
  for (int i = 0; i < 6; ++i) res.eigenvalue_ratios[i] = std::max(0.0, ev(i)) / lmax;
  res.conditioning = res.eigenvalue_ratios[0];
  {
    const Vec6 v = es.eigenvectors().col(0);
    const bool rot = v.head<3>().squaredNorm() >= v.tail<3>().squaredNorm();
    res.weakest_direction = Direction(rot ? 0 : 1, (rot ? v.head<3>() : v.tail<3>()).normalized());
  }
  {
    // Standard errors: covariance = point_sigma^2 (N H)^-1, in the unknowns of H (rotation about the
    // correspondences' centroid cc, target frame, times their radius of gyration gc).
    const double point_sigma = std::sqrt(2.0) * res.surface_sigma_m;
    const double n = static_cast<double>(corr.size());
    res.rotation_centre = cc;
    if (ev(0) > lmax * 1e-12) {
      Mat6 inv = Mat6::Zero();
      for (int k = 0; k < 6; ++k) inv += es.eigenvectors().col(k) * es.eigenvectors().col(k).transpose() / ev(k);
      const Mat6 cov = point_sigma * point_sigma / n * inv;
      // In the target frame: the unknowns are the target-frame rotation vector and translation.
      const double rr = Eigen::SelfAdjointEigenSolver<Mat3>(cov.topLeftCorner<3, 3>()).eigenvalues()(2);
      const double tt = Eigen::SelfAdjointEigenSolver<Mat3>(cov.bottomRightCorner<3, 3>()).eigenvalues()(2);
      res.pose_sigma_rotation_rad = std::sqrt(std::max(0.0, rr)) / gc;
      res.pose_sigma_translation_m = std::sqrt(std::max(0.0, tt));
      res.weakest_slide_m = point_sigma / std::sqrt(ev(0));
    } else {
      res.pose_sigma_rotation_rad = res.pose_sigma_translation_m = res.weakest_slide_m =
          std::numeric_limits<double>::infinity();
    }
  }
  {
    // Diagonal of H^-1 through the eigen decomposition, ignoring exactly-zero eigenvalues (fully free).
    for (int i = 0; i < 6; ++i) {
      double inv = 0;
      bool free_dir = false;
      for (int k = 0; k < 6; ++k) {
        const double vk = es.eigenvectors()(i, k);
        if (ev(k) <= lmax * 1e-15) {
          if (vk * vk > 1e-12) free_dir = true;
          continue;
        }
        inv += vk * vk / ev(k);
      }
      res.direction_conditioning[i] = free_dir || !(inv > 0) ? 0.0 : std::min(1.0, 1.0 / (lmax * inv));
    }
  }

  // Limits in terms of the measured noise. The residual may reach three standard deviations of both clouds'
  // surface noise. The conditioning limit stays the option's: the normals' spread measured here also holds
  // the surfaces' curvature (which does fix directions), so a floor raised from it refuses curved scenes whose
  // geometry holds every direction (IcpResult::normal_sigma_rad is reported for the operator).
  res.min_conditioning = options.min_conditioning;
  res.max_rmse_m = std::max(options.max_rmse_m, 3.0 * std::sqrt(2.0) * res.surface_sigma_m);
  char buf[320];
  if (!res.converged && steps.empty()) {
    std::snprintf(buf, sizeof buf, "ICP did not reach its final correspondence distance (%.3f m) in %d iterations",
                  options.max_distance_end_m, res.iterations);
    res.reason = buf;
  } else if (!res.converged) {
    std::snprintf(buf, sizeof buf,
                  "ICP did not converge: after %d iterations it still moves %.2g m a step (%.2g m more to come), "
                  "above the noise's %.2g m",
                  res.iterations, res.last_step_m, res.remaining_m, std::max(last_rmse, res.surface_sigma_m));
    res.reason = buf;
  } else if (res.conditioning < res.min_conditioning) {
    std::snprintf(buf, sizeof buf, "the geometry does not fix %s (ICP conditioning %.2g, at least %.2g needed)",
                  res.weakest_direction.c_str(), res.conditioning, res.min_conditioning);
    res.reason = buf;
  } else if (res.fitness < options.min_fitness) {
    std::snprintf(buf, sizeof buf, "ICP overlap %.2f is below %.2f", res.fitness, options.min_fitness);
    res.reason = buf;
  } else if (res.rmse_m > res.max_rmse_m) {
    std::snprintf(buf, sizeof buf,
                  "ICP residual %.4f m is above %.4f m (three sigma of the surfaces' noise, %.4f m, or the floor)",
                  res.rmse_m, res.max_rmse_m, res.surface_sigma_m);
    res.reason = buf;
  } else {
    res.success = true;
  }
  ReportProgress(job, 1.0, "ICP: done");
  return res;
}

}  // namespace stationreg
