#include "ui/view_state.h"

#include <algorithm>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <limits>

#include "core/registration/plane_util.h"

namespace stationreg::ui {
namespace {

Vec3 Apply(const Mat4& m, const Vec3& p) { return m.topLeftCorner<3, 3>() * p + m.topRightCorner<3, 1>(); }

Mat4 PoseOf(const Project& project, int i) {
  if (i < 0 || i >= int(project.stations.size())) return Mat4::Identity();
  return project.stations[i].world_from_station.value_or(Mat4::Identity());
}

}  // namespace

std::string Fmt(const char* f, ...) {
  char buf[2048];
  va_list ap;
  va_start(ap, f);
  std::vsnprintf(buf, sizeof(buf), f, ap);
  va_end(ap);
  return buf;
}

Mat4 DisplayPose(const Model& model, const Project& project, int i) {
  const Mat4 current = PoseOf(project, i);
  if (model.moved_source && model.moved_source->target == model.target() &&
      model.moved_source->source == model.source() && i == model.Find(model.source()))
    return PoseOf(project, model.Find(model.target())) * model.moved_source->target_from_source;
  if (model.pose_view == PoseView::kCurrent) return current;
  if (i != model.Find(model.source())) return current;
  const Mat4 world_from_target = PoseOf(project, model.Find(model.target()));
  switch (model.pose_view) {
    case PoseView::kOriginal:
      return i < int(model.stations().size()) ? model.stations()[i].original_world_from_station : current;
    case PoseView::kCoarse: {
      const PairResult* r = model.LatestCoarse();
      if (r && r->coarse && r->coarse->success) return world_from_target * r->coarse->target_from_source;
      if (r && r->plane_coarse && r->plane_coarse->success)
        return world_from_target * r->plane_coarse->target_from_source;
      if (r && r->geometry_coarse && r->geometry_coarse->success)
        return world_from_target * r->geometry_coarse->target_from_source;
      return current;
    }
    case PoseView::kFine: {
      const PairResult* r = model.LatestFine();
      if (r && r->ok) return world_from_target * r->target_from_source;
      return current;
    }
    case PoseView::kCurrent: break;
  }
  return current;
}

Mat4 MoveStation(const Mat4& world_from_station, const Vec3& d, double yaw_deg) {
  const Vec3 o = world_from_station.topRightCorner<3, 1>();
  const Eigen::Matrix3d r = Eigen::AngleAxisd(yaw_deg * M_PI / 180.0, Vec3::UnitZ()).toRotationMatrix();
  Mat4 out = world_from_station;
  out.topLeftCorner<3, 3>() = r * world_from_station.topLeftCorner<3, 3>();
  out.topRightCorner<3, 1>() = o + d;
  return out;
}

std::optional<Vec3> GroundDrag(const Eigen::Vector2d& at, const Eigen::Vector2d& x1, const Eigen::Vector2d& y1,
                               double dx, double dy) {
  // Pixels per metre along world x and y near the point: a 2x2 map from ground metres to pixels.
  Eigen::Matrix2d j;
  j.col(0) = x1 - at;
  j.col(1) = y1 - at;
  const double scale = std::max(j.col(0).norm(), j.col(1).norm());
  if (!(scale > 0) || std::abs(j.determinant()) < 1e-3 * scale * scale) return std::nullopt;
  const Eigen::Vector2d m = j.inverse() * Eigen::Vector2d(dx, dy);
  return Vec3(m.x(), m.y(), 0);
}

double GroundTurnDeg(const Eigen::Vector2d& at, const Eigen::Vector2d& x1, const Eigen::Vector2d& y1,
                     const Eigen::Vector2d& from, const Eigen::Vector2d& to) {
  const Eigen::Vector2d u = from - at, v = to - at;
  if (u.norm() < 1e-9 || v.norm() < 1e-9) return 0;
  // The sweep in view pixels (y down), then its sense on the ground: seen from above, world x then y turn
  // counter-clockwise on the screen, which in y-down pixels is a negative determinant.
  const double sweep = std::atan2(u.x() * v.y() - u.y() * v.x(), u.dot(v));
  const double det = (x1 - at).x() * (y1 - at).y() - (x1 - at).y() * (y1 - at).x();
  return (det < 0 ? -sweep : sweep) * 180.0 / M_PI;
}

std::vector<PlaneStyle> PlaneStyles(const Model& model, const std::vector<Plane>& planes, int station, int ti, int si) {
  std::vector<PlaneStyle> styles(planes.size(), PlaneStyle{{150, 150, 150}, 0.15, true});
  const PairResult* fr = model.LatestFine();
  if (fr && fr->fine && (station == ti || station == si)) {
    const auto& pairs = fr->fine->plane_pairs;
    for (int k = 0; k < int(pairs.size()); ++k) {
      const PlanePair& pp = pairs[k];
      const int id = station == ti ? pp.target_plane : pp.source_plane;
      for (size_t q = 0; q < planes.size(); ++q) {
        if (planes[q].id != id) continue;
        PlaneStyle& s = styles[q];
        if (pp.rejected || model.IsRejected(pp.target_plane, pp.source_plane)) {
          s = {{120, 30, 30}, 0.2, true};
        } else if (pp.used) {
          s = {PaletteColour(k), 0.45, true};
        } else if (s.opacity < 0.2) {
          s = {{210, 210, 210}, 0.22, true};
        }
        if (k == model.selected_plane_pair) s.opacity = 0.8;
      }
    }
  }
  // Planes picked for pairing by hand: bright, whatever their pair state.
  const int picked = station == ti ? model.hand_target_plane : station == si ? model.hand_source_plane : -1;
  for (size_t q = 0; q < planes.size(); ++q)
    if (picked >= 0 && planes[q].id == picked) styles[q] = {{255, 255, 255}, 0.6, true};
  return styles;
}

CorrespondenceLines MakeCorrespondenceLines(const Model& model, const Project& project, int hover_match) {
  CorrespondenceLines out;
  const PairResult* cr = model.LatestCoarse();
  if (!cr || !cr->coarse) return out;
  const Mat4 wt = DisplayPose(model, project, model.Find(model.target()));
  const Mat4 ws = DisplayPose(model, project, model.Find(model.source()));
  const CoarseResult& c = *cr->coarse;
  std::vector<bool> is_inlier(c.target_points.size(), false);
  for (int k : c.inlier_indices)
    if (k >= 0 && k < int(is_inlier.size())) is_inlier[k] = true;
  const bool outliers = model.show_outlier_lines && !model.match_filter.inliers_only;
  for (size_t k = 0; k < c.target_points.size() && k < c.source_points.size(); ++k) {
    if (!is_inlier[k] && !outliers) continue;
    out.a.push_back(Apply(wt, c.target_points[k]));
    out.b.push_back(Apply(ws, c.source_points[k]));
    out.inlier.push_back(is_inlier[k]);
  }
  const int hl = hover_match >= 0 ? hover_match : model.highlighted_match;
  if (hl >= 0 && hl < int(c.image_matches.size())) {
    const int k = c.image_matches[hl].correspondence;
    if (k >= 0 && k < int(c.target_points.size()) && k < int(c.source_points.size())) {
      out.highlight = true;
      out.ha = Apply(wt, c.target_points[k]);
      out.hb = Apply(ws, c.source_points[k]);
    }
  }
  return out;
}

std::vector<PlacedLabel> PlaceLabels(const std::vector<LabelRequest>& labels, float view_w, float view_h) {
  std::vector<PlacedLabel> placed;
  const float gap = 6;
  for (int i = 0; i < int(labels.size()); ++i) {
    const LabelRequest& l = labels[i];
    const float cand[8][2] = {
        {l.x + gap, l.y - l.h / 2},           {l.x + gap, l.y - l.h - gap},       {l.x + gap, l.y + gap},
        {l.x - l.w - gap, l.y - l.h / 2},     {l.x - l.w - gap, l.y - l.h - gap}, {l.x - l.w - gap, l.y + gap},
        {l.x - l.w / 2, l.y - l.h - 2 * gap}, {l.x - l.w / 2, l.y + 2 * gap}};
    for (const auto& c : cand) {
      if (c[0] < 0 || c[1] < 0 || c[0] + l.w > view_w || c[1] + l.h > view_h) continue;
      bool free = true;
      for (const PlacedLabel& p : placed) {
        const LabelRequest& o = labels[p.index];
        if (c[0] < p.x + o.w && p.x < c[0] + l.w && c[1] < p.y + o.h && p.y < c[1] + l.h) {
          free = false;
          break;
        }
      }
      if (!free) continue;
      placed.push_back({i, c[0], c[1]});
      break;
    }
  }
  return placed;
}

ClickTracker::Kind ClickTracker::Release(double x, double y, double time) {
  if (!pending_) return Kind::kNone;
  pending_ = false;
  const double dx = x - px_, dy = y - py_;
  if (dx * dx + dy * dy > 16) return Kind::kNone;  // a drag, not a click
  const double ddx = x - lx_, ddy = y - ly_;
  const bool twice = last_time_ >= 0 && time - last_time_ < 0.4 && ddx * ddx + ddy * ddy <= 36;
  last_time_ = twice ? -1 : time;  // a third click starts again
  lx_ = x;
  ly_ = y;
  return twice ? Kind::kDoubleClick : Kind::kClick;
}

const char* VerdictName(Verdict v) {
  switch (v) {
    case Verdict::kPass: return "pass";
    case Verdict::kAmber: return "amber";
    case Verdict::kFail: return "fail";
    case Verdict::kInfo: return "";
  }
  return "";
}

Verdict AtLeast(double value, double limit) {
  if (value < limit) return Verdict::kFail;
  return value < limit * 4.0 / 3.0 ? Verdict::kAmber : Verdict::kPass;
}

Verdict AtMost(double value, double limit) {
  if (value > limit) return Verdict::kFail;
  return value > limit * 0.75 ? Verdict::kAmber : Verdict::kPass;
}

namespace {

Verdict Worse(Verdict a, Verdict b) {
  auto rank = [](Verdict v) {
    return v == Verdict::kFail ? 3 : v == Verdict::kAmber ? 2 : v == Verdict::kPass ? 1 : 0;
  };
  return rank(a) >= rank(b) ? a : b;
}

std::string Method(const PairResult& r) {
  std::string m = r.coarse_method == CoarseMethod::kNone ? "" : std::string("coarse from ") + ToString(r.coarse_method);
  if (r.FineOk()) m += (m.empty() ? "" : ", fine by ") + std::string(ToString(r.fine_decision->method));
  return m;
}

}  // namespace

std::string FailureAdvice(const PairResult& r) {
  const std::string& why = r.reason;
  if (r.coarse_method == CoarseMethod::kGiven && r.fine_decision && !r.FineOk())
    return "the fine step started from the stations' current poses; if they are not roughly aligned yet, run coarse "
           "(or Run both) first.";
  if (why.find("overlap") != std::string::npos)
    return "check that the two stations see a common part of the site (a link to another station may suit better).";
  if (why.find("match") != std::string::npos || why.find("inlier") != std::string::npos)
    return "the photos do not tie the stations: try coarse from planes or geometry.";
  if (why.find("plane") != std::string::npos || why.find("free") != std::string::npos)
    return "pair planes by hand in the Plane pairs tab (or grow a missing plane from a point, key G), then run fine.";
  return "try another coarse mode, adjust the options, or pair planes by hand in the Plane pairs tab, then run again.";
}

PairCard MakePairCard(const PairResult& r, const PipelineOptions& o, const LinkRow* row) {
  PairCard card;
  card.verdict = r.ok ? Verdict::kPass : Verdict::kFail;
  card.headline = r.ok ? "ok: " + Method(r) : "failed: " + r.reason;
  auto add = [&](const std::string& label, const std::string& value, const std::string& limit, Verdict v) {
    card.lines.push_back({label, value, limit, v});
    if (r.ok) card.verdict = Worse(card.verdict, v == Verdict::kFail ? Verdict::kAmber : v);
  };
  if (r.overlap >= 0)
    add("overlap", Fmt("%.0f %%", r.overlap * 100),
        Fmt(">= %.0f %% within %.0f mm", o.min_overlap * 100, o.overlap_distance_m * 1000),
        AtLeast(r.overlap, o.min_overlap));
  if (r.free_space_conflict >= 0)
    add("in the other's free space", Fmt("%.1f %%", r.free_space_conflict * 100),
        Fmt("<= %.0f %%", o.max_free_space_conflict * 100), AtMost(r.free_space_conflict, o.max_free_space_conflict));
  if (r.coarse && r.coarse_method == CoarseMethod::kPhotos)
    add("photo inliers", Fmt("%d of %d matches", r.coarse->inliers, r.coarse->matches),
        Fmt(">= %d", o.coarse.ransac.min_inliers), AtLeast(r.coarse->inliers, o.coarse.ransac.min_inliers));
  if (r.geometry_coarse && r.coarse_method == CoarseMethod::kGeometry)
    add("geometry inliers",
        Fmt("%d, agreement %.2f (runner-up %.2f)", r.geometry_coarse->inliers, r.geometry_coarse->agreement,
            r.geometry_coarse->runner_up_agreement),
        Fmt(">= %d", o.geometry_coarse.ransac.min_inliers),
        AtLeast(r.geometry_coarse->inliers, o.geometry_coarse.ransac.min_inliers));
  if (r.fine) {
    const FineResult& f = *r.fine;
    add("plane pairs used", Fmt("%d of %zu", f.used_plane_pairs, f.plane_pairs.size()), ">= 3",
        AtLeast(f.used_plane_pairs, 3));
    if (f.success)
      add("plane RMSE", Fmt("%.1f mm (before %.1f mm)", f.rmse_m * 1000, f.rmse_before_m * 1000), "", Verdict::kInfo);
    const auto& a = f.axis_strength;
    const int k = int(std::min_element(a.begin(), a.end()) - a.begin());
    add("weakest axis", Fmt("%c %.2f (x %.2f y %.2f z %.2f)", char('x' + k), a[k], a[0], a[1], a[2]),
        Fmt(">= %.2f", o.fine.min_axis_strength),
        f.coarse_fallback_axis || (r.fine_decision && r.fine_decision->method != FineMethod::kPlanes)
            ? Verdict::kAmber
            : AtLeast(a[k], o.fine.min_axis_strength));
  }
  if (r.icp)
    add("whole-cloud ICP",
        Fmt("conditioning %.3f, fitness %.2f, RMSE %.1f mm", r.icp->conditioning, r.icp->fitness, r.icp->rmse_m * 1000),
        Fmt(">= %.3f, >= %.2f, <= %.0f mm", o.icp.min_conditioning, o.icp.min_fitness, o.icp.max_rmse_m * 1000),
        Worse(Worse(AtLeast(r.icp->conditioning, o.icp.min_conditioning), AtLeast(r.icp->fitness, o.icp.min_fitness)),
              AtMost(r.icp->rmse_m, o.icp.max_rmse_m)));
  if (row && row->loop_rotation_deg >= 0)
    add("loop misclosure", Fmt("%.3f deg, %.1f mm", row->loop_rotation_deg, row->loop_translation_mm),
        Fmt("<= %.2f deg, %.0f mm", o.pose_graph.max_rotation_deg, o.pose_graph.max_translation_m * 1000),
        Worse(AtMost(row->loop_rotation_deg, o.pose_graph.max_rotation_deg),
              AtMost(row->loop_translation_mm, o.pose_graph.max_translation_m * 1000)));
  if (r.ok) {
    const Mat4& T = r.target_from_source;
    const Mat3 R = T.topLeftCorner<3, 3>();
    const Vec3 t = T.topRightCorner<3, 1>();
    const auto e = EulerZYXDeg(R);
    card.rotation = Fmt("%.3f deg (x %.3f, y %.3f, z %.3f)", RotationAngleDeg(R), e[0], e[1], e[2]);
    card.translation =
        Fmt("%.1f mm (x %.1f, y %.1f, z %.1f)", t.norm() * 1000, t.x() * 1000, t.y() * 1000, t.z() * 1000);
  }
  if (r.evaluation) {
    const PoseError& e = *r.evaluation;
    // The paper's Table 1 figures; amber from 0.05 deg / 1 cm, the accuracy the method reports.
    card.deviation.push_back(
        {"rotation error", Fmt("%.3f deg", e.rotation_error_deg), "<= 0.05 deg", AtMost(e.rotation_error_deg, 0.05)});
    card.deviation.push_back({"translation error", Fmt("%.1f mm", e.translation_error_m * 1000), "<= 10 mm",
                              AtMost(e.translation_error_m, 0.01)});
    card.deviation.push_back({"deviation x / y / z",
                              Fmt("%.3f / %.3f / %.3f deg", e.deviation_x_deg, e.deviation_y_deg, e.deviation_z_deg),
                              "", Verdict::kInfo});
  }
  if (r.coarse && !r.coarse->success && !r.coarse->reason.empty())
    card.details.push_back("photos: " + r.coarse->reason);
  if (r.plane_coarse && !r.plane_coarse->success && !r.plane_coarse->reason.empty())
    card.details.push_back("coarse from planes: " + r.plane_coarse->reason);
  if (r.geometry_coarse && !r.geometry_coarse->success && !r.geometry_coarse->reason.empty())
    card.details.push_back("coarse from geometry: " + r.geometry_coarse->reason);
  if (r.fine_decision && !r.fine_decision->success && !r.fine_decision->reason.empty())
    card.details.push_back("fine: " + r.fine_decision->reason);
  if (r.fine)
    for (const auto& n : r.fine->notes) card.details.push_back("fine: " + n);
  for (const auto& n : r.notes) card.details.push_back(n);
  if (r.geometry_coarse)
    for (const auto& n : r.geometry_coarse->notes) card.details.push_back("geometry: " + n);
  card.details.push_back(Fmt("%.1f s", r.seconds));
  return card;
}

std::vector<float> CloudToCloudDistances(const Cloud& a, const Mat4& world_from_a, const Cloud& b,
                                         const Mat4& world_from_b, double max_m) {
  std::vector<float> out(a.size(), std::numeric_limits<float>::infinity());
  if (a.empty() || b.empty() || !(max_m > 0)) return out;
  // b's points in a's frame (a's shift taken off, as a's positions are stored).
  const Mat4 a_from_b = InverseRigid(world_from_a) * world_from_b;
  const Mat3 R = a_from_b.topLeftCorner<3, 3>();
  const Vec3 t = a_from_b.topRightCorner<3, 1>();
  std::vector<Eigen::Vector3f> bt(b.size());
  for (size_t i = 0; i < b.size(); ++i)
    bt[i] = (R * (b.positions[i].cast<double>() + b.shift) + t - a.shift).cast<float>();
  const planes_detail::PointGrid grid(bt, max_m);
  const double max_d2 = max_m * max_m;
  for (size_t i = 0; i < a.size(); ++i) {
    const Vec3 p = a.positions[i].cast<double>();
    if (!p.allFinite()) continue;
    const int j = grid.Nearest(bt, p, max_d2);
    if (j >= 0) out[i] = float((bt[j].cast<double>() - p).norm());
  }
  return out;
}

std::array<unsigned char, 3> DistanceColour(float d, double max_m) {
  if (!std::isfinite(d) || d > max_m) return {110, 110, 110};
  const double f = std::clamp(double(d) / max_m, 0.0, 1.0);
  // blue (0) -> green (1/3) -> yellow (2/3) -> red (1)
  auto mix = [](const std::array<double, 3>& x, const std::array<double, 3>& y, double u) {
    return std::array<unsigned char, 3>{(unsigned char)std::lround(x[0] + (y[0] - x[0]) * u),
                                        (unsigned char)std::lround(x[1] + (y[1] - x[1]) * u),
                                        (unsigned char)std::lround(x[2] + (y[2] - x[2]) * u)};
  };
  const std::array<double, 3> blue{40, 90, 255}, green{40, 220, 60}, yellow{255, 230, 40}, red{255, 40, 30};
  if (f < 1.0 / 3) return mix(blue, green, f * 3);
  if (f < 2.0 / 3) return mix(green, yellow, f * 3 - 1);
  return mix(yellow, red, f * 3 - 2);
}

double MedianFinite(const std::vector<float>& d, size_t* finite) {
  std::vector<float> v;
  v.reserve(d.size());
  for (float x : d)
    if (std::isfinite(x)) v.push_back(x);
  if (finite) *finite = v.size();
  if (v.empty()) return -1;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

std::vector<std::vector<size_t>> ChangePointIndices(const PairResult& result, const Cloud& cloud,
                                                    const std::string& station_id) {
  std::vector<std::vector<size_t>> out;
  if (!result.free_space) return out;
  const auto& changes = result.free_space->changes;
  out.resize(changes.size());
  const bool is_source = station_id == result.source && station_id != result.target;
  const Mat4 to_target = is_source ? result.target_from_source : Mat4::Identity();
  const Mat3 R = to_target.topLeftCorner<3, 3>();
  const Vec3 t = to_target.topRightCorner<3, 1>();
  std::vector<int> mine;
  for (int k = 0; k < int(changes.size()); ++k)
    if (changes[k].station == station_id) mine.push_back(k);
  if (mine.empty()) return out;
  for (size_t i = 0; i < cloud.size(); ++i) {
    const Vec3 p = R * cloud.positions[i].cast<double>() + t;
    for (int k : mine) {
      const ChangeCluster& c = changes[k];
      if ((p.array() >= c.box_min.array()).all() && (p.array() <= c.box_max.array()).all()) out[k].push_back(i);
    }
  }
  return out;
}

ChangeLayer MakeChangeLayer(const Model& model, const Project& project, const PairResult& result,
                            const std::vector<std::vector<size_t>>& indices, int selected) {
  ChangeLayer layer;
  if (!result.free_space) return layer;
  const int ti = project.FindStation(result.target);
  const Mat4 world_from_target = DisplayPose(model, project, ti);
  const auto& changes = result.free_space->changes;
  for (int k = 0; k < int(changes.size()); ++k) {
    const ChangeCluster& c = changes[k];
    ChangeRow row;
    row.number = k + 1;
    row.station = c.station;
    row.station_index = project.FindStation(c.station);
    row.points = c.points;
    row.cloud_points = k < int(indices.size()) ? indices[k].size() : 0;
    row.centre = c.centroid;
    row.size = c.box_max - c.box_min;
    row.depth_m = c.depth_m;
    // The box's eight corners at the target's drawn pose, and its twelve edges.
    Vec3 corner[8];
    for (int q = 0; q < 8; ++q) {
      const Vec3 local((q & 1) ? c.box_max.x() : c.box_min.x(), (q & 2) ? c.box_max.y() : c.box_min.y(),
                       (q & 4) ? c.box_max.z() : c.box_min.z());
      corner[q] = Apply(world_from_target, local);
    }
    row.world_min = row.world_max = corner[0];
    for (const Vec3& p : corner) {
      row.world_min = row.world_min.cwiseMin(p);
      row.world_max = row.world_max.cwiseMax(p);
    }
    row.world_centre = Apply(world_from_target, 0.5 * (c.box_min + c.box_max));
    for (int q = 0; q < 8; ++q)
      for (int axis : {1, 2, 4})
        if (!(q & axis)) {
          layer.a.push_back(corner[q]);
          layer.b.push_back(corner[q | axis]);
          layer.selected.push_back(k == selected);
        }
    if (row.station_index >= 0 && k < int(indices.size())) {
      const Mat4 world_from_station = DisplayPose(model, project, row.station_index);
      const Cloud& cloud = project.stations[row.station_index].cloud;
      for (size_t i : indices[k])
        if (i < cloud.size()) layer.points.push_back(Apply(world_from_station, cloud.positions[i].cast<double>()));
    }
    layer.rows.push_back(row);
  }
  return layer;
}

std::vector<double> PairResiduals(const std::vector<std::pair<Vec3, Vec3>>& pairs, const Mat4& target_from_source) {
  std::vector<double> out;
  out.reserve(pairs.size());
  for (const auto& [t, s] : pairs) out.push_back((Apply(target_from_source, s) - t).norm());
  return out;
}

UiScale ChooseUiScale(float override_scale, float content_scale_x, float content_scale_y, int window_width,
                      int framebuffer_width) {
  UiScale u;
  const float ratio =
      window_width > 0 && framebuffer_width > 0 ? std::max(1.0f, float(framebuffer_width) / float(window_width)) : 1.0f;
  float content = std::max(content_scale_x, content_scale_y);
  if (!(content > 0) || !std::isfinite(content)) content = 1;
  content = std::max(content, ratio);  // a framebuffer finer than the window is at least that dense
  if (override_scale > 0) {
    u.source = "--ui-scale";
    content = std::clamp(override_scale, 0.5f, 8.0f) * ratio;
  } else {
    u.source = "content scale";
    content = std::clamp(content, 1.0f, 8.0f * ratio);
  }
  u.layout = content / ratio;
  u.font_px = std::round(15.0f * content);
  u.font_global = 1.0f / ratio;
  return u;
}

std::array<unsigned char, 3> StatusColour(const std::string& s) {
  if (s == "failed") return {255, 90, 77};
  if (s == "flagged") return {235, 110, 235};
  if (s == "dropped") return {110, 110, 110};
  if (s == "fine" || s == "ok") return {102, 255, 102};
  if (s == "coarse") return {255, 217, 77};
  if (s == "stale") return {255, 160, 40};
  if (s == "reference") return {128, 204, 255};
  return {204, 204, 204};
}

}  // namespace stationreg::ui
