#pragma once
// Jobs over a project: prepare stations (load, colour, features, planes), register pairs (coarse then
// fine), compose world_from_station, results as JSON. The batch commands and the window both call
// this, so they give the same answer on the same input.
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/common/enum_names.h"
#include "core/common/progress.h"
#include "core/geometry/transform.h"
#include "core/pipeline/auto_pairs.h"
#include "core/pipeline/pose_graph.h"
#include "core/registration/coarse.h"
#include "core/registration/fine.h"
#include "core/registration/free_space.h"
#include "core/registration/geometry_coarse.h"
#include "core/registration/icp.h"
#include "core/registration/planes.h"
#include "core/station/station.h"
#include "core/station/texture.h"

namespace stationreg {

enum class Stage { kCoarse, kFine, kAll };
STATIONREG_ENUM_NAMES(Stage, {Stage::kCoarse, "coarse"}, {Stage::kFine, "fine"}, {Stage::kAll, "all"});
// kAuto: photos when both stations have them, else (or when they fail) planes, else (or when those
// fail too) the clouds' geometry. kGeometry: the clouds' geometry only (GeometryCoarseRegister).
enum class CoarseMode { kAuto, kPhotos, kPlanes, kGeometry };
STATIONREG_ENUM_NAMES(CoarseMode, {CoarseMode::kAuto, "auto"}, {CoarseMode::kPhotos, "photos"},
                      {CoarseMode::kPlanes, "planes"}, {CoarseMode::kGeometry, "geometry"});
// Where a pair's coarse estimate came from (result JSON `coarse_method`): kGiven for stage fine (the
// stations' world_from_station); kNone when no coarse step gave one.
// kManual: from point pairs picked by hand (ManualCoarse). kComposed: from the poses other pairs composed
// (the second round of automatic pairs, auto_pairs.h).
enum class CoarseMethod { kNone, kPhotos, kPlanes, kGeometry, kGiven, kManual, kComposed };
STATIONREG_ENUM_NAMES(CoarseMethod, {CoarseMethod::kNone, "none"}, {CoarseMethod::kPhotos, "photos"},
                      {CoarseMethod::kPlanes, "planes"}, {CoarseMethod::kGeometry, "geometry"},
                      {CoarseMethod::kGiven, "given"}, {CoarseMethod::kManual, "manual"},
                      {CoarseMethod::kComposed, "composed"});
// A pair's `status` in the result JSON.
enum class PairStatus { kOk, kFailed };
STATIONREG_ENUM_NAMES(PairStatus, {PairStatus::kOk, "ok"}, {PairStatus::kFailed, "failed"});
// A station's `status` in the result JSON: the reference, registered through a chain of ok pairs, or
// unregistered (with a reason).
enum class StationStatus { kReference, kRegistered, kUnregistered };
STATIONREG_ENUM_NAMES(StationStatus, {StationStatus::kReference, "reference"},
                      {StationStatus::kRegistered, "registered"}, {StationStatus::kUnregistered, "unregistered"});

struct PipelineOptions {
  Stage stage = Stage::kAll;
  CoarseMode coarse_mode = CoarseMode::kAuto;
  TextureOptions texture;
  CoarseOptions coarse;
  PlaneOptions planes;
  FineOptions fine;
  PlaneCoarseOptions plane_coarse;
  GeometryCoarseOptions geometry_coarse;
  // When the planes do not fix every direction (fine step failed, or a free direction was kept from
  // the coarse estimate), a point-to-plane ICP on the whole clouds is tried from the best estimate;
  // it is taken only when its normal matrix shows every direction constrained and its residual and
  // overlap are good (IcpOptions), else the pair keeps the planes' outcome.
  bool fine_icp = true;
  // Its overlap floor (min_fitness) is the pair's min_overlap (5 %), not the ICP's own default: how much the
  // stations share is the pair's overlap and free-space tests' to judge, and stations along a street share
  // 5 to 10 % of their points; the ICP judges whether the geometry fixes the pose (conditioning, residual,
  // convergence).
  IcpOptions icp = [] {
    IcpOptions o;
    o.min_fitness = 0.05;
    return o;
  }();
  // When the planes fix every direction, the whole-cloud ICP refines their solve: a plane pair's offset is
  // only as good as its association, and a denser scan finds more patches a few centimetres in front of a
  // plane whose partner the other station lacks; the point-to-plane ICP needs no association. Its working
  // resolution follows the data, not the point count: each cloud thinned by a stride (scan order: an even
  // angular subsample) to at most icp_refine_max_points, averaged on icp_refine_voxel_m voxels, normals over
  // icp_refine_normal_radius_m, icp_refine_source_points source points (its precision grows with their
  // square root). Kept when the ICP's own tests pass and it fits the whole clouds at least as well as the
  // planes' solve (within two standard errors of the share).
  bool icp_refine = true;
  double icp_refine_voxel_m = 0.03;
  double icp_refine_normal_radius_m = 0.08;
  int icp_refine_source_points = 100000;
  int icp_refine_max_points = 2000000;
  // Loop check and global adjustment over the pairs (stage coarse uses at least 5 deg / 0.25 m, the
  // accuracy a coarse step can promise).
  PoseGraphOptions pose_graph;
  // Candidate pairs when the project's pairs are automatic (auto_pairs.h).
  AutoPairOptions auto_pairs;
  // No-overlap check after registration: the fraction of the source's sample points within
  // overlap_distance_m of a target point must reach min_overlap, else the pair fails.
  double overlap_distance_m = 0.05;
  double min_overlap = 0.05;
  // Free-space check after registration (registration/free_space.h): each station's points against the
  // other's view, with a tolerance from both scanners' range noise; violations that gather into compact
  // objects standing clearly in front are the site's changes, the rest is spread. At most this fraction of
  // the tested points may be spread violations beyond what the noise model predicts.
  double max_free_space_conflict = 0.05;
  FreeSpaceOptions free_space;
  // A station's range noise when the project gives none and its planes are too few to estimate it: the
  // upper end of phase-based scanners' and RGB-D sensors' specifications near range (5 mm + 0.5 mm/m).
  RangeNoise default_range_noise{0.005, 0.0005, "default"};
  int threads = 0;  // 0 = all cores
  void Check() const;
};

// What the pipeline computed for one station; cached across pairs.
struct StationData {
  bool prepared = false;       // loaded (and coloured when it has photos)
  bool has_features = false;   // features computed (stations with photos)
  bool has_planes = false;     // planes extracted
  double prepare_seconds = 0;  // time spent preparing it
  TextureMaps maps;
  StationFeatures features;
  std::vector<Plane> planes;
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();  // scanner position in the station frame
  // The station's range noise (its specification, or estimated from its planes) once a pair needed it.
  std::optional<RangeNoise> range_noise;
  // The preparation cache's key of the loaded and coloured station (station_cache.h); empty when the
  // session has no cache or the station did not come from its files as they are.
  std::string cache_key;
};

// The fine stage's decision, recorded as the pipeline's own. The steps keep their own results untouched
// (PairResult::fine is what the planes gave, PairResult::icp what the whole-cloud ICP gave); this says which
// of them the pair's pose comes from and why.
struct FineDecision {
  bool success = false;
  std::string reason;  // when !success: what the fine stage could not fix, and why
  // kPlanes, kPlanesIcp (the whole-cloud ICP fixed what the planes left free) or kIcp (the planes gave no
  // solve; the ICP alone did); "planes", "planes+icp", "icp" in the result JSON.
  FineMethod method = FineMethod::kPlanes;
  Mat4 target_from_source = Mat4::Identity();
  // A direction the planes leave free was kept from the starting estimate, and the pipeline accepted that.
  bool direction_from_start = false;
  std::vector<std::string> notes;  // the decision's own notes (the planes' are in FineResult::notes)
};

// One candidate a step of a pair's registration considered, and why it was kept or dropped
// (`register --explain`, the window's explanation panel). A test names its measured value and its limit.
struct PairStep {
  std::string step;       // e.g. "coarse: photos", "fine: planes", "fine: whole-cloud ICP", "acceptance: overlap"
  std::string candidate;  // what the step considered
  bool kept = false;
  std::string why;
};

// One pair's registration. Coarse (photos, planes or geometry) then fine; a pair is ok only when every step
// it ran succeeded and the stations overlap under the result. When the fine step fails after a good
// coarse step, the pair is failed ("fine step failed: ...; the coarse estimate is not a result"):
// a coarse-only answer must be asked for explicitly with Stage::kCoarse.
struct PairResult {
  std::string target, source;
  bool ok = false;
  std::string reason;  // when !ok: what failed and what to do
  // Between the clouds as held: each station's file frame minus its cloud's shift (Cloud::shift),
  // so that registration works on small numbers. The result JSON writes the file frames' meaning
  // (FileTargetFromSource) and the shifts.
  Mat4 target_from_source = Mat4::Identity();
  Vec3 target_shift = Vec3::Zero(), source_shift = Vec3::Zero();
  CoarseMethod coarse_method = CoarseMethod::kNone;
  std::optional<CoarseResult> coarse;
  std::optional<PlaneCoarseResult> plane_coarse;
  std::optional<GeometryCoarseResult> geometry_coarse;  // when the geometric coarse step ran
  std::optional<FineResult> fine;                       // the planes' step, as it gave it
  std::optional<IcpResult> icp;               // when the fine stage ran the whole-cloud ICP (the one it decided on)
  std::optional<FineDecision> fine_decision;  // the fine stage's decision over its steps
  std::vector<PairStep> steps;                // what each step considered, kept and dropped, in order
  std::optional<PoseError> evaluation;        // when both stations have ground truth
  std::optional<PoseError> coarse_evaluation;
  // When the acceptance tests refused a candidate pose: that pose against ground truth (benchmarks weigh
  // the acceptance limits with it; never written to the result JSON, a refused pose is no result).
  std::optional<PoseError> refused_evaluation;
  std::vector<std::string> notes;  // e.g. "photos failed: ...; coarse from planes"
  // Fraction of the source's sample points within overlap_distance_m of the target under the final
  // transform (under the coarse one for stage coarse); -1 when not measured.
  double overlap = -1;
  // Fraction of the tested points of either station that lie in the other scanner's free space under the
  // result (see PipelineOptions::max_free_space_conflict); -1 when not measured.
  double free_space_conflict = -1;
  // The free-space test in full when it ran: the noise models, the spread share and the site's changes
  // (compact clusters of points in the other's free space: something moved between the set-ups), which
  // the window draws as a layer and the report lists.
  std::optional<FreeSpaceResult> free_space;
  // Point-to-plane distances (metres) of source plane inliers to their paired target planes, in the
  // overlap, before and after the fine step (a sample; for the report, not written to JSON).
  std::vector<float> distances_before, distances_after;
  // Set when the loop check found this pair disagreeing with the others (then ok = false).
  bool flagged = false;
  // The global adjustment's residual for this pair (ComposeStations, for every pair that went into the pose
  // graph with both stations reached): how far the adjusted poses sit from its measurement; for a flagged
  // pair, how far it disagrees with what the others give. Result JSON `adjustment`.
  struct Residual {
    double rotation_deg = 0, translation_m = 0;
    // The residual in standard deviations of the pair's own predicted uncertainty (the pose graph's
    // Mahalanobis distance; the loop check flags beyond pose_graph.loop_sigmas). -1 when not known (a
    // result file written before it was recorded).
    double sigmas = -1;
  };
  std::optional<Residual> adjustment;
  double seconds = 0;
  PairStatus status() const { return ok ? PairStatus::kOk : PairStatus::kFailed; }
  // True when the fine stage ran and gave the pair's pose.
  bool FineOk() const { return fine_decision && fine_decision->success; }
};

struct StationResult {
  StationStatus status = StationStatus::kUnregistered;
  std::string reason;
  std::optional<Mat4> world_from_station;
};

// A loop of pairs (stations in order around it) and its closure error: of the measured pairs
// before the adjustment, and the largest pair residual after it (see PoseGraphLoop).
struct LoopResult {
  std::vector<std::string> stations;
  double rotation_error_before_deg = 0, translation_error_before_m = 0;
  double rotation_error_after_deg = 0, translation_error_after_m = 0;
  bool consistent = true;
  // The closure bound the loop was checked against (PoseGraphLoop); 0 when not known.
  double rotation_tolerance_deg = 0, translation_tolerance_m = 0;
};

// With automatic pairs: a candidate pair, what proposed it and how its verification went.
struct CandidateResult {
  PairCandidate candidate;
  bool accepted = false;
  std::string reason;  // why it was not accepted
};

struct ProjectResult {
  std::string reference;
  std::map<std::string, StationResult> stations;
  std::vector<PairResult> pairs;  // with automatic pairs: the accepted candidates
  std::vector<LoopResult> loops;
  // The options in force (result JSON `options`, every option by its dotted name; options_table.h).
  std::optional<PipelineOptions> options;
  std::vector<CandidateResult> candidates;  // automatic pairs only
  bool AllOk() const;
};

// The operator's coarse estimate for a pair the automatic steps refused (the window's alignment by hand, or a
// script): a given target_from_source, or three or more corresponding points, each in its own station's frame
// (target point, source point), aligned by Kabsch. The fine stage runs from it with the same acceptance tests;
// the pair's coarse_method is "manual".
struct ManualCoarse {
  std::optional<Mat4> target_from_source;
  std::vector<std::pair<Vec3, Vec3>> point_pairs;
};
// target_from_source of a manual estimate; *rmse_m gets the point pairs' residual. Throws InputError when the
// pairs are fewer than three, lie on one line, or disagree by more rotation than the fine step can take back.
Mat4 ManualCoarseEstimate(const ManualCoarse& manual, const FineOptions& fine, double* rmse_m = nullptr);

class StationCache;
struct JobPlan;

// Holds a project and the data computed for its stations. Thread-safe for distinct stations.
class Session {
 public:
  explicit Session(Project project);
  ~Session();
  Project& project();
  const Project& project() const;
  // Loads the station's files and computes texture maps, features and planes (once).
  void PrepareStation(int index, const PipelineOptions& options, JobControl* job = nullptr);
  // Only what `options` need for registration (features for photos, planes for the fine step or
  // plane coarse); the rest is computed later when a pair asks for it.
  void PrepareStationFor(int index, const PipelineOptions& options, bool features, bool planes,
                         JobControl* job = nullptr);
  // Grows a plane from point `point_index` of station `index` (GrowPlane with options.planes, after
  // preparing the station's planes if needed) and adds it to the station's planes with the next free
  // id, so the fine step and forced plane pairs can use it. When most (over half) of its full-cloud
  // inliers already belong to one of the station's planes, nothing is added and that plane is returned
  // with *added = false. Throws InputError naming the station and the point when no plane grows there.
  Plane SeedPlane(int index, size_t point_index, const PipelineOptions& options, bool* added = nullptr,
                  JobControl* job = nullptr);
  const StationData& Data(int index) const;
  // Keeps each station's preparation on disk in `cache` and takes it from there when its inputs and
  // options are unchanged (station_cache.h); nullptr (the default): no cache.
  void UseCache(std::shared_ptr<StationCache> cache);
  StationCache* cache() const;
  // With a cache, RegisterProject takes each pair's result from the cache folder's pair file
  // (PairFilePath, where register-pair writes) when it was registered from the same station inputs and
  // options (PairInputsDigest), and writes there the pairs it registers. On by default; off for a caller
  // that needs what a pair file does not keep (the photo matches, the point-to-plane distances).
  void ReusePairResults(bool on);
  // With a cache, RegisterProject holds a station only while the pairs that need it run (planning holds
  // only each station's StationSummary), so that a site's peak memory is that of a few stations. Off:
  // every prepared station stays in the session (for a caller that reads them afterwards, the report).
  void ReleaseStations(bool on);
  // Frees the station's cloud, photos and prepared data when the cache gives them back unchanged (it was
  // prepared from its files and its entry was written); the next use prepares it again from the cache.
  // False (nothing freed) otherwise.
  bool ReleaseStation(int index);
  PairResult RegisterPair(const std::string& target, const std::string& source, const PipelineOptions& options,
                          const PlaneChoices& choices = {}, JobControl* job = nullptr);
  // The same from the operator's coarse estimate instead of the coarse step (options.stage kAll or kFine
  // run the fine stage from it; kCoarse checks the estimate itself).
  PairResult RegisterPairFrom(const std::string& target, const std::string& source, const ManualCoarse& manual,
                              const PipelineOptions& options, const PlaneChoices& choices = {},
                              JobControl* job = nullptr);
  // The same from the relative pose that other pairs composed (target_from_source in the file frames, e.g.
  // ComposeStations' world_from_station of the two) instead of the coarse step: coarse_method kComposed, then
  // the fine stage and the acceptance as for any pair.
  PairResult RegisterPairFromComposed(const std::string& target, const std::string& source,
                                      const Mat4& target_from_source, const PipelineOptions& options,
                                      JobControl* job = nullptr);
  // The pairs of `plan` (jobs.h) as RegisterProject registers them, results in the plan's order: pairs side by
  // side; with a cache, a matching pair file is taken (ReusePairResults) and the others are written, and the
  // stations are released after their last pair (ReleaseStations); a pair with a start (the second round of
  // automatic pairs) starts from it (RegisterPairFromComposed).
  std::vector<PairResult> RegisterPlanPairs(const JobPlan& plan, const PipelineOptions& options,
                                            JobControl* job = nullptr);
  // All pairs of the project (independent pairs in parallel), then world_from_station.
  ProjectResult RegisterProject(const PipelineOptions& options, JobControl* job = nullptr);

