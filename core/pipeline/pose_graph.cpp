#include "core/pipeline/pose_graph.h"

#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <deque>
#include <limits>
#include <sstream>

#include "core/common/error.h"

namespace stationreg {
namespace {

using Vec6 = Eigen::Matrix<double, 6, 1>;
using Mat6 = Eigen::Matrix<double, 6, 6>;

struct Graph {
  int n = 0;
  int reference = 0;
  const std::vector<PoseGraphEdge>* edges = nullptr;
  // adjacency: per node, (edge index) in ascending order
  std::vector<std::vector<int>> adjacency;
};

// BFS from the reference over the active edges, composing measured poses; also returns the tree
// parent edge of each node (-1 for the reference and unreached nodes).
void ComposeTree(const Graph& g, const std::vector<bool>& active, std::vector<Mat4>* poses, std::vector<bool>* reached,
                 std::vector<int>* parent_edge, std::vector<int>* depth) {
  poses->assign(g.n, Mat4::Identity());
  reached->assign(g.n, false);
  parent_edge->assign(g.n, -1);
  depth->assign(g.n, 0);
  std::deque<int> queue{g.reference};
  (*reached)[g.reference] = true;
  while (!queue.empty()) {
    const int u = queue.front();
    queue.pop_front();
    for (int e : g.adjacency[u]) {
      if (!active[e]) continue;
      const PoseGraphEdge& edge = (*g.edges)[e];
      const int v = edge.target == u ? edge.source : edge.target;
      if ((*reached)[v]) continue;
      (*reached)[v] = true;
      (*parent_edge)[v] = e;
      (*depth)[v] = (*depth)[u] + 1;
      (*poses)[v] = edge.target == u ? (*poses)[u] * edge.target_from_source
                                     : (*poses)[u] * InverseRigid(edge.target_from_source);
      queue.push_back(v);
    }
  }
}

// The residual of one pair for Ceres: E = inv(W_t) W_s inv(Z) as [translation; rotation vector],
// whitened by the pair's square-root information (so a residual of 1 is one standard deviation).
struct PairCost {
  PairCost(const Mat4& target_from_source, const Mat6& sqrt_information) : sqrt_info(sqrt_information) {
    const Eigen::Quaterniond qz(ProjectToRotation(target_from_source.topLeftCorner<3, 3>()));
    qz_inv = qz.conjugate();
    tz = target_from_source.topRightCorner<3, 1>();
  }
  template <class T>
  bool operator()(const T* qt_p, const T* tt_p, const T* qs_p, const T* ts_p, T* out) const {
    const Eigen::Map<const Eigen::Quaternion<T>> qt(qt_p), qs(qs_p);
    const Eigen::Map<const Eigen::Matrix<T, 3, 1>> tt(tt_p), ts(ts_p);
    const Eigen::Quaternion<T> qzi = qz_inv.cast<T>();
    const Eigen::Quaternion<T> qe = qt.conjugate() * qs * qzi;
    // E.t = R_t^T (t_s - t_t - R_s R_z^T t_z)
    const Eigen::Matrix<T, 3, 1> te = qt.conjugate() * (ts - tt - (qs * qzi) * tz.cast<T>());
    const T wxyz[4] = {qe.w(), qe.x(), qe.y(), qe.z()};
    T aa[3];
    ceres::QuaternionToAngleAxis(wxyz, aa);
    Eigen::Matrix<T, 6, 1> r;
    r << te[0], te[1], te[2], aa[0], aa[1], aa[2];
    Eigen::Map<Eigen::Matrix<T, 6, 1>> whitened(out);
    whitened = sqrt_info.cast<T>() * r;
    return true;
  }
  Mat6 sqrt_info;
  Eigen::Quaterniond qz_inv;
  Vec3 tz;
};

// Non-linear least squares over the reached nodes except the reference (Ceres, sparse normal
// Cholesky in Eigen, one thread: deterministic), each pair under a Huber loss at robust_sigmas of its
// own standard deviation. Returns iterations.
int Adjust(const Graph& g, const std::vector<bool>& active, const std::vector<bool>& reached,
           const PoseGraphOptions& options, std::vector<Mat4>* poses) {
  int nv = 0;
  for (int i = 0; i < g.n; ++i) nv += reached[i] && i != g.reference;
  if (nv == 0) return 0;
  const auto& edges = *g.edges;
  std::vector<Eigen::Quaterniond> q(g.n);
  std::vector<Vec3> t(g.n);
  for (int i = 0; i < g.n; ++i) {
    q[i] = Eigen::Quaterniond(ProjectToRotation((*poses)[i].topLeftCorner<3, 3>()));
    t[i] = (*poses)[i].topRightCorner<3, 1>();
  }
  ceres::Problem::Options po;
  po.manifold_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  ceres::Problem problem(po);
  ceres::EigenQuaternionManifold quaternion_manifold;
  int residual_blocks = 0;
  for (size_t e = 0; e < edges.size(); ++e) {
    const PoseGraphEdge& edge = edges[e];
    if (!active[e] || !reached[edge.target] || !reached[edge.source]) continue;
    const Mat6 info = 0.5 * (edge.information + edge.information.transpose());
    const Eigen::LLT<Mat6> llt(info);
    Mat6 sqrt_info = llt.info() == Eigen::Success ? Mat6(llt.matrixU()) : Mat6(Mat6::Identity());
    auto* cost =
        new ceres::AutoDiffCostFunction<PairCost, 6, 4, 3, 4, 3>(new PairCost(edge.target_from_source, sqrt_info));
    ceres::LossFunction* loss = new ceres::HuberLoss(options.robust_sigmas);
    problem.AddResidualBlock(cost, loss, q[edge.target].coeffs().data(), t[edge.target].data(),
                             q[edge.source].coeffs().data(), t[edge.source].data());
    ++residual_blocks;
  }
  if (residual_blocks == 0) return 0;
  for (int i = 0; i < g.n; ++i) {
    if (!reached[i] || !problem.HasParameterBlock(q[i].coeffs().data())) continue;
    problem.SetManifold(q[i].coeffs().data(), &quaternion_manifold);
    if (i == g.reference) {
      problem.SetParameterBlockConstant(q[i].coeffs().data());
      problem.SetParameterBlockConstant(t[i].data());
    }
  }
  ceres::Solver::Options so;
  so.max_num_iterations = options.max_iterations;
  so.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  so.sparse_linear_algebra_library_type = ceres::EIGEN_SPARSE;
  so.num_threads = 1;
  so.function_tolerance = 1e-14;
  so.gradient_tolerance = 1e-14;
  so.parameter_tolerance = 1e-12;
  so.logging_type = ceres::SILENT;
  so.minimizer_progress_to_stdout = false;
  ceres::Solver::Summary summary;
  ceres::Solve(so, &problem, &summary);
  for (int i = 0; i < g.n; ++i) {
    if (!reached[i] || i == g.reference) continue;
    (*poses)[i] = MakeRigid(q[i].normalized().toRotationMatrix(), t[i]);
  }
  return static_cast<int>(summary.iterations.size());
}

// The edge's residual E = inv(W_t) W_s inv(Z) as [translation; rotation vector], the PairCost's
// convention, and its Mahalanobis distance under the edge's information (standard deviations).
double EdgeSigmas(const PoseGraphEdge& edge, const Mat4& world_from_target, const Mat4& world_from_source) {
  const Mat4 E = InverseRigid(world_from_target) * world_from_source * InverseRigid(edge.target_from_source);
  const Eigen::AngleAxisd aa(ProjectToRotation(E.topLeftCorner<3, 3>()));
  Vec6 r;
  r.head<3>() = E.topRightCorner<3, 1>();
  r.tail<3>() = aa.angle() * aa.axis();
  const Mat6 info = 0.5 * (edge.information + edge.information.transpose());
  return std::sqrt(std::max(0.0, r.dot(info * r)));
}

// The edge's predicted standard deviations from its information: the largest over directions, of
// translation (m) and of rotation (rad).
void EdgeDeviation(const PoseGraphEdge& edge, double* sigma_t, double* sigma_r) {
  const Mat6 info = 0.5 * (edge.information + edge.information.transpose());
  Eigen::SelfAdjointEigenSolver<Mat6> es(info);
  Mat6 cov = Mat6::Zero();
  for (int k = 0; k < 6; ++k) {
    const double l = std::max(es.eigenvalues()(k), 1e-12);
    cov += es.eigenvectors().col(k) * es.eigenvectors().col(k).transpose() / l;
  }
  *sigma_t = std::sqrt(Eigen::SelfAdjointEigenSolver<Mat3>(cov.topLeftCorner<3, 3>()).eigenvalues()(2));
  *sigma_r = std::sqrt(Eigen::SelfAdjointEigenSolver<Mat3>(cov.bottomRightCorner<3, 3>()).eigenvalues()(2));
}

// How far an edge disagrees with poses, as a fraction of what the loop check allows: the larger of its
// Mahalanobis distance over loop_sigmas and its rotation and translation over the fixed limits.
double Disagreement(const PoseGraphEdge& edge, const Mat4& world_from_target, const Mat4& world_from_source,
                    const PoseGraphOptions& o) {
  double rd, tm;
  RelativeResidual(world_from_target, world_from_source, edge.target_from_source, &rd, &tm);
  return std::max({rd / o.max_rotation_deg, tm / o.max_translation_m,
                   EdgeSigmas(edge, world_from_target, world_from_source) / o.loop_sigmas});
}

// Largest normalised residual (Disagreement) over the active edges.
double WorstResidual(const Graph& g, const std::vector<bool>& active, const std::vector<bool>& reached,
                     const std::vector<Mat4>& poses, const PoseGraphOptions& o, int* worst_edge) {
  double worst = 0;
  if (worst_edge) *worst_edge = -1;
  for (size_t e = 0; e < g.edges->size(); ++e) {
    const PoseGraphEdge& edge = (*g.edges)[e];
    if (!active[e] || !reached[edge.target] || !reached[edge.source]) continue;
    const double v = Disagreement(edge, poses[edge.target], poses[edge.source], o);
    if (v > worst) {
      worst = v;
      if (worst_edge) *worst_edge = static_cast<int>(e);
    }
  }
  return worst;
}

int CountReached(const std::vector<bool>& r) { return static_cast<int>(std::count(r.begin(), r.end(), true)); }

struct Solution {
  std::vector<Mat4> poses;
  std::vector<bool> reached;
  std::vector<int> parent, depth;
  int iterations = 0;
};

Solution Solve(const Graph& g, const std::vector<bool>& active, const PoseGraphOptions& options) {
  Solution s;
  ComposeTree(g, active, &s.poses, &s.reached, &s.parent, &s.depth);
  s.iterations = Adjust(g, active, s.reached, options, &s.poses);
  return s;
}

std::string Fmt(double v, int prec) {
  std::ostringstream os;
  os.setf(std::ios::fixed);
  os.precision(prec);
  os << v;
  return os.str();
}

}  // namespace

void PoseGraphOptions::Check() const {
  if (!(max_rotation_deg > 0)) throw InputError("pose graph: max_rotation_deg must be > 0");
  if (!(max_translation_m > 0)) throw InputError("pose graph: max_translation_m must be > 0");
  if (max_iterations < 1) throw InputError("pose graph: max_iterations must be >= 1");
  if (!(robust_sigmas > 0)) throw InputError("pose graph: robust_sigmas must be > 0");
  if (!(loop_sigmas > 0)) throw InputError("pose graph: loop_sigmas must be > 0");
}

void RelativeResidual(const Mat4& world_from_target, const Mat4& world_from_source, const Mat4& target_from_source,
                      double* rotation_deg, double* translation_m) {
  const Mat4 E = InverseRigid(world_from_target) * world_from_source * InverseRigid(target_from_source);
  *rotation_deg = RotationAngleDeg(E.topLeftCorner<3, 3>());
  *translation_m = E.topRightCorner<3, 1>().norm();
}

PoseGraphResult OptimizePoseGraph(int node_count, int reference, const std::vector<PoseGraphEdge>& edges,
                                  const PoseGraphOptions& options) {
  options.Check();
  PoseGraphResult result;
  if (node_count <= 0 || reference < 0 || reference >= node_count) {
    result.reason = "pose graph: the reference is not one of the stations";
    return result;
  }
  Graph g;
  g.n = node_count;
  g.reference = reference;
  g.edges = &edges;
  g.adjacency.assign(node_count, {});
  for (size_t e = 0; e < edges.size(); ++e) {
    const auto& edge = edges[e];
    if (edge.target < 0 || edge.target >= node_count || edge.source < 0 || edge.source >= node_count ||
        edge.target == edge.source) {
      result.reason = "pose graph: pair " + std::to_string(e) + " does not join two distinct stations";
      return result;
    }
    g.adjacency[edge.target].push_back(static_cast<int>(e));
    g.adjacency[edge.source].push_back(static_cast<int>(e));
  }

  const size_t m = edges.size();
  std::vector<bool> active(m, true);
  result.edge_excluded.assign(m, false);
  result.edge_reason.assign(m, "");

  // Flag, one at a time, the pair whose removal best explains the disagreement.
  Solution sol = Solve(g, active, options);
  const int reached_all = CountReached(sol.reached);
  for (size_t round = 0; round < m; ++round) {
    if (WorstResidual(g, active, sol.reached, sol.poses, options, nullptr) <= 1.0) break;
    int best = -1;
    double best_rest = std::numeric_limits<double>::infinity(), best_disagreement = 0, best_weight = 0;
    int ties = 0;
    Solution best_sol;
    for (size_t c = 0; c < m; ++c) {
      if (!active[c]) continue;
      std::vector<bool> trial = active;
      trial[c] = false;
      Solution s = Solve(g, trial, options);
      if (CountReached(s.reached) < reached_all) continue;  // a bridge: nothing else checks it
      const double rest = WorstResidual(g, trial, s.reached, s.poses, options, nullptr);
      const double disagreement = Disagreement(edges[c], s.poses[edges[c].target], s.poses[edges[c].source], options);
      const double weight = edges[c].information.trace();
      const double tol = 1e-6 * (1 + best_rest);
      bool better = false;
      if (rest < best_rest - tol) {
        better = true;
        ties = 0;
      } else if (rest <= best_rest + tol) {
        ++ties;
        if (disagreement > best_disagreement * (1 + 1e-6)) better = true;
        else if (disagreement >= best_disagreement * (1 - 1e-6) && weight < best_weight) better = true;
      }
      if (better) {
        best = static_cast<int>(c);
        best_rest = rest;
        best_disagreement = disagreement;
        best_weight = weight;
        best_sol = std::move(s);
      }
    }
    if (best < 0) break;
    double rd, tm;
    RelativeResidual(best_sol.poses[edges[best].target], best_sol.poses[edges[best].source],
                     edges[best].target_from_source, &rd, &tm);
    const double sigmas =
        EdgeSigmas(edges[best], best_sol.poses[edges[best].target], best_sol.poses[edges[best].source]);
    double sd_t, sd_r;
    EdgeDeviation(edges[best], &sd_t, &sd_r);
    active[best] = false;
    result.edge_excluded[best] = true;
    std::string why = "disagrees with the other pairs around its loops by " + Fmt(rd, 2) + " deg / " + Fmt(tm, 3) +
                      " m, " + Fmt(sigmas, 1) + " standard deviations of its own uncertainty (about " +
                      Fmt(sd_r * 180 / M_PI, 3) + " deg / " + Fmt(sd_t, 4) + " m; at most " +
                      Fmt(options.loop_sigmas, 1) + " allowed, and at most " + Fmt(options.max_rotation_deg, 2) +
                      " deg / " + Fmt(options.max_translation_m, 3) + " m); left out of the adjustment";
    if (ties > 0) {
      why +=
          " (its loop has no other pair to tell which one is wrong; this one has the least support: "
          "check the loop's pairs)";
    }
    result.edge_reason[best] = why;
    sol = std::move(best_sol);
  }

  result.world_from_node = sol.poses;
  result.reached = sol.reached;
  result.iterations = sol.iterations;
  result.edge_rotation_residual_deg.assign(m, 0);
  result.edge_translation_residual_m.assign(m, 0);
  result.edge_sigmas.assign(m, 0);
  for (size_t e = 0; e < m; ++e) {
    if (!sol.reached[edges[e].target] || !sol.reached[edges[e].source]) continue;
    RelativeResidual(sol.poses[edges[e].target], sol.poses[edges[e].source], edges[e].target_from_source,
                     &result.edge_rotation_residual_deg[e], &result.edge_translation_residual_m[e]);
    result.edge_sigmas[e] = EdgeSigmas(edges[e], sol.poses[edges[e].target], sol.poses[edges[e].source]);
  }

  // Loops: fundamental cycles of the BFS tree over all pairs, closure of the measurements before.
  std::vector<bool> all(m, true);
  std::vector<Mat4> tree_poses;
  std::vector<bool> tree_reached;
  std::vector<int> parent, depth;
  ComposeTree(g, all, &tree_poses, &tree_reached, &parent, &depth);
  std::vector<bool> in_tree(m, false);
  for (int v = 0; v < node_count; ++v)
    if (parent[v] >= 0) in_tree[parent[v]] = true;
  for (size_t e = 0; e < m; ++e) {
    if (in_tree[e]) continue;
    const int t = edges[e].target, s = edges[e].source;
    if (!tree_reached[t] || !tree_reached[s]) continue;
    PoseGraphLoop loop;
    // Walk both ends up to their common ancestor.
    std::vector<int> up_t{t}, up_s{s}, edges_t, edges_s;
    int a = t, b = s;
    while (a != b) {
      if (depth[a] >= depth[b]) {
        const int pe = parent[a];
        edges_t.push_back(pe);
        a = edges[pe].target == a ? edges[pe].source : edges[pe].target;
        up_t.push_back(a);
      } else {
        const int pe = parent[b];
        edges_s.push_back(pe);
        b = edges[pe].target == b ? edges[pe].source : edges[pe].target;
        up_s.push_back(b);
      }
    }
    // nodes: t ... ancestor ... s
    loop.nodes = up_t;
    for (int i = static_cast<int>(up_s.size()) - 2; i >= 0; --i) loop.nodes.push_back(up_s[i]);
    loop.edges = edges_t;
    for (int i = static_cast<int>(edges_s.size()) - 1; i >= 0; --i) loop.edges.push_back(edges_s[i]);
    loop.edges.push_back(static_cast<int>(e));
    RelativeResidual(tree_poses[t], tree_poses[s], edges[e].target_from_source, &loop.rotation_error_before_deg,
                     &loop.translation_error_before_m);
    // What the loop's pairs predict for its closure: their deviations added in quadrature, a pair's
    // rotation deviation also moving the rest of the loop by its lever arm (the pair's translation).
    double var_t = 0, var_r = 0;
    for (int le : loop.edges) {
      double sd_t, sd_r;
      EdgeDeviation(edges[le], &sd_t, &sd_r);
      const double lever = edges[le].target_from_source.topRightCorner<3, 1>().norm();
      var_t += sd_t * sd_t + (sd_r * lever) * (sd_r * lever);
      var_r += sd_r * sd_r;
    }
    const double scale = std::sqrt(static_cast<double>(loop.edges.size()));
    loop.rotation_tolerance_deg =
        std::min(options.max_rotation_deg * scale, options.loop_sigmas * std::sqrt(var_r) * 180 / M_PI);
    loop.translation_tolerance_m = std::min(options.max_translation_m * scale, options.loop_sigmas * std::sqrt(var_t));
    loop.consistent = loop.rotation_error_before_deg <= loop.rotation_tolerance_deg &&
                      loop.translation_error_before_m <= loop.translation_tolerance_m;
    for (int le : loop.edges) {
      if (result.edge_excluded[le]) continue;
      loop.rotation_error_after_deg = std::max(loop.rotation_error_after_deg, result.edge_rotation_residual_deg[le]);
      loop.translation_error_after_m = std::max(loop.translation_error_after_m, result.edge_translation_residual_m[le]);
    }
    result.loops.push_back(std::move(loop));
  }
  result.success = true;
  return result;
}

}  // namespace stationreg
