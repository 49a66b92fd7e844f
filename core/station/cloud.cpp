#include "core/station/cloud.h"

#include <cmath>

namespace stationreg {

void Cloud::Reserve(size_t n, bool color, bool intens, bool normal) {
  positions.reserve(n);
  if (color) colors.reserve(n);
  if (intens) intensity.reserve(n);
  if (normal) normals.reserve(n);
}

size_t Cloud::RemoveNonFinite() {
  size_t w = 0;
  const size_t n = positions.size();
  for (size_t i = 0; i < n; ++i) {
    if (!positions[i].allFinite()) continue;
    if (w != i) {
      positions[w] = positions[i];
      if (!colors.empty()) colors[w] = colors[i];
      if (!intensity.empty()) intensity[w] = intensity[i];
      if (!normals.empty()) normals[w] = normals[i];
    }
    ++w;
  }
  positions.resize(w);
  if (!colors.empty()) colors.resize(w);
  if (!intensity.empty()) intensity.resize(w);
  if (!normals.empty()) normals.resize(w);
  return n - w;
}

bool Cloud::Bounds(Eigen::Vector3f* lo, Eigen::Vector3f* hi) const {
  if (positions.empty()) return false;
  Eigen::Vector3f a = positions[0], b = positions[0];
  for (const auto& p : positions) {
    a = a.cwiseMin(p);
    b = b.cwiseMax(p);
  }
  *lo = a;
  *hi = b;
  return true;
}

}  // namespace stationreg
