#pragma once
// Point-cloud operations of the core, in one place: voxel averages, PCA of a neighbourhood, the share of one
// cloud within a distance of another, and whether two poses are clearly apart. Every result is
// deterministic (independent of input bucket order and of threads).
#include <Eigen/Core>
#include <Eigen/Dense>
#include <Eigen/Eigenvalues>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "core/geometry/point_grid.h"
#include "core/geometry/transform.h"

namespace stationreg {

// The average of the points in each occupied cubic voxel of size voxel_m (non-finite points skipped), in
// the lexicographic order of the voxels' integer (x, y, z) indices. A voxel's average lies inside it, so
// averaging an averaged cloud again at the same voxel returns it unchanged (up to float rounding at a voxel's
// boundary).
std::vector<Eigen::Vector3f> VoxelAverage(const std::vector<Eigen::Vector3f>& points, double voxel_m);

// PCA of n points (get(k) gives the k-th as Eigen::Vector3d): their mean and the eigen decomposition of their
// scatter matrix (sum of outer products about the mean, accumulated in double in the order given);
// eigenvalues ascending, so the normal of a plane through them is eigenvectors.col(0).
struct PointsPca {
  Vec3 mean = Vec3::Zero();
  Vec3 eigenvalues = Vec3::Zero();
  Mat3 eigenvectors = Mat3::Identity();
  Vec3 normal() const { return eigenvectors.col(0); }
};
template <class Get>
PointsPca PcaOf(size_t n, Get&& get) {
  PointsPca r;
  if (n == 0) return r;
  for (size_t k = 0; k < n; ++k) r.mean += get(k);
  r.mean /= static_cast<double>(n);
  Mat3 C = Mat3::Zero();
  for (size_t k = 0; k < n; ++k) {
    const Vec3 d = get(k) - r.mean;
    C += d * d.transpose();
  }
  Eigen::SelfAdjointEigenSolver<Mat3> es(C);
  r.eigenvalues = es.eigenvalues();
  r.eigenvectors = es.eigenvectors();
  return r;
}

// The share (0..1) of `source` that target_from_source brings within distance d of a point of `target`;
// `grid` is built on `target` with a cell of at least d. 0 for an empty source.
double ShareWithin(const std::vector<Eigen::Vector3f>& target, const geom::PointGrid& grid,
                   const std::vector<Eigen::Vector3f>& source, const Mat4& target_from_source, double d);

// For each query point (in the cloud's frame), 1 when the cloud has a point within `radius` of it (exact, every
// point counts), else 0; a non-finite query gets 0. One pass over the cloud, memory in the queries only (no index
// of the cloud is built, so a large cloud asked about a few thousand points costs one streaming read of it).
// Deterministic for any thread count (0 = all cores).
std::vector<uint8_t> NearQueries(const std::vector<Eigen::Vector3f>& cloud, const std::vector<Vec3>& queries,
                                 double radius, int threads = 0);

// One Gauss-Newton step of a point-to-plane alignment. With the normal equations H x = -g summed over
// correspondences (residual r = n . (T p - q), Jacobian row [((T p - centre) x n) * scale, n]), x holds a
// rotation (in units of 1/scale, about `centre`) and a translation; the step applies it to *T:
// T' = [dR R | dR (t - centre) + centre + dt]. False (and *T unchanged) when the equations are singular.
struct PointToPlaneStep {
  Eigen::Matrix<double, 6, 1> x = Eigen::Matrix<double, 6, 1>::Zero();  // as solved
  Vec3 rotation = Vec3::Zero();                                         // axis * angle in radians: x.head<3>() / scale
  Vec3 translation = Vec3::Zero();                                      // x.tail<3>()
};
bool ApplyPointToPlaneStep(const Eigen::Matrix<double, 6, 6>& H, const Eigen::Matrix<double, 6, 1>& g,
                           const Vec3& centre, double scale, Mat4* T, PointToPlaneStep* step);

// Whether two poses are clearly apart: the rotation between them over rot_deg, or their translations over
// trans_m apart.
bool PosesApart(const Mat4& a, const Mat4& b, double rot_deg, double trans_m);

}  // namespace stationreg
