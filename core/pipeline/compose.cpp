// From pairs to stations: world_from_station from the reference over the ok pairs, with the global
// adjustment and the loop check of pose_graph.h.
#include <algorithm>
#include <array>
#include <cmath>
#include <sstream>

#include "core/common/error.h"
#include "core/pipeline/pipeline.h"

namespace stationreg {
namespace {

// The pair's information for the pose graph: its own predicted uncertainty, diagonal in the target frame.
// The fine step's point residual (its RMSE: the planes' or, when the whole-cloud ICP gave the pose, the
// ICP's; at least 2 mm) is the pose's standard deviation along a direction held as well as by an orthogonal
// corner; a direction held less well (axis strength s of the planes, or for the whole-cloud ICP its
// per-direction conditioning over a corner's 0.25) carries s times the information (information adds over
// the constraints; s is clamped to [0.05, 1]). Rotation: that deviation over a 3 m lever arm (at least
// 0.5 mrad). A direction the planes left free and the pipeline kept from a photo coarse estimate has that
// estimate's predicted deviation (CoarseResult::translation_sigma_m). A coarse-only pair: its coarse RMSE (at least 2
// cm) and over the same lever arm (at least 5 mrad).
Eigen::Matrix<double, 6, 6> PairInformation(const PairResult& p, const PipelineOptions& options) {
  constexpr double kLever = 3.0;
  std::array<double, 3> sigma_t{0.02, 0.02, 0.02}, sigma_r{0.005, 0.005, 0.005};
  if (p.fine && p.FineOk()) {
    const bool by_icp = p.fine_decision->method != FineMethod::kPlanes && p.icp;
    const double s0 = std::max(by_icp ? p.icp->rmse_m : p.fine->rmse_m, 0.002);
    const double r0 = std::max(s0 / kLever, 0.0005);
    for (int i = 0; i < 3; ++i) {
      double st = p.fine->axis_strength[i], sr = p.fine->rotation_strength[i];
      if (by_icp) {
        sr = p.icp->direction_conditioning[i] / 0.25;
        st = p.icp->direction_conditioning[3 + i] / 0.25;
      }
      st = std::clamp(st, 0.05, 1.0);
      sr = std::clamp(sr, 0.05, 1.0);
      sigma_t[i] = s0 / std::sqrt(st);
      sigma_r[i] = r0 / std::sqrt(sr);
      const bool kept_from_start = !by_icp && p.fine_decision->direction_from_start &&
                                   p.fine->axis_strength[i] < options.fine.min_axis_strength && p.coarse;
      if (kept_from_start) sigma_t[i] = std::max(sigma_t[i], p.coarse->translation_sigma_m);
    }
  } else if (p.coarse && p.coarse->success && p.coarse_method == CoarseMethod::kPhotos) {
    const double s0 = std::max(p.coarse->rmse_m, 0.02);
    sigma_t = {s0, s0, s0};
    const double r0 = std::max(s0 / kLever, 0.005);
    sigma_r = {r0, r0, r0};
  }
  Eigen::Matrix<double, 6, 6> info = Eigen::Matrix<double, 6, 6>::Zero();
  for (int i = 0; i < 3; ++i) {
    info(i, i) = 1.0 / (sigma_t[i] * sigma_t[i]);
    info(3 + i, 3 + i) = 1.0 / (sigma_r[i] * sigma_r[i]);
  }
  return info;
}

// A station's cloud shift: from the pairs that name it (they carry it from registration or from the
// result file), else from its loaded cloud.
Vec3 StationShift(const Project& project, const ProjectResult& result, int index) {
  const std::string& id = project.stations[index].id;
  for (const PairResult& p : result.pairs) {
    if (p.target == id) return p.target_shift;
    if (p.source == id) return p.source_shift;
  }
  return project.stations[index].cloud.shift;
}

Mat4 Translation(const Vec3& t) {
  Mat4 m = Mat4::Identity();
  m.topRightCorner<3, 1>() = t;
  return m;
}

}  // namespace

// The reference of a project whose pairs were found automatically and that names none: the station with the
// most ok links in the largest group of stations the ok pairs join (ties: the earlier station in the file), so
// that a station listed first which joins few others does not leave the site unregistered. Any other project:
// its own `reference`, else its first station.
std::string ReferenceOf(const Project& project, const std::vector<PairResult>& pairs) {
  if (!project.auto_pairs || !project.reference.empty()) return project.ReferenceId();
  const int n = static_cast<int>(project.stations.size());
  std::vector<int> parent(n), links(n, 0);
  for (int i = 0; i < n; ++i) parent[i] = i;
  const auto root = [&](int i) {
    while (parent[i] != i) i = parent[i] = parent[parent[i]];
    return i;
  };
  for (const PairResult& p : pairs) {
    if (!p.ok) continue;
    const int t = project.FindStation(p.target), s = project.FindStation(p.source);
    if (t < 0 || s < 0 || t == s) continue;
    ++links[t];
    ++links[s];
    const int a = root(t), b = root(s);
    if (a != b) parent[std::max(a, b)] = std::min(a, b);
  }
  std::vector<int> size(n, 0);
  for (int i = 0; i < n; ++i) ++size[root(i)];
  int best = -1;
  for (int i = 0; i < n; ++i) {
    if (best < 0 || size[root(i)] > size[root(best)] ||
        (size[root(i)] == size[root(best)] && root(i) == root(best) && links[i] > links[best]))
      best = i;
  }
  return best < 0 ? project.ReferenceId() : project.stations[best].id;
}

Mat4 FileFromHeld(const Mat4& m, const Vec3& target_shift, const Vec3& source_shift) {
  if (target_shift == Vec3::Zero() && source_shift == Vec3::Zero()) return m;
  return Translation(target_shift) * m * Translation(-source_shift);
}

Mat4 HeldFromFile(const Mat4& m, const Vec3& target_shift, const Vec3& source_shift) {
  if (target_shift == Vec3::Zero() && source_shift == Vec3::Zero()) return m;
  return Translation(-target_shift) * m * Translation(source_shift);
}

void ComposeStations(const Project& project, const PipelineOptions& options, ProjectResult* result) {
  ComposeStationsFrom(project, options, ReferenceOf(project, result->pairs), result);
}

void ComposeStationsFrom(const Project& project, const PipelineOptions& options, const std::string& ref_id,
                         ProjectResult* result) {
  const int n = static_cast<int>(project.stations.size());
  const int ref = project.FindStation(ref_id);
  if (ref < 0) throw InputError(project.path + ": the reference station '" + ref_id + "' is not in the project");
  result->reference = ref_id;
  result->loops.clear();

  PoseGraphOptions pg = options.pose_graph;
  if (options.stage == Stage::kCoarse) {
    pg.max_rotation_deg = std::max(pg.max_rotation_deg, 5.0);
    pg.max_translation_m = std::max(pg.max_translation_m, 0.25);
  }

  std::vector<PoseGraphEdge> edges;
  std::vector<int> edge_pair;
  for (size_t i = 0; i < result->pairs.size(); ++i) {
    const PairResult& p = result->pairs[i];
    if (!p.ok) continue;
    const int t = project.FindStation(p.target), s = project.FindStation(p.source);
    if (t < 0 || s < 0 || t == s) continue;
    PoseGraphEdge e;
    e.target = t;
    e.source = s;
    e.target_from_source = p.target_from_source;
    e.information = PairInformation(p, options);
    edges.push_back(e);
    edge_pair.push_back(static_cast<int>(i));
  }
  const PoseGraphResult g = OptimizePoseGraph(n, ref, edges, pg);
  if (!g.success) throw InputError(project.path + ": " + g.reason);

  for (PairResult& p : result->pairs) p.adjustment.reset();
  for (size_t e = 0; e < edges.size(); ++e) {
    PairResult& p = result->pairs[edge_pair[e]];
    if (g.reached[edges[e].target] && g.reached[edges[e].source])
      p.adjustment =
          PairResult::Residual{g.edge_rotation_residual_deg[e], g.edge_translation_residual_m[e], g.edge_sigmas[e]};
    if (!g.edge_excluded[e]) continue;
    p.ok = false;
    p.flagged = true;
    p.reason = "loop check: " + g.edge_reason[e];
  }
  for (const PoseGraphLoop& l : g.loops) {
    LoopResult lr;
    for (int node : l.nodes) lr.stations.push_back(project.stations[node].id);
    lr.rotation_error_before_deg = l.rotation_error_before_deg;
    lr.translation_error_before_m = l.translation_error_before_m;
    lr.rotation_error_after_deg = l.rotation_error_after_deg;
    lr.translation_error_after_m = l.translation_error_after_m;
    lr.consistent = l.consistent;
    lr.rotation_tolerance_deg = l.rotation_tolerance_deg;
    lr.translation_tolerance_m = l.translation_tolerance_m;
    result->loops.push_back(lr);
  }

  // The world frame is the reference's frame, or the reference's known pose when the project has one.
  // The pose graph works between held clouds (file frames minus their shifts); world_from_station is
  // given in the file frames, with the shifts added back in double.
  const Mat4 world_from_ref_file = project.stations[ref].world_from_station.value_or(Mat4::Identity());
  const Mat4 world_from_ref = world_from_ref_file * Translation(StationShift(project, *result, ref));
  result->stations.clear();
  for (int i = 0; i < n; ++i) {
    const Station& st = project.stations[i];
    StationResult sr;
    if (i == ref) {
      sr.status = StationStatus::kReference;
      sr.world_from_station = world_from_ref_file;
    } else if (g.reached[i]) {
      sr.status = StationStatus::kRegistered;
      sr.world_from_station = world_from_ref * g.world_from_node[i] * Translation(-StationShift(project, *result, i));
    } else {
      sr.status = StationStatus::kUnregistered;
      std::ostringstream why;
      why << "no chain of ok pairs joins it to the reference " << ref_id;
      std::vector<std::string> failed;
      for (const PairResult& p : result->pairs) {
        if (p.ok || (p.target != st.id && p.source != st.id)) continue;
        failed.push_back(p.target + "-" + p.source + " failed: " + p.reason);
      }
      if (failed.empty()) {
        bool listed = false;
        for (const PairResult& p : result->pairs) listed |= p.target == st.id || p.source == st.id;
        if (!listed) why << " (no pair in the project names it: add one to 'pairs')";
      } else {
        why << " (";
        for (size_t k = 0; k < failed.size(); ++k) why << (k ? "; " : "") << failed[k];
        why << ")";
      }
      sr.reason = why.str();
    }
    result->stations[st.id] = sr;
  }
}

}  // namespace stationreg
