#include "core/pipeline/options_table.h"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <limits>
#include <map>
#include <set>
#include <type_traits>

#include "core/common/error.h"

namespace stationreg {
namespace {

// Shortest text that reads back as the same double.
std::string DoubleText(double v) {
  char buf[64];
  for (int precision = 6; precision <= 17; ++precision) {
    std::snprintf(buf, sizeof(buf), "%.*g", precision, v);
    if (std::strtod(buf, nullptr) == v) break;
  }
  return buf;
}

template <class T>
std::string ToText(const T& v) {
  if constexpr (std::is_same_v<T, bool>) {
    return v ? "true" : "false";
  } else if constexpr (std::is_enum_v<T>) {
    return ToString(v);
  } else if constexpr (std::is_integral_v<T>) {
    return std::to_string(v);
  } else {
    return DoubleText(v);
  }
}

// Parses `text` into a T; returns what is wrong, or "" on success.
template <class T>
std::string FromText(const std::string& text, T* out) {
  if constexpr (std::is_same_v<T, bool>) {
    if (text == "true" || text == "1") *out = true;
    else if (text == "false" || text == "0") *out = false;
    else return "expected true or false, got '" + text + "'";
  } else if constexpr (std::is_enum_v<T>) {
    const std::optional<T> v = ParseEnum<T>(text);
    if (!v) return "expected " + EnumChoices<T>() + ", got '" + text + "'";
    *out = *v;
  } else if constexpr (std::is_integral_v<T>) {
    char* end = nullptr;
    errno = 0;
    const long long v = std::strtoll(text.c_str(), &end, 10);
    if (text.empty() || end == text.c_str() || *end != '\0' || errno != 0)
      return "expected a whole number, got '" + text + "'";
    if (v < static_cast<long long>(std::numeric_limits<T>::min()) ||
        (v > 0 && static_cast<unsigned long long>(v) > static_cast<unsigned long long>(std::numeric_limits<T>::max())))
      return "'" + text + "' is out of range";
    *out = static_cast<T>(v);
  } else {
    char* end = nullptr;
    errno = 0;
    const double v = std::strtod(text.c_str(), &end);
    if (text.empty() || end == text.c_str() || *end != '\0') return "expected a number, got '" + text + "'";
    if (!std::isfinite(v) || errno == ERANGE) return "'" + text + "' is not a finite number";
    *out = v;
  }
  return "";
}

template <class T>
OptionType TypeOf() {
  if constexpr (std::is_same_v<T, bool>) return OptionType::kBool;
  else if constexpr (std::is_enum_v<T>) return OptionType::kEnum;
  else if constexpr (std::is_integral_v<T>) return OptionType::kInt;
  else return OptionType::kDouble;
}

struct Row {
  OptionInfo info;
  std::function<std::string(const PipelineOptions&)> get;
  std::function<std::string(PipelineOptions&, const std::string&)> set;  // "" or what is wrong
};

class TableBuilder {
 public:
  // `group` maps the options to the struct holding the field; `member` is the field.
  template <class Group, class S, class T>
  void Add(const std::string& name, Group group, T S::*member, const std::string& doc) {
    Row r;
    r.info.name = name;
    r.info.type = TypeOf<T>();
    r.info.doc = doc;
    if constexpr (std::is_enum_v<T>) r.info.choices = EnumNames<T>();
    if constexpr (std::is_integral_v<T> && !std::is_same_v<T, bool>) {
      r.info.min = static_cast<double>(std::numeric_limits<T>::min());
      r.info.max = static_cast<double>(std::numeric_limits<T>::max());
    }
    r.get = [group, member](const PipelineOptions& o) {
      return ToText(group(const_cast<PipelineOptions&>(o)).*member);
    };
    r.set = [group, member](PipelineOptions& o, const std::string& text) {
      T v{};
      const std::string err = FromText(text, &v);
      if (err.empty()) group(o).*member = v;
      return err;
    };
    r.info.default_value = r.get(PipelineOptions{});
    rows.push_back(std::move(r));
  }
  std::vector<Row> rows;
};

void AddFine(TableBuilder& t, const std::string& p, std::function<FineOptions&(PipelineOptions&)> g) {
  t.Add(p + "max_normal_angle_deg", g, &FineOptions::max_normal_angle_deg,
        "plane pairs: normals within this angle (degrees) under the initial transform");
  t.Add(p + "max_offset_m", g, &FineOptions::max_offset_m, "plane pairs: offsets within this (metres)");
  t.Add(p + "min_overlap", g, &FineOptions::min_overlap, "plane pairs: outlines overlapping by at least this fraction");
  t.Add(p + "min_axis_strength", g, &FineOptions::min_axis_strength,
        "below this strength (0..1) an axis counts as unconstrained by the planes");
  t.Add(p + "icp_polish", g, &FineOptions::icp_polish,
        "polish with a point-to-plane ICP over the planes' inliers (kept only when it lowers the residual)");
  t.Add(p + "icp_iterations", g, &FineOptions::icp_iterations, "iterations of that polish");
  t.Add(p + "icp_max_distance_m", g, &FineOptions::icp_max_distance_m,
        "correspondence distance of that polish (metres)");
  t.Add(p + "allow_coarse_fallback_axis", g, &FineOptions::allow_coarse_fallback_axis,
        "with a degenerate plane set, keep the unconstrained direction from the coarse estimate (and say so)");
}

void AddRansac(TableBuilder& t, const std::string& p, std::function<RansacKabschOptions&(PipelineOptions&)> g) {
  t.Add(p + "inlier_threshold_m", g, &RansacKabschOptions::inlier_threshold_m, "inlier distance (metres)");
  t.Add(p + "confidence", g, &RansacKabschOptions::confidence,
        "stop when an all-inlier sample was drawn with this probability");
  t.Add(p + "max_iterations", g, &RansacKabschOptions::max_iterations, "most hypotheses drawn");
  t.Add(p + "min_inliers", g, &RansacKabschOptions::min_inliers,
        "fewer inliers than this is no evidence of a common view");
  t.Add(p + "edge_length_ratio", g, &RansacKabschOptions::edge_length_ratio,
        "a sample's pairwise distances must agree within this fraction");
  t.Add(p + "seed", g, &RansacKabschOptions::seed, "random seed");
  t.Add(p + "alternatives", g, &RansacKabschOptions::alternatives,
        "clearly different alternatives kept beside the best fit");
  t.Add(p + "alternative_rotation_deg", g, &RansacKabschOptions::alternative_rotation_deg,
        "an alternative differs by more than this rotation (degrees) ...");
  t.Add(p + "alternative_translation_m", g, &RansacKabschOptions::alternative_translation_m,
        "... or this translation (metres)");
}

std::vector<Row> BuildTable() {
  TableBuilder t;
  auto top = [](PipelineOptions& o) -> PipelineOptions& { return o; };
  t.Add("stage", top, &PipelineOptions::stage,
        "coarse: the coarse step only; fine: the fine step from the stations' world_from_station; all: both");
  t.Add("threads", top, &PipelineOptions::threads, "worker threads, 0 = all cores (never changes the result)");
  t.Add("overlap_distance_m", top, &PipelineOptions::overlap_distance_m,
        "no-overlap check: a source point within this of the target (metres) overlaps");
  t.Add("min_overlap", top, &PipelineOptions::min_overlap,
        "no-overlap check: a pair fails when a smaller fraction of the source overlaps the target");
  t.Add("max_free_space_conflict", top, &PipelineOptions::max_free_space_conflict,
        "free-space check: most fraction of the tested points allowed, spread over the scene, in the other "
        "scanner's free space beyond what the range noise predicts");
  auto fs = [](PipelineOptions& o) -> FreeSpaceOptions& { return o.free_space; };
  t.Add("free_space.k_sigma", fs, &FreeSpaceOptions::k_sigma,
        "free-space check: tolerance in standard deviations of both scanners' combined range noise");
  t.Add("free_space.max_incidence_deg", fs, &FreeSpaceOptions::max_incidence_deg,
        "free-space check: returns farther than this from the surface normal are grazing, untested (degrees)");
  t.Add("free_space.max_points", fs, &FreeSpaceOptions::max_points, "free-space check: test points per direction");
  t.Add("free_space.min_cluster_points", fs, &FreeSpaceOptions::min_cluster_points,
        "free-space check: fewest test points of a change of the site (smaller clusters are noise)");
  t.Add("free_space.max_cluster_share", fs, &FreeSpaceOptions::max_cluster_share,
        "free-space check: a change is at most this share of the tested scene's extent");
  t.Add("free_space.change_depth_factor", fs, &FreeSpaceOptions::change_depth_factor,
        "free-space check: a change stands in front of the surface behind it by this many tolerances");
  auto rn = [](PipelineOptions& o) -> RangeNoise& { return o.default_range_noise; };
  t.Add("default_range_noise.sigma_m", rn, &RangeNoise::sigma_m,
        "a station's range noise at zero range when the project gives none and its planes are too few (metres)");
  t.Add("default_range_noise.per_m", rn, &RangeNoise::per_m, "... and its growth per metre of range");
  t.Add("default_range_noise.per_m2", rn, &RangeNoise::per_m2,
        "... and its growth with the square of the range (a triangulating depth camera)");
  t.Add("default_range_noise.footprint_rad", rn, &RangeNoise::footprint_rad,
        "... and the beam footprint's spread on inclined surfaces (radians; 0: unknown)");

  auto tex = [](PipelineOptions& o) -> TextureOptions& { return o.texture; };
  t.Add("texture.occlusion_abs_m", tex, &TextureOptions::occlusion_abs_m,
        "a point is visible in a photo within this depth of the z-buffer (metres) ...");
  t.Add("texture.occlusion_rel", tex, &TextureOptions::occlusion_rel, "... plus this fraction of its depth");
  t.Add("texture.splat_radius_px", tex, &TextureOptions::splat_radius_px, "z-buffer splat radius (pixels)");
  t.Add("texture.lookup_radius_px", tex, &TextureOptions::lookup_radius_px,
        "pixel to point lookups take the nearest visible point within this radius (pixels)");

  t.Add("coarse.mode", top, &PipelineOptions::coarse_mode,
        "coarse step from photos, planes or the clouds' geometry; auto: photos, then planes, then the geometry");
  auto co = [](PipelineOptions& o) -> CoarseOptions& { return o.coarse; };
  t.Add("coarse.min_matches", co, &CoarseOptions::min_matches, "fewest photo matches for a coarse estimate");
  t.Add("coarse.discontinuity_abs_m", co, &CoarseOptions::discontinuity_abs_m,
        "a lifted match is dropped on a depth step over this (metres) ...");
  t.Add("coarse.discontinuity_rel", co, &CoarseOptions::discontinuity_rel, "... plus this fraction of the depth");
  t.Add("coarse.discontinuity_window_px", co, &CoarseOptions::discontinuity_window_px,
        "half size of the neighbourhood of that test (pixels)");
  t.Add("coarse.lookup_radius_px", co, &CoarseOptions::lookup_radius_px,
        "a feature takes the nearest visible point within at least this radius (pixels)");
  t.Add("coarse.lookup_radius_max_px", co, &CoarseOptions::lookup_radius_max_px,
        "and at most this radius (pixels); farther features are dropped");
  t.Add("coarse.lift_by_surface", co, &CoarseOptions::lift_by_surface,
        "lift the exact feature pixel by a local surface fit (false: the nearest point)");
  t.Add("coarse.accept_rotation_deg", co, &CoarseOptions::accept_rotation_deg,
        "accepted when the predicted rotation error stays within this (degrees) ...");
  t.Add("coarse.accept_translation_m", co, &CoarseOptions::accept_translation_m,
        "... and the predicted translation error within this (metres) ...");
  t.Add("coarse.accept_sigmas", co, &CoarseOptions::accept_sigmas, "... at this many standard deviations");
  auto surf = [](PipelineOptions& o) -> SurfOptions& { return o.coarse.surf; };
  t.Add("coarse.surf.hessian_threshold", surf, &SurfOptions::hessian_threshold,
        "SURF detector threshold on the Hessian's determinant");
  t.Add("coarse.surf.octaves", surf, &SurfOptions::octaves, "SURF octaves");
  t.Add("coarse.surf.intervals", surf, &SurfOptions::intervals, "SURF filter sizes per octave");
  t.Add("coarse.surf.upright", surf, &SurfOptions::upright, "U-SURF: no orientation");
  t.Add("coarse.surf.extended", surf, &SurfOptions::extended, "128-element descriptors");
  t.Add("coarse.surf.max_keypoints", surf, &SurfOptions::max_keypoints,
        "keep the strongest keypoints per photo, 0 = no limit");
  t.Add("coarse.surf.descriptor_sigma", surf, &SurfOptions::descriptor_sigma,
        "Gaussian weighting the descriptor's Haar responses (units of the keypoint scale)");
  auto match = [](PipelineOptions& o) -> MatchOptions& { return o.coarse.match; };
  t.Add("coarse.match.ratio", match, &MatchOptions::ratio, "ratio test: nearest below this times the second");
  t.Add("coarse.match.mutual", match, &MatchOptions::mutual, "keep only mutual nearest neighbours");
  t.Add("coarse.match.check_laplacian", match, &MatchOptions::check_laplacian,
        "compare only keypoints with the same sign of the Laplacian");
  AddRansac(t, "coarse.ransac.", [](PipelineOptions& o) -> RansacKabschOptions& { return o.coarse.ransac; });

  auto pl = [](PipelineOptions& o) -> PlaneOptions& { return o.planes; };
  t.Add("planes.voxel_m", pl, &PlaneOptions::voxel_m, "working resolution of plane extraction (metres)");
  t.Add("planes.distance_threshold_m", pl, &PlaneOptions::distance_threshold_m, "RANSAC inlier distance (metres)");
  t.Add("planes.normal_angle_deg", pl, &PlaneOptions::normal_angle_deg,
        "inliers' normals agree with the plane's within this (degrees)");
  t.Add("planes.normal_radius_m", pl, &PlaneOptions::normal_radius_m, "neighbourhood for normals (metres)");
  t.Add("planes.min_area_m2", pl, &PlaneOptions::min_area_m2, "smaller patches are dropped (square metres)");
  t.Add("planes.min_points", pl, &PlaneOptions::min_points, "fewest points of a plane at the working resolution");
  t.Add("planes.connectivity_m", pl, &PlaneOptions::connectivity_m,
        "patches farther apart than this are separate planes (metres)");
  t.Add("planes.max_planes", pl, &PlaneOptions::max_planes, "most planes per station");
  t.Add("planes.max_iterations", pl, &PlaneOptions::max_iterations, "RANSAC iterations per plane");
  t.Add("planes.seed", pl, &PlaneOptions::seed, "random seed");

  AddFine(t, "fine.", [](PipelineOptions& o) -> FineOptions& { return o.fine; });
  t.Add("fine.icp.enabled", top, &PipelineOptions::fine_icp,
        "when the planes leave a direction free, try a point-to-plane ICP on the whole clouds");
  t.Add("fine.icp.refine", top, &PipelineOptions::icp_refine,
        "when the planes fix every direction, refine their solve by the whole-cloud ICP");
  t.Add("fine.icp.refine_voxel_m", top, &PipelineOptions::icp_refine_voxel_m, "the refinement's voxel grid (metres)");
  t.Add("fine.icp.refine_normal_radius_m", top, &PipelineOptions::icp_refine_normal_radius_m,
        "the refinement's target normals' neighbourhood (metres)");
  t.Add("fine.icp.refine_source_points", top, &PipelineOptions::icp_refine_source_points,
        "source points the refinement uses (evenly spread)");
  t.Add("fine.icp.refine_max_points", top, &PipelineOptions::icp_refine_max_points,
        "each cloud thinned by a stride to at most this many points before the refinement's voxel grid");
  auto icp = [](PipelineOptions& o) -> IcpOptions& { return o.icp; };
  t.Add("fine.icp.voxel_m", icp, &IcpOptions::voxel_m, "both clouds averaged on this voxel grid (metres)");
  t.Add("fine.icp.normal_radius_m", icp, &IcpOptions::normal_radius_m, "target normals' neighbourhood (metres)");
  t.Add("fine.icp.max_source_points", icp, &IcpOptions::max_source_points, "source points used (evenly spread)");
  t.Add("fine.icp.max_distance_start_m", icp, &IcpOptions::max_distance_start_m,
        "correspondence distance at the first iteration (metres)");
  t.Add("fine.icp.max_distance_end_m", icp, &IcpOptions::max_distance_end_m, "it shrinks down to this (metres)");
  t.Add("fine.icp.distance_shrink", icp, &IcpOptions::distance_shrink, "factor of that shrinking per iteration");
  t.Add("fine.icp.trim_fraction", icp, &IcpOptions::trim_fraction, "closest fraction of the correspondences kept");
  t.Add("fine.icp.max_iterations", icp, &IcpOptions::max_iterations,
        "iterations of the approach; an ICP whose steps still shrink continues, up to five times as many");
  t.Add("fine.icp.convergence_rotation_deg", icp, &IcpOptions::convergence_rotation_deg,
        "converged when a step rotates less than this (degrees) ...");
  t.Add("fine.icp.convergence_translation_m", icp, &IcpOptions::convergence_translation_m,
        "... and moves less than this (metres)");
  t.Add("fine.icp.min_conditioning", icp, &IcpOptions::min_conditioning,
        "accepted when every direction's eigenvalue is at least this fraction of the largest ...");
  t.Add("fine.icp.min_fitness", icp, &IcpOptions::min_fitness,
        "... at least this fraction of the source lies within the final distance ...");
  t.Add("fine.icp.max_rmse_m", icp, &IcpOptions::max_rmse_m,
        "... and their point-to-plane RMSE is within this (metres)");

  auto pc = [](PipelineOptions& o) -> PlaneCoarseOptions& { return o.plane_coarse; };
  t.Add("plane_coarse.triple_angle_tolerance_deg", pc, &PlaneCoarseOptions::triple_angle_tolerance_deg,
        "plane triples match within this angle (degrees)");
  t.Add("plane_coarse.verify_distance_m", pc, &PlaneCoarseOptions::verify_distance_m,
        "a hypothesis' agreement counts source points within this of the target (metres)");
  t.Add("plane_coarse.max_hypotheses", pc, &PlaneCoarseOptions::max_hypotheses, "most hypotheses verified");
  t.Add("plane_coarse.seed", pc, &PlaneCoarseOptions::seed, "order of the verification sample");
  t.Add("plane_coarse.top_planes", pc, &PlaneCoarseOptions::top_planes,
        "the largest planes of each station form the triples");
  t.Add("plane_coarse.min_triple_det", pc, &PlaneCoarseOptions::min_triple_det,
        "|det| of a triple's normals, how far from parallel (1 = orthogonal)");
  t.Add("plane_coarse.min_agreement", pc, &PlaneCoarseOptions::min_agreement,
        "below this agreement the best hypothesis is refused");
  t.Add("plane_coarse.ambiguity_ratio", pc, &PlaneCoarseOptions::ambiguity_ratio,
        "a clearly different alignment reaching this fraction of the best's agreement makes it ambiguous");
  t.Add("plane_coarse.use_gravity", pc, &PlaneCoarseOptions::use_gravity,
        "with a large floor in both stations, keep the z axis within twice the triple tolerance");
  AddFine(t, "plane_coarse.refine.", [](PipelineOptions& o) -> FineOptions& { return o.plane_coarse.refine; });

  auto gc = [](PipelineOptions& o) -> GeometryCoarseOptions& { return o.geometry_coarse; };
  t.Add("geometry_coarse.voxel_m", gc, &GeometryCoarseOptions::voxel_m,
        "both clouds averaged on this voxel grid (metres), grown while either keeps more than max_points");
  t.Add("geometry_coarse.max_points", gc, &GeometryCoarseOptions::max_points, "most points per cloud");
  t.Add("geometry_coarse.normal_radius_voxels", gc, &GeometryCoarseOptions::normal_radius_voxels,
        "normals' neighbourhood (voxels)");
  t.Add("geometry_coarse.normal_max_neighbours", gc, &GeometryCoarseOptions::normal_max_neighbours,
        "normals: most neighbours");
  t.Add("geometry_coarse.feature_radius_voxels", gc, &GeometryCoarseOptions::feature_radius_voxels,
        "FPFH neighbourhood (voxels)");
  t.Add("geometry_coarse.feature_max_neighbours", gc, &GeometryCoarseOptions::feature_max_neighbours,
        "FPFH: most neighbours");
  t.Add("geometry_coarse.mutual", gc, &GeometryCoarseOptions::mutual, "keep only mutual nearest descriptors");
  t.Add("geometry_coarse.ratio", gc, &GeometryCoarseOptions::ratio,
        "below 1: nearest descriptor closer than this times the second");
  t.Add("geometry_coarse.inlier_threshold_voxels", gc, &GeometryCoarseOptions::inlier_threshold_voxels,
        "RANSAC inlier distance (voxels)");
  AddRansac(t, "geometry_coarse.ransac.",
            [](PipelineOptions& o) -> RansacKabschOptions& { return o.geometry_coarse.ransac; });
  t.Add("geometry_coarse.refine", gc, &GeometryCoarseOptions::refine,
        "refine each hypothesis by a point-to-plane ICP before scoring it");
  t.Add("geometry_coarse.refine_voxel_voxels", gc, &GeometryCoarseOptions::refine_voxel_voxels,
        "that ICP's voxel (voxels)");
  t.Add("geometry_coarse.refine_max_points", gc, &GeometryCoarseOptions::refine_max_points,
        "that ICP's most source points");
  t.Add("geometry_coarse.refine_start_voxels", gc, &GeometryCoarseOptions::refine_start_voxels,
        "that ICP's first correspondence distance (voxels)");
  t.Add("geometry_coarse.refine_end_voxels", gc, &GeometryCoarseOptions::refine_end_voxels,
        "that ICP's last correspondence distance (voxels)");
  t.Add("geometry_coarse.refine_iterations", gc, &GeometryCoarseOptions::refine_iterations, "that ICP's iterations");
  t.Add("geometry_coarse.verify_distance_voxels", gc, &GeometryCoarseOptions::verify_distance_voxels,
        "agreement counts source points within this of the target (voxels)");
  t.Add("geometry_coarse.min_agreement", gc, &GeometryCoarseOptions::min_agreement,
        "below this agreement the best hypothesis is refused");
  t.Add("geometry_coarse.ambiguity_ratio", gc, &GeometryCoarseOptions::ambiguity_ratio,
        "a clearly different alternative reaching this fraction of the best's agreement makes it ambiguous");

  auto pg = [](PipelineOptions& o) -> PoseGraphOptions& { return o.pose_graph; };
  t.Add("pose_graph.loop_sigmas", pg, &PoseGraphOptions::loop_sigmas,
        "a pair disagreeing with the rest of the graph by more than this many of its own standard deviations "
        "is flagged");
  t.Add("pose_graph.max_rotation_deg", pg, &PoseGraphOptions::max_rotation_deg,
        "whatever its uncertainty, a pair disagreeing by more than this rotation (degrees) is flagged ...");
  t.Add("pose_graph.max_translation_m", pg, &PoseGraphOptions::max_translation_m,
        "... or by more than this translation (metres)");
  t.Add("pose_graph.max_iterations", pg, &PoseGraphOptions::max_iterations, "adjustment iterations");
  t.Add("pose_graph.robust_sigmas", pg, &PoseGraphOptions::robust_sigmas,
        "a pair's residual is under a Huber loss: quadratic up to this many of its own standard deviations");

  auto ap = [](PipelineOptions& o) -> AutoPairOptions& { return o.auto_pairs; };
  t.Add("auto_pairs.photo_candidates", ap, &AutoPairOptions::photo_candidates,
        "automatic pairs: candidates per station from photo similarity");
  t.Add("auto_pairs.pose_candidates", ap, &AutoPairOptions::pose_candidates,
        "automatic pairs: candidates per station from the starting poses");
  t.Add("auto_pairs.plane_candidates", ap, &AutoPairOptions::plane_candidates,
        "automatic pairs: candidates per station from the plane layout");
  t.Add("auto_pairs.composed_candidates", ap, &AutoPairOptions::composed_candidates,
        "automatic pairs: second round, candidates per station from the poses the first round's links composed (0: "
        "none)");
  t.Add("auto_pairs.group_candidates", ap, &AutoPairOptions::group_candidates,
        "automatic pairs: third round, candidates per group of linked stations and cue (photos, planes) to stations "
        "outside the group (0: none)");
  t.Add("auto_pairs.vocabulary_words", ap, &AutoPairOptions::vocabulary_words,
        "automatic pairs: visual words of the photo vocabulary");
  t.Add("auto_pairs.vocabulary_sample", ap, &AutoPairOptions::vocabulary_sample,
        "automatic pairs: descriptors the vocabulary is built from");
  t.Add("auto_pairs.vocabulary_iterations", ap, &AutoPairOptions::vocabulary_iterations,
        "automatic pairs: k-means iterations of the vocabulary");
  return std::move(t.rows);
}

const std::vector<Row>& Rows() {
  static const std::vector<Row> rows = BuildTable();
  return rows;
}

const Row* FindRow(const std::string& name) {
  static const std::map<std::string, const Row*> index = [] {
    std::map<std::string, const Row*> m;
    for (const Row& r : Rows()) m[r.info.name] = &r;
    return m;
  }();
  auto it = index.find(name);
  return it == index.end() ? nullptr : it->second;
}

size_t EditDistance(const std::string& a, const std::string& b) {
  std::vector<size_t> d(b.size() + 1);
  for (size_t j = 0; j <= b.size(); ++j) d[j] = j;
  for (size_t i = 1; i <= a.size(); ++i) {
    size_t diag = d[0];
    d[0] = i;
    for (size_t j = 1; j <= b.size(); ++j) {
      const size_t up = d[j];
      d[j] = std::min({d[j] + 1, d[j - 1] + 1, diag + (a[i - 1] == b[j - 1] ? 0 : 1)});
      diag = up;
    }
  }
  return d[b.size()];
}

[[noreturn]] void UnknownOption(const std::string& name) {
  std::vector<std::pair<size_t, std::string>> near;
  for (const Row& r : Rows()) near.emplace_back(EditDistance(name, r.info.name), r.info.name);
  std::stable_sort(near.begin(), near.end());
  std::string msg = "unknown option '" + name + "'";
  if (!near.empty() && near[0].first <= std::max<size_t>(3, name.size() / 3)) {
    msg += " (did you mean";
    for (size_t i = 0; i < near.size() && i < 3 && near[i].first <= near[0].first + 2; ++i)
      msg += std::string(i ? "," : "") + " " + near[i].second;
    msg += "?)";
  }
  throw InputError(msg + "; `stationreg options` lists them all");
}

}  // namespace

const std::vector<OptionInfo>& PipelineOptionTable() {
  static const std::vector<OptionInfo> infos = [] {
    std::vector<OptionInfo> v;
    for (const Row& r : Rows()) v.push_back(r.info);
    return v;
  }();
  return infos;
}

const OptionInfo* FindOption(const std::string& name) {
  const Row* r = FindRow(name);
  return r ? &r->info : nullptr;
}

std::string GetOption(const PipelineOptions& options, const std::string& name) {
  const Row* r = FindRow(name);
  if (!r) UnknownOption(name);
  return r->get(options);
}

void SetOption(PipelineOptions* options, const std::string& name, const std::string& value) {
  ApplyOptions(options, {{name, value, "option"}});
}

OptionAssignment ParseOptionAssignment(const std::string& text, const std::string& origin) {
  const size_t eq = text.find('=');
  if (eq == std::string::npos || eq == 0)
    throw InputError(origin + ": '" + text + "': expected NAME=VALUE (e.g. fine.icp.max_iterations=60)");
  return {text.substr(0, eq), text.substr(eq + 1), origin};
}

void ApplyOptions(PipelineOptions* options, const std::vector<OptionAssignment>& assignments) {
  PipelineOptions changed = *options;
  for (const OptionAssignment& a : assignments) {
    const Row* r = FindRow(a.name);
    try {
      if (!r) UnknownOption(a.name);
    } catch (const InputError& e) {
      throw InputError(a.origin + ": " + e.what());
    }
    const std::string err = r->set(changed, a.value);
    if (!err.empty()) throw InputError(a.origin + ": " + a.name + ": " + err);
  }
  try {
    changed.Check();
  } catch (const InputError& e) {
    // Blame the assignments whose field the message names (the last one of each name), else all of them.
    const std::string what = e.what();
    std::vector<const OptionAssignment*> named, last;
    std::set<std::string> seen;
    for (auto it = assignments.rbegin(); it != assignments.rend(); ++it) {
      if (!seen.insert(it->name).second) continue;
      last.push_back(&*it);
      const std::string field = it->name.substr(it->name.rfind('.') + 1);
      if (what.find(field) != std::string::npos) named.push_back(&*it);
    }
    std::string who;
    for (const OptionAssignment* a : named.empty() ? last : named)
      who += (who.empty() ? "" : ", ") + a->origin + ": " + a->name + "=" + a->value;
    throw InputError(who + ": " + what);
  }
  *options = changed;
}

void SetOptions(PipelineOptions* options, const OptionValues& values, const std::string& where) {
  std::vector<OptionAssignment> a;
  for (const auto& [name, value] : values) a.push_back({name, value, where});
  ApplyOptions(options, a);
}

OptionValues AllOptions(const PipelineOptions& options) {
  OptionValues v;
  for (const Row& r : Rows()) v[r.info.name] = r.get(options);
  return v;
}

OptionValues ChangedOptions(const PipelineOptions& options) {
  OptionValues v;
  for (const Row& r : Rows()) {
    const std::string text = r.get(options);
    if (text != r.info.default_value) v[r.info.name] = text;
  }
  return v;
}

}  // namespace stationreg
