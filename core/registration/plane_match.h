#pragma once
// Private helpers shared by the plane-based fine and coarse registration: planes moved by a rigid
// transform, rotation from corresponding normals, the corner point of three planes, and sampled
// plane points.
#include <Eigen/Core>
#include <vector>

#include "core/geometry/transform.h"
#include "core/registration/planes.h"
#include "core/station/cloud.h"

namespace stationreg::planes_detail {

struct MovedPlane {
  Vec3 normal = Vec3::UnitZ();
  Vec3 centroid = Vec3::Zero();
  double offset = 0;
};
MovedPlane MovePlane(const Plane& p, const Mat4& T);

// The rotation R minimising sum w |R src_i - dst_i|^2 over unit vectors (no centring). Returns false
// when the vectors span fewer than two directions (rotation about their common axis is free).
bool RotationFromNormals(const std::vector<Vec3>& src, const std::vector<Vec3>& dst, const std::vector<double>& w,
                         Mat3* R);

// The point where three planes n_i . x + d_i = 0 meet; false when |det(n1, n2, n3)| < min_det.
bool CornerPoint(const Vec3& n1, double d1, const Vec3& n2, double d2, const Vec3& n3, double d3, Vec3* x,
                 double min_det = 1e-3);

// Up to max_points points of the plane, in its own frame: a strided subset of its inliers in
// `cloud` when they are available, otherwise points filling its outline polygon.
std::vector<Vec3> SamplePlanePoints(const Cloud& cloud, const Plane& plane, size_t max_points);

// The smallest rotation taking unit vector a onto unit vector b.
Mat3 MinimalRotation(const Vec3& a, const Vec3& b);

}  // namespace stationreg::planes_detail
