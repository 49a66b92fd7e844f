#pragma once
// Rigid transforms named by what they map: `target_from_source` maps points in the source frame
// into the target frame. 4x4 homogeneous, metres; row-major when written as text or JSON.
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <string>
#include <vector>

namespace stationreg {

using Mat4 = Eigen::Matrix4d;
using Mat3 = Eigen::Matrix3d;
using Vec3 = Eigen::Vector3d;

// 16 numbers, row-major.
Mat4 Mat4FromRowMajor(const std::vector<double>& v);
std::vector<double> RowMajor(const Mat4& m);

// True when the upper 3x3 is orthonormal with det +1 (within tol) and the last row is 0 0 0 1.
bool IsRigid(const Mat4& m, double tol = 1e-4);
// Nearest rotation (SVD projection onto SO(3)).
Mat3 ProjectToRotation(const Mat3& m);
Mat4 InverseRigid(const Mat4& m);
Mat4 MakeRigid(const Mat3& R, const Vec3& t);

// Kabsch/Umeyama without scale: the rigid transform minimising sum w_i |T*src_i - dst_i|^2
// (dst_from_src). Returns false when the points are degenerate (fewer than 3, or collinear).
bool Kabsch(const std::vector<Vec3>& src, const std::vector<Vec3>& dst, Mat4* dst_from_src,
            const std::vector<double>* weights = nullptr);

// The rotation angle of R in degrees, robust near 0 and 180: atan2(|vee(R - R^T)|/2, (tr(R)-1)/2),
// after projecting R onto SO(3).
double RotationAngleDeg(const Mat3& R);

// Evaluation as in the paper's Table 1 (method.md): R_err = R_gt^T R_est, decomposed as
// Rz(z) Ry(y) Rx(x), in degrees; total angle; translation error |t_est - t_gt|.
struct PoseError {
  double rotation_error_deg = 0;
  double translation_error_m = 0;
  double deviation_x_deg = 0, deviation_y_deg = 0, deviation_z_deg = 0;
};
PoseError ComparePoses(const Mat4& estimate, const Mat4& ground_truth);

// Euler angles of R = Rz(z) Ry(y) Rx(x), degrees, as {x, y, z}.
std::array<double, 3> EulerZYXDeg(const Mat3& R);

}  // namespace stationreg
