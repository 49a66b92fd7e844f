#include "core/sensor/camera.h"

#include <Eigen/Dense>
#include <cmath>

#include "core/common/error.h"

namespace stationreg {

bool PinholeCamera::HasDistortion() const {
  for (double d : distortion)
    if (d != 0.0) return true;
  return false;
}

void PinholeCamera::Check() const {
  auto bad = [&](const std::string& what) {
    throw InputError("camera '" + id + "': " + what);
  };
  if (width <= 0 || height <= 0) bad("width and height must be positive");
  if (!(fx > 0) || !(fy > 0) || !std::isfinite(fx) || !std::isfinite(fy)) bad("fx and fy must be positive");
  if (!std::isfinite(cx) || !std::isfinite(cy)) bad("cx and cy must be finite");
  for (double d : distortion)
    if (!std::isfinite(d)) bad("distortion coefficients must be finite");
}

Eigen::Vector2d PinholeCamera::NormalizedToPixel(const Eigen::Vector2d& xy) const {
  const double x = xy.x(), y = xy.y();
  double xd = x, yd = y;
  if (HasDistortion()) {
    const double k1 = distortion[0], k2 = distortion[1], p1 = distortion[2], p2 = distortion[3],
                 k3 = distortion[4];
    const double r2 = x * x + y * y;
    const double radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3));
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x);
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y;
  }
  return {fx * xd + cx, fy * yd + cy};
}

bool PinholeCamera::Project(const Eigen::Vector3d& p, Eigen::Vector2d* pixel) const {
  if (!(p.z() > 0)) return false;
  *pixel = NormalizedToPixel({p.x() / p.z(), p.y() / p.z()});
  return true;
}

Eigen::Vector2d PinholeCamera::PixelToNormalized(const Eigen::Vector2d& pixel) const {
  const Eigen::Vector2d target((pixel.x() - cx) / fx, (pixel.y() - cy) / fy);
  if (!HasDistortion()) return target;
  const double k1 = distortion[0], k2 = distortion[1], p1 = distortion[2], p2 = distortion[3],
               k3 = distortion[4];
  Eigen::Vector2d xy = target;
  for (int it = 0; it < 50; ++it) {
    const double x = xy.x(), y = xy.y();
    const double r2 = x * x + y * y;
    const double radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3));
    const double dradial = k1 + r2 * (2 * k2 + 3 * k3 * r2);  // d radial / d r2
    const Eigen::Vector2d f(x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                            y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y);
    Eigen::Matrix2d J;
    J(0, 0) = radial + x * dradial * 2 * x + 2 * p1 * y + p2 * 6 * x;
    J(0, 1) = x * dradial * 2 * y + 2 * p1 * x + p2 * 2 * y;
    J(1, 0) = y * dradial * 2 * x + p1 * 2 * x + 2 * p2 * y;
    J(1, 1) = radial + y * dradial * 2 * y + p1 * 6 * y + 2 * p2 * x;
    const Eigen::Vector2d step = J.partialPivLu().solve(f - target);
    xy -= step;
    if (step.norm() < 1e-15) break;
  }
  return xy;
}

Eigen::Vector3d PinholeCamera::Unproject(const Eigen::Vector2d& pixel) const {
  const Eigen::Vector2d xy = PixelToNormalized(pixel);
  return Eigen::Vector3d(xy.x(), xy.y(), 1.0).normalized();
}

Eigen::Vector2d PinholeCamera::UndistortPixel(const Eigen::Vector2d& pixel) const {
  const Eigen::Vector2d xy = PixelToNormalized(pixel);
  return {fx * xy.x() + cx, fy * xy.y() + cy};
}

}  // namespace stationreg
