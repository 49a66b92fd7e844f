#pragma once
// Global adjustment of station poses over all pair constraints: a pose graph on SE(3) (one node per
// station), solved by Ceres with a robust (Huber) loss per pair, sparse and single-threaded so that
// the result is deterministic. Loops are the
// fundamental cycles of a BFS spanning tree from the reference; a pair that disagrees with the
// others around its loops is flagged and left out of the adjustment rather than averaged in.
#include <Eigen/Core>
#include <string>
#include <vector>

#include "core/geometry/transform.h"

namespace stationreg {

struct PoseGraphEdge {
  int target = -1, source = -1;  // node indices
  Mat4 target_from_source = Mat4::Identity();
  // Information (inverse covariance) of the residual [translation (m); rotation vector (rad)], both
  // expressed in the target frame.
  Eigen::Matrix<double, 6, 6> information = Eigen::Matrix<double, 6, 6>::Identity();
};

struct PoseGraphOptions {
  // A pair whose measurement differs from what the rest of the graph says by more than its own predicted
  // uncertainty allows is flagged: its 6-D residual against the adjusted poses, whitened by its
  // information (the Mahalanobis distance), beyond loop_sigmas. 5 standard deviations: a pair that agrees
  // within its uncertainty exceeds it with a probability of about 3e-4 (chi-square, 6 degrees of freedom).
  double loop_sigmas = 5.0;
  // Whatever its uncertainty, a pair differing by more than this is flagged too (either limit exceeded
  // flags), so that a pair that claims a large uncertainty cannot carry a gross error in.
  double max_rotation_deg = 1.0;
  double max_translation_m = 0.05;
  int max_iterations = 50;
  // Each pair's whitened residual (in standard deviations of its own information) is under a Huber
  // loss: quadratic up to this many standard deviations, linear beyond, so one poorly measured pair
  // pulls the others less than a squared cost would.
  double robust_sigmas = 3.0;
  void Check() const;
};

struct PoseGraphLoop {
  std::vector<int> nodes;  // in order around the loop, first node not repeated
  std::vector<int> edges;  // the edges around it
  // Composition of the measured pairs around the loop (identity when they agree).
  double rotation_error_before_deg = 0, translation_error_before_m = 0;
  // After the adjustment the poses close every loop exactly; what is left is how far the adjusted
  // poses sit from the measured pairs: the largest pair residual around the loop (excluded pairs
  // not counted).
  double rotation_error_after_deg = 0, translation_error_after_m = 0;
  // Closure before within what the loop's pairs predict: loop_sigmas times the root sum of squares of
  // their standard deviations (a rotation's lever arm being the pair's translation), and within the fixed
  // limits scaled by the square root of the loop's length.
  bool consistent = true;
  double rotation_tolerance_deg = 0, translation_tolerance_m = 0;  // the bound the closure was checked against
};

struct PoseGraphResult {
  bool success = false;
  std::string reason;
  std::vector<Mat4> world_from_node;  // valid where reached[i]
  std::vector<bool> reached;
  std::vector<bool> edge_excluded;       // flagged pairs, left out of the adjustment
  std::vector<std::string> edge_reason;  // why, for excluded edges
  // Per edge, the residual of the adjusted poses against its measurement, and that residual in standard
  // deviations of the pair's own uncertainty (the Mahalanobis distance under its information).
  std::vector<double> edge_rotation_residual_deg, edge_translation_residual_m, edge_sigmas;
  std::vector<PoseGraphLoop> loops;
  int iterations = 0;
};

// `reference`: the node fixed at the identity. Nodes not connected to it are left unreached.
PoseGraphResult OptimizePoseGraph(int node_count, int reference, const std::vector<PoseGraphEdge>& edges,
                                  const PoseGraphOptions& options = {});

// The relative residual E = inv(W_t) W_s inv(Z) as (rotation deg, translation m).
void RelativeResidual(const Mat4& world_from_target, const Mat4& world_from_source, const Mat4& target_from_source,
                      double* rotation_deg, double* translation_m);

}  // namespace stationreg
