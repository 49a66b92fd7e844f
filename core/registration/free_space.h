#pragma once
// The free-space test of a registration from a sensor model. Each station's scanner measured, along every
// ray, the nearest surface: the space in front of it is empty as far as that scanner could tell. Under a
// right pose the other station's points do not stand there, within the range noise of both scanners; under
// a wrong pose many do, spread over the surfaces the stations share. A site also changes between set-ups
// (vehicles move, people walk, materials arrive): then some points stand in the other's free space for
// honest reasons, gathered into compact objects. The test tells the two apart and reports the objects.
//
// - Range noise per station, sigma(r) = sigma_m + per_m r + per_m2 r^2: the scanner's specification when the project
//   gives one, else estimated from the station's plane residuals against range (EstimateRangeNoise).
// - The view: a spherical range image of the nearest range per direction, its bin size set from the
//   cloud's own angular spacing. A point is compared with the nearest range over its bin and the eight
//   around it (so the sampling of the surface between rays is no violation).
// - Tolerance: k standard deviations of the combined noise (both scanners' range noise, the target's grown
//   by 1 / cos(incidence), the incidence read from the range image's slope; the pose's own residual), so it
//   grows with range and incidence.
// - Untestable rays: where a bin's neighbourhood spans more range than a surface at max_incidence_deg can
//   (a depth edge, or a grazing return), the direction is not tested, and points of a station at its own
//   depth edges (mixed pixels: returns averaged over the foreground and the background) are not tested.
// - Decision: violating points clustered in 3D; a cluster that is compact (small against the tested
//   scene) and stands clearly in front of the surface behind it is a change of the site; the rest is
//   spread, and the spread share is what a wrong pose raises. The noise model's own prediction (the
//   one-sided tail beyond k sigma) is reported beside it.
#include <string>
#include <vector>

#include "core/geometry/transform.h"
#include "core/registration/planes.h"
#include "core/sensor/range_noise.h"
#include "core/station/cloud.h"

namespace stationreg {

// Range noise from the station's planes: residuals of their inliers against their local median (a small
// patch of the plane, so the flatness of a built surface is not taken for noise), robust spread per range
// band, fitted with sigma_m + per_m r + per_m2 r^2, each term >= 0 (non-negative least squares). Falls back to
// `fallback` (source says so) when the planes give too few points.
RangeNoise EstimateRangeNoise(const Cloud& cloud, const Eigen::Vector3d& origin, const std::vector<Plane>& planes,
                              const RangeNoise& fallback);

// A station's view: the nearest measured range per direction bin.
class StationView {
 public:
  // `viewpoint_spread_m`: how far the rays' own origins lie from `origin` (a scanner whose line scanners
  // sit off the body's axis; 0 for a single centre): the view's parallax on an inclined surface.
  StationView(const Cloud& cloud, const Eigen::Vector3d& origin, const RangeNoise& noise,
              double viewpoint_spread_m = 0);
  double viewpoint_spread_m() const { return viewpoint_spread_; }
  const RangeNoise& noise() const { return noise_; }
  const Eigen::Vector3d& origin() const { return origin_; }
  double bin_rad() const { return bin_; }
  double spacing_rad() const { return spacing_; }  // the cloud's mean angular spacing
  int bins() const { return naz_ * nel_; }

  struct Look {
    bool seen = false;   // the scanner measured something in that direction
    bool edge = false;   // a depth edge or a grazing return: untestable
    double range = 0;    // distance of the point from the scanner
    double nearest = 0;  // nearest measured range over the bin's neighbourhood
    double cos_incidence = 1;
  };
  // `p` in the station's frame.
  Look At(const Eigen::Vector3d& p, double max_incidence_deg, double k_sigma) const;
  // The surface this station measured in the direction of `p` (station frame), from the ranges of the bins
  // around it: its normal and incidence, and whether the returns there form a surface at all (rough: off
  // their local plane by more than the noise allows, as in vegetation or over an edge).
  struct Surface {
    bool known = false;  // enough bins around on one surface
    bool rough = false;
    Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();
    double cos_incidence = 1;
  };
  Surface SurfaceAt(const Eigen::Vector3d& p) const;

 private:
  int Bin(const Eigen::Vector3d& d) const;
  Eigen::Vector3d BinPoint(int e, int a) const;  // the bin's centre direction at its nearest range
  Eigen::Vector3d origin_;
  RangeNoise noise_;
  Mat3 view_from_station_ = Mat3::Identity();  // puts the cloud's mean direction on +x (away from the poles)
  double bin_ = 0, spacing_ = 0, viewpoint_spread_ = 0;
  int naz_ = 0, nel_ = 0;
  std::vector<float> nearest_, lo_, hi_;  // per bin: own nearest; neighbourhood min and max
};

struct FreeSpaceOptions {
  // Tolerance in standard deviations of the combined noise: 3 leaves 0.13 % of honest points beyond it
  // (the one-sided Gaussian tail), the rate reported as predicted.
  double k_sigma = 3.0;
  // Returns at more than this angle from the surface normal are grazing: untestable (the spot spreads over
  // a range interval that grows as tan(incidence)).
  double max_incidence_deg = 80.0;
  // Test points per direction (a stride over each cloud).
  int max_points = 60000;
  // Clusters of fewer sample points are noise, not objects; a change cluster must also be compact (its
  // extent at most this share of the tested scene's extent) and stand in front of the surface behind it by
  // at least change_depth_factor times its tolerance.
  int min_cluster_points = 12;
  double max_cluster_share = 0.25;
  double change_depth_factor = 3.0;
  void Check() const;
};

// A compact group of one station's points standing where the other's scanner saw through: something that
// moved between the set-ups.
struct ChangeCluster {
  std::string station;  // whose points these are (they are absent from, or moved in, the other station)
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();                                    // target frame
  Eigen::Vector3d box_min = Eigen::Vector3d::Zero(), box_max = Eigen::Vector3d::Zero();  // target frame
  int points = 0;      // test points in it (a sample of the cloud)
  double depth_m = 0;  // median distance in front of the other scanner's surface
};

struct FreeSpaceResult {
  // Points the other station's scanner could have seen (on its surfaces within the tolerance, or in front of
  // them), both directions; points behind its surfaces are hidden from it and give no evidence.
  int tested = 0;
  int hidden = 0;        // behind the other's surfaces by more than the tolerance
  int violations = 0;    // of them, in the other's free space beyond the tolerance
  int in_changes = 0;    // violations inside change clusters
  int untestable = 0;    // at depth edges, grazing, or mixed pixels
  double conflict = 0;   // violations / tested
  double spread = 0;     // (violations - in_changes) / tested: what a wrong pose raises
  double predicted = 0;  // what the noise model alone predicts (tail beyond k_sigma)
  double median_tolerance_m = 0;
  RangeNoise target_noise, source_noise;
  std::vector<ChangeCluster> changes;  // largest first
};

// Both directions: the source's points (moved by target_from_source) against the target's view, and the
// target's against the source's. `pose`: the pose's own uncertainty as a displacement growing with the
// distance from the scanner (the fine step's residual; a coarse estimate's translation and rotation), added
// to the noise. Deterministic.
FreeSpaceResult FreeSpaceTest(const StationView& target_view, const Cloud& target, const std::string& target_id,
                              const StationView& source_view, const Cloud& source, const std::string& source_id,
                              const Mat4& target_from_source, const RangeNoise& pose, const FreeSpaceOptions& options);

}  // namespace stationreg
