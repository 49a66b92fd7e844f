#pragma once
// A scanner's range noise: the standard deviation of a measured range along its ray, growing with the range,
// sigma(r) = sigma_m + per_m * r + per_m2 * r^2: linear for time-of-flight and phase scanners, the form their
// specifications give ("2 mm + 10 ppm"), and with the square for a triangulating depth camera (RGB-D), whose
// disparity error spreads over z^2 / (focal length x baseline). It comes
// from the project (a station's optional `range_noise`) or is estimated from the station's own data (plane
// residuals against range, EstimateRangeNoise in registration/free_space.h).
#include <algorithm>
#include <cmath>
#include <string>

namespace stationreg {

struct RangeNoise {
  double sigma_m = 0;  // at zero range
  double per_m = 0;    // growth per metre of range (1e-5 = 10 ppm)
  // "specification" (from the project) or how it was estimated (e.g. "plane residuals, 1234 points").
  std::string source;
  // On an inclined surface the beam's footprint spans a range interval: its spread adds
  // footprint_rad * r * tan(incidence) (about a quarter of the beam's full divergence; 0 when unknown).
  double footprint_rad = 0;
  // Growth with the square of the range (per square metre): a triangulating depth camera.
  double per_m2 = 0;
  double Sigma(double range_m) const {
    const double r = std::max(0.0, range_m);
    return sigma_m + (per_m + per_m2 * r) * r;
  }
  // At incidence acos(cos_incidence) from the surface normal.
  double Sigma(double range_m, double cos_incidence) const {
    const double c = std::clamp(cos_incidence, 1e-3, 1.0);
    const double spot = footprint_rad * std::max(0.0, range_m) * std::sqrt(1 - c * c) / c;
    return std::hypot(Sigma(range_m), spot);
  }
  bool Valid() const {
    return sigma_m >= 0 && per_m >= 0 && per_m2 >= 0 && sigma_m + per_m + per_m2 > 0 && footprint_rad >= 0;
  }
};

}  // namespace stationreg
