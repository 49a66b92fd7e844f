#pragma once
// Point-to-plane ICP on whole clouds: both clouds voxel-subsampled, target normals from the cloud
// (PCA over a radius), nearest-neighbour correspondences within a maximum distance that shrinks over
// the iterations, the worst of them trimmed, Gauss-Newton steps on the linearised rigid motion.
// It refines an estimate; it does not find one. Whether the geometry fixes all six degrees of
// freedom is read from the 6x6 normal matrix at the result (see IcpResult::conditioning): a scene
// of a floor and one wall lets translation along their common line slide, and the result says so
// and fails instead of returning a position the data did not determine.
#include <array>
#include <string>
#include <vector>

#include "core/common/progress.h"
#include "core/geometry/transform.h"
#include "core/station/cloud.h"

namespace stationreg {

struct IcpOptions {
  double voxel_m = 0.015;              // both clouds are averaged on this voxel grid
  double normal_radius_m = 0.04;       // target normals: PCA of the subsampled points within this radius
  int max_source_points = 20000;       // subsampled source points used (evenly spread over the cloud)
  double max_distance_start_m = 0.08;  // correspondence distance at the first iteration
  double max_distance_end_m = 0.02;    // it shrinks by distance_shrink per iteration down to this
  double distance_shrink = 0.8;
  double trim_fraction = 0.9;  // of the correspondences within the distance, the closest fraction is kept
  // Iterations of the approach; past them an ICP whose steps still shrink geometrically continues (up to five
  // times as many in all) until its steps are below the data's precision.
  int max_iterations = 40;
  // Converged when, at the final distance, a step moves the surface less than the data resolve (the
  // residual over the square root of the correspondences), or less than these floors. When the iterations
  // run out, steps that shrink geometrically with less motion to come than the noise are a slow but true
  // convergence (IcpResult::slow_convergence).
  double convergence_rotation_deg = 1e-3;
  double convergence_translation_m = 1e-5;
  // Acceptance (IcpResult::success). Conditioning: every direction's eigenvalue of the normal
  // matrix (rotation about the correspondences' centroid, scaled by their radius of gyration: both in metres of surface
  // motion) at least this fraction of the largest. An orthogonal corner of three equal faces gives
  // about 0.25; a floor and one wall give noise level (under 1e-3). 0.02 means the weakest
  // direction is held by at least 2 % of the strongest's residual growth per unit motion, i.e. a
  // slide along it costs at least about a seventh of the residual a slide along the strongest costs.
  double min_conditioning = 0.02;
  double min_fitness = 0.3;  // fraction of subsampled source points within max_distance_end_m
  // Point-to-plane RMSE over those inliers; raised to three sigma of both clouds' measured surface noise.
  double max_rmse_m = 0.015;
  void Check() const;
};

struct IcpResult {
  bool success = false;
  std::string reason;  // when !success: what the data did not give
  bool converged = false;
  Mat4 target_from_source = Mat4::Identity();
  double rmse_m = 0;   // point-to-plane over the inliers at max_distance_end_m
  double fitness = 0;  // overlap: fraction of subsampled source points with a target point within it
  int iterations = 0;
  int correspondences = 0;  // inliers at the result
  // Eigenvalues of the normalised 6x6 normal matrix over the largest, increasing (index 0 = the
  // weakest direction); conditioning = eigenvalue_ratios[0].
  std::array<double, 6> eigenvalue_ratios{0, 0, 0, 0, 0, 0};
  double conditioning = 0;
  // Per coordinate direction (rotation about x, y, z, then translation along x, y, z): how well the
  // geometry fixes it allowing for the others (1 / (largest eigenvalue * inverse-matrix diagonal)),
  // so a direction tied to a free one reads low too.
  std::array<double, 6> direction_conditioning{0, 0, 0, 0, 0, 0};
  std::string weakest_direction;             // e.g. "translation along (0.00, 1.00, 0.00)"
  int target_points = 0, source_points = 0;  // after subsampling
  // The noise as measured on the target's flat neighbourhoods: spread off their planes, and the spread of
  // their normals' directions; the limits in force were derived from them (at least the options' floors).
  double surface_sigma_m = 0, normal_sigma_rad = 0;
  double min_conditioning = 0, max_rmse_m = 0;
  // Convergence: the last step at the final distance (metres of surface motion) and the motion still to
  // come from the steps' geometric decay; slow_convergence when the iterations ran out but that is below
  // the noise.
  double last_step_m = 0, remaining_m = 0;
  bool slow_convergence = false;
  // The pose's standard errors from the measured noise (point sigma: both clouds' surface noise, never the
  // residual, so a poor fit does not make them larger) over the constraint the correspondences give in each
  // direction (the inverse of the unnormalised 6x6 normal matrix): the largest translation error at
  // rotation_centre (target frame, the correspondences' centroid) and the largest rotation error about it.
  // A point at distance rho from the centre moves by about pose_sigma_translation_m + pose_sigma_rotation_rad
  // * rho. Infinite when a direction is free.
  double pose_sigma_translation_m = 0, pose_sigma_rotation_rad = 0;
  Vec3 rotation_centre = Vec3::Zero();
  // How far the pose slides along its weakest direction before that slide costs as much as a per-point error
  // of the point sigma: point sigma / sqrt(weakest eigenvalue of the per-correspondence normal matrix), metres
  // of surface motion. A bias of the noise's size in every correspondence (a calibration, a smoothing of the
  // surfaces) can move the pose that far along it.
  double weakest_slide_m = 0;
};

// Refines target_from_source from `initial`. Deterministic (no randomness, fixed order).
IcpResult PointToPlaneIcp(const Cloud& target, const Cloud& source, const Mat4& initial_target_from_source,
                          const IcpOptions& options = {}, JobControl* job = nullptr);

}  // namespace stationreg
