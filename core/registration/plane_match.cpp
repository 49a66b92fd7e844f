#include "core/registration/plane_match.h"

#include <Eigen/Dense>
#include <cmath>

#include "core/registration/plane_util.h"

namespace stationreg::planes_detail {

MovedPlane MovePlane(const Plane& p, const Mat4& T) {
  MovedPlane m;
  const Mat3 R = T.topLeftCorner<3, 3>();
  m.normal = (R * p.normal).normalized();
  m.centroid = R * p.centroid + T.topRightCorner<3, 1>();
  m.offset = -m.normal.dot(m.centroid);
  return m;
}

bool RotationFromNormals(const std::vector<Vec3>& src, const std::vector<Vec3>& dst, const std::vector<double>& w,
                         Mat3* R) {
  if (src.size() != dst.size() || src.size() != w.size() || src.size() < 2) return false;
  Mat3 H = Mat3::Zero();
  for (size_t i = 0; i < src.size(); ++i) H += w[i] * src[i] * dst[i].transpose();
  Eigen::JacobiSVD<Mat3> svd(H, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const Vec3 sv = svd.singularValues();
  if (!(sv(0) > 0) || sv(1) < 1e-9 * sv(0)) return false;
  Mat3 D = Mat3::Identity();
  if ((svd.matrixV() * svd.matrixU().transpose()).determinant() < 0) D(2, 2) = -1;
  *R = svd.matrixV() * D * svd.matrixU().transpose();
  return R->allFinite();
}

bool CornerPoint(const Vec3& n1, double d1, const Vec3& n2, double d2, const Vec3& n3, double d3, Vec3* x,
                 double min_det) {
  Mat3 A;
  A.row(0) = n1.transpose();
  A.row(1) = n2.transpose();
  A.row(2) = n3.transpose();
  if (std::abs(A.determinant()) < min_det) return false;
  *x = A.partialPivLu().solve(Vec3(-d1, -d2, -d3));
  return x->allFinite();
}

std::vector<Vec3> SamplePlanePoints(const Cloud& cloud, const Plane& plane, size_t max_points) {
  std::vector<Vec3> out;
  bool usable = !plane.inliers.empty();
  for (uint32_t i : plane.inliers)
    if (i >= cloud.size()) {
      usable = false;
      break;
    }
  if (usable) {
    const size_t n = plane.inliers.size();
    const size_t step = std::max<size_t>(1, (n + max_points - 1) / max_points);
    out.reserve(n / step + 1);
    for (size_t k = 0; k < n; k += step) out.push_back(cloud.positions[plane.inliers[k]].cast<double>());
    return out;
  }
  // Fill the outline polygon on a regular grid.
  if (plane.outline.size() < 3) {
    out.push_back(plane.centroid);
    return out;
  }
  Vec3 e1, e2;
  PlaneBasis(plane.normal, &e1, &e2);
  std::vector<Eigen::Vector2d> poly;
  Eigen::Vector2d lo(1e300, 1e300), hi(-1e300, -1e300);
  for (const Vec3& p : plane.outline) {
    const Vec3 q = p - plane.centroid;
    poly.emplace_back(q.dot(e1), q.dot(e2));
    lo = lo.cwiseMin(poly.back());
    hi = hi.cwiseMax(poly.back());
  }
  poly = ConvexHull2D(poly);
  const double area = std::max(1e-6, (hi - lo).prod());
  const double step = std::sqrt(area / static_cast<double>(max_points));
  for (double u = lo.x() + step / 2; u < hi.x(); u += step)
    for (double v = lo.y() + step / 2; v < hi.y(); v += step)
      if (InsideConvex(poly, Eigen::Vector2d(u, v), 1e-9)) out.push_back(plane.centroid + u * e1 + v * e2);
  if (out.empty()) out.push_back(plane.centroid);
  return out;
}

Mat3 MinimalRotation(const Vec3& a, const Vec3& b) {
  const Vec3 an = a.normalized(), bn = b.normalized();
  const Vec3 axis = an.cross(bn);
  const double s = axis.norm(), c = an.dot(bn);
  if (s < 1e-15) {
    if (c > 0) return Mat3::Identity();
    Vec3 e1, e2;
    PlaneBasis(an, &e1, &e2);
    return Eigen::AngleAxisd(M_PI, e1).toRotationMatrix();
  }
  return Eigen::AngleAxisd(std::atan2(s, c), axis / s).toRotationMatrix();
}

}  // namespace stationreg::planes_detail
