#pragma once
// Coarse registration from the geometry alone, for stations whose photos share too little and whose
// planes do not fix the alignment: both clouds averaged on a voxel grid, normals by PCA oriented
// towards the scanner, FPFH descriptors (Rusu et al., 2009: simplified point feature histograms over
// a radius, each point's own plus the distance-weighted sum of its neighbours'), mutual nearest
// neighbours in descriptor space, RANSAC-Kabsch on the matched points with its alternatives, and
// verification by how much of the source cloud each hypothesis brings onto the target after a short
// point-to-plane refinement. The answer is taken only when it is clearly better than every clearly
// different alternative: a symmetric or repetitive scene is refused with that reason, not guessed.
#include <array>
#include <string>
#include <vector>

#include "core/common/progress.h"
#include "core/geometry/transform.h"
#include "core/registration/coarse.h"
#include "core/station/cloud.h"

namespace stationreg {

struct GeometryCoarseOptions {
  // Both clouds are averaged on this voxel grid; when either would keep more than max_points
  // points, the voxel grows (by at least a quarter at a time) until neither does, so a large site
  // costs no more than a room. Every radius below is in units of the voxel actually used.
  double voxel_m = 0.05;
  int max_points = 12000;
  // Normals: PCA over the nearest normal_max_neighbours points within normal_radius_voxels.
  double normal_radius_voxels = 2.0;
  int normal_max_neighbours = 30;
  // FPFH: over the nearest feature_max_neighbours points within feature_radius_voxels.
  double feature_radius_voxels = 5.0;
  int feature_max_neighbours = 100;
  // Matching: each source point to its nearest target descriptor, kept when the two are each other's
  // nearest (mutual) and, below 1, when the nearest is closer than ratio x the second nearest.
  bool mutual = true;
  double ratio = 1.0;
  // RANSAC-Kabsch on the matched points; inlier threshold in voxels, the rest as in ransac (its
  // inlier_threshold_m is replaced by inlier_threshold_voxels x voxel).
  double inlier_threshold_voxels = 1.5;
  RansacKabschOptions ransac = [] {
    RansacKabschOptions o;
    o.max_iterations = 100000;
    o.min_inliers = 15;
    o.alternatives = 6;
    o.alternative_rotation_deg = 10.0;
    o.alternative_translation_m = 0.3;
    o.seed = 7;
    return o;
  }();
  // Verification: each hypothesis is refined by a point-to-plane ICP (refine: on both clouds averaged
  // at refine_voxel_voxels, at most refine_max_points source points, correspondences from
  // refine_start_voxels down to refine_end_voxels), then scored by its agreement, the fraction of the
  // source's voxel points within verify_distance_voxels of a target voxel point (the unrefined
  // hypothesis is kept when it agrees better). The best must reach min_agreement, and no alternative
  // that stays clearly different (over alternative_rotation_deg or alternative_translation_m of the
  // ransac options) may reach ambiguity_ratio of the best's agreement.
  bool refine = true;
  double refine_voxel_voxels = 0.3;
  int refine_max_points = 5000;
  double refine_start_voxels = 1.6;
  double refine_end_voxels = 0.4;
  int refine_iterations = 30;
  double verify_distance_voxels = 1.0;
  double min_agreement = 0.25;
  double ambiguity_ratio = 0.9;
  int threads = 0;  // 0 = all cores; results do not depend on it
  void Check() const;
};

// A cloud reduced for descriptors: voxel averages, their normals and FPFH descriptors (33 bins:
// 11 of the angle theta, 11 of alpha, 11 of phi; each third sums to about 200: its own SPFH plus its
// neighbours' weighted sum, 100 each).
// Points without a normal (too few neighbours) are left out.
struct GeometryFeatures {
  double voxel_m = 0;
  std::vector<Eigen::Vector3f> points, normals;
  std::vector<std::array<float, 33>> descriptors;
};

// The voxel both clouds of a pair are reduced with (see GeometryCoarseOptions::max_points).
double GeometryVoxel(const Cloud& target, const Cloud& source, const GeometryCoarseOptions& options);

// Voxel averages of `cloud` at `voxel_m`, normals oriented towards `origin` (the scanner position in
// the cloud's frame), FPFH descriptors. Deterministic and independent of the thread count.
GeometryFeatures ComputeGeometryFeatures(const Cloud& cloud, const Vec3& origin, double voxel_m,
                                         const GeometryCoarseOptions& options = {}, JobControl* job = nullptr);

struct GeometryCoarseResult {
  bool success = false;
  std::string reason;
  Mat4 target_from_source = Mat4::Identity();
  double voxel_m = 0;                        // voxel used for both clouds
  int target_points = 0, source_points = 0;  // voxel points with a descriptor
  int correspondences = 0;                   // descriptor matches after the mutual (and ratio) test
  int inliers = 0;                           // RANSAC inliers of the best hypothesis
  double rmse_m = 0;                         // of those inliers
  int iterations = 0;                        // RANSAC iterations
  int hypotheses = 0;                        // clearly different hypotheses verified
  double agreement = 0;                      // of the result (see GeometryCoarseOptions)
  double runner_up_agreement = 0;            // the best clearly different alternative, 0 when none
  std::vector<std::string> notes;
};

// Alignment from the clouds' geometry alone, without an initial guess. `*_origin`: the scanner
// positions in each station's frame (normals are oriented towards them).
GeometryCoarseResult GeometryCoarseRegister(const Cloud& target, const Vec3& target_origin, const Cloud& source,
                                            const Vec3& source_origin, const GeometryCoarseOptions& options = {},
                                            JobControl* job = nullptr);

}  // namespace stationreg