 private:
  PairResult RegisterPairImpl(const std::string& target, const std::string& source, const PipelineOptions& options,
                              const PlaneChoices& choices, const ManualCoarse* manual, const Mat4* composed,
                              JobControl* job);
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// A pair's explanation as text lines (`register --explain`, the window's explanation panel): each step's
// candidates and why they were kept or dropped, the free-space test's figures and the site's changes.
std::vector<std::string> ExplainPair(const PairResult& pair);

// Between held clouds and file frames: a transform between two stations' held clouds (file frame
// minus shift) as the file frames' transform, and back.
Mat4 FileFromHeld(const Mat4& target_from_source, const Vec3& target_shift, const Vec3& source_shift);
Mat4 HeldFromFile(const Mat4& target_from_source, const Vec3& target_shift, const Vec3& source_shift);

// Result JSON (formats.md "stationreg-result").
std::string ResultToJson(const ProjectResult& result);
void WriteResultJson(const std::string& path, const ProjectResult& result);
ProjectResult ReadResultJson(const std::string& path);
// The same from JSON text (`path` for messages).
ProjectResult ParseResultJson(const std::string& text, const std::string& path);
// Throws InputError naming `path` and the key when the result names a station `project` does not have.
void CheckResultStations(const ProjectResult& result, const Project& project, const std::string& path);
// Matches CSV (formats.md): one 2D match a line with the inlier flag, for every pair with photo
// matches; the documented columns, then `target,source` (the pair's station ids).
void WriteMatchesCsv(const std::string& path, const ProjectResult& result);
std::string MatchesCsv(const ProjectResult& result);

// world_from_station for every station that a chain of ok pairs reaches from the reference, with a
// global adjustment where the pairs form loops; flags pairs that disagree (ok -> failed) and fills
// result->stations and result->loops. Called by RegisterProject; public for tools that edit pairs.
void ComposeStations(const Project& project, const PipelineOptions& options, ProjectResult* result);
// The same from the station `reference` (an id of the project) instead of ReferenceOf's: the poses of the group
// of stations the ok pairs join to it, in its frame (the second round of automatic pairs composes every group
// so, jobs.h ComposedRoundPairs).
void ComposeStationsFrom(const Project& project, const PipelineOptions& options, const std::string& reference,
                         ProjectResult* result);
// The station ComposeStations takes as the reference for these pairs: the project's `reference`, else for a
// project with automatic pairs the station with the most ok pairs in the largest group of stations the ok
// pairs join (ties: the earlier station in the file), else the first station.
std::string ReferenceOf(const Project& project, const std::vector<PairResult>& pairs);

}  // namespace stationreg
