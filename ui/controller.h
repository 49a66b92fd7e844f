#pragma once
// The window's controller: owns the session (project + computed station data), the model (what the
// window shows and the operator chose), the registration options and the one background job, and
// offers every user action as a method. No ImGui, GLFW or VTK here: panels (ui/panels/) draw and call
// these methods, the script table (ui/commands.h) calls the same methods, and the 3D view is told what
// changed through SceneSink.
#include <array>
#include <atomic>
#include <chrono>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <thread>
#include <tuple>
#include <vector>

#include "core/common/progress.h"
#include "core/pipeline/pipeline.h"
#include "ui/links.h"
#include "ui/model.h"

namespace stationreg {
class OctreeFile;
}

namespace stationreg::ui {

// The window's jobs (loading, registration, export) run this many nice steps below the window's drawing
// thread: their worker thread and the threads it starts (which inherit its priority), so that a frame finds a
// core while a job keeps every core busy.
constexpr int kJobNiceness = 10;

// What the controller asks of the 3D view; the window implements it over its Scene.
class SceneSink {
 public:
  virtual ~SceneSink() = default;
  virtual void ClearStations() = 0;
  virtual void ShowStation(int index, const Cloud& cloud, const std::vector<Plane>& planes) = 0;
  virtual void ShowPlanes(int index, const std::vector<Plane>& planes) = 0;
  virtual void FitCamera() = 0;
  // Points the 3D view at a box of world coordinates (keeping the view direction) so that it fills the view.
  virtual void FrameBox(const Vec3& lo, const Vec3& hi) {
    (void)lo;
    (void)hi;
  }
  // Draws station `index` from its octree (stations of at least Controller::SetOctreeMinPoints points),
  // before its cloud is loaded; ShowStation for that station later gives its planes only.
  virtual void ShowStationOctree(int index, std::shared_ptr<OctreeFile> octree) { (void)index, (void)octree; }
  virtual void ProjectChanged(const std::string& title) = 0;
  // Called from the worker thread when a job ends (wakes the frame loop).
  virtual void WakeUp() = 0;
};

enum class JobKind { kNone, kLoad, kRegisterPair, kRegisterAll, kFindPairs, kSeedPlane, kExport, kDistance };

// A question put to the operator before an action goes on (an export that would include stale
// stations or leave some out). The window shows it as buttons; a script answers it with the answer
// it set beforehand (`answer`), else with the first answer.
struct Question {
  std::string text;
  std::vector<std::string> answers;
  std::function<void(int)> on_answer;  // index into answers
};

// A point the operator clicked in the 3D view.
struct PointPick {
  int station = -1;  // -1: nothing under the cursor
  size_t point = 0;  // index into the station's cloud
  int plane = -1;    // index into the station's planes, -1: none
};

// The file beside a project that holds its registration, plane choices and grown planes
// (`site.stationreg.json` -> `site.stationreg.result.json`, a stationreg-result with a `window` block).
std::string WorkFileFor(const std::string& project_path);

class Controller {
 public:
  Controller(SceneSink* sink, bool scripted);
  ~Controller();
  Controller(const Controller&) = delete;
  Controller& operator=(const Controller&) = delete;

  Model& model() { return model_; }
  const Model& model() const { return model_; }
  Session* session() { return session_.get(); }
  const Session* session() const { return session_.get(); }
  PipelineOptions& options() { return options_; }
  RecentProjects& recent() { return recent_; }
  // Per station, the planes drawn and picked (extracted, then grown by the operator).
  const std::vector<std::vector<Plane>>& planes() const { return planes_; }
  const std::vector<Link>& links() const { return links_; }
  const Derivation& derivation() const { return derivation_; }
  bool scripted() const { return scripted_; }

  // Project.
  void OpenProject(const std::string& path, const std::vector<std::string>& clouds = {});
  void SaveProject(const std::string& path);  // the project file and its work file beside it
  void AddStations(const std::vector<std::string>& cloud_paths);
  void RemoveStation(int index);
  // Files dropped on the window: one project (with clouds to add to it), or clouds to add.
  void Drop(const std::vector<std::string>& paths);
  // Scanner files (E57, PTX, PTS, LAS, ...) opened or dropped: imported as `stationreg import` does,
  // on the worker, into the open project (or a new one beside the first file).
  void ImportScans(const std::vector<std::string>& files);

  // Registration.
  void SelectPair(const std::string& target, const std::string& source);
  void Register(Stage stage);  // the selected pair
  void RegisterAll();          // every pair, as `stationreg register` (Session::RegisterProject)
  // Automatic pairs, as `stationreg register --pairs auto`: candidates from the stations' photos, starting
  // poses and plane layout, each verified by the pairwise registration, on the worker (progress per
  // candidate, cancel). The accepted candidates become the project's pairs (the links), every candidate
  // is kept with its verdict (candidates()).
  void FindPairs();
  // The operator's edits of the link graph: a dropped link is left out of the poses at once (and of the
  // project's pairs, so Register all and `stationreg register` on the saved project leave it out too); an
  // added one joins the project's pairs, not run until Register all (or a run of the pair).
  void DropLink(const std::string& target, const std::string& source);
  void AddLink(const std::string& target, const std::string& source);
  const std::vector<CandidateResult>& candidates() const { return candidates_; }
  void Undo();
  void Redo();
  // The pose of station i now (derived from the links, else its original pose, else identity).
  Mat4 CurrentPose(int i) const;

  // Planes.
  void Pick(const PointPick& pick);  // a click in select-plane or seed-plane mode
  void SeedPlane(int station, size_t point);
  size_t NearestPoint(int station, const Vec3& local) const;
  void RejectPlanePair(int target_plane, int source_plane);
  void RestorePlanePair(int target_plane, int source_plane);
  void ForcePlanePair(int target_plane, int source_plane);
  void PairPickedPlanes();
  void ClearPlaneChoices();

  // Colouring by distance to the other station of the selected pair (C2C): computed on the worker
  // whenever it is on and the pair or its drawn poses changed. Colours per point of station i, or
  // null; the version changes with every new result.
  void SetColourByDistance(bool on);
  const std::vector<std::array<unsigned char, 3>>* DistanceColours(int station) const;
  int distance_version() const { return distance_version_; }
  double distance_max_m() const { return options_.overlap_distance_m; }

  // The site's changes of the selected pair: its latest run in effect when that run's free-space test found
  // changes (null otherwise); per change, its station's cloud points inside its box (ChangePointIndices).
  const PairResult* ChangesResult() const;
  const std::vector<std::vector<size_t>>& change_points() const { return change_points_; }
  // Selects change k (0-based) of ChangesResult() and frames it in the 3D view; -1 selects none.
  void SelectChange(int k);

  // Alignment by hand of the selected pair (as CloudCompare's point-pair tool): the operator picks a point of
  // the target and its counterpart on the source (click mode pick-points, or by coordinates), three pairs or
  // more; AlignByHand runs the operator's coarse estimate (ManualCoarse) and the fine stage with the same
  // acceptance tests on the worker (Session::RegisterPairFrom, as `stationreg align --points` does).
  struct HandPoints {
    std::string target, source;                      // the pair they were picked on
    std::vector<std::pair<Vec3, Vec3>> pairs;        // (target point, source point), each in its station's frame
    std::optional<Vec3> target_point, source_point;  // one half picked, waiting for the other
  };
  struct HandResult {
    std::string target, source;
    std::vector<std::pair<Vec3, Vec3>> pairs;
    Mat4 estimate = Mat4::Identity();  // the picks' Kabsch estimate
    double estimate_rmse_m = 0;
    std::vector<double> estimate_residuals, residuals;  // per pair (m): under the estimate, under the result
    PairResult result;
  };
  const HandPoints& hand_points() const { return hand_; }
  const std::optional<HandResult>& hand_result() const { return hand_result_; }
  // A point of the selected pair's target or source (its cloud's point index) as one half of a pair.
  void AddHandPoint(int station, size_t point);
  // A point of the selected pair's target or source picked on one of its photos at pixel (u, v): the point the
  // photo sees there (the colour mapping's pixel -> point map, occlusion included) becomes one half of a pair.
  void PickOnPhoto(int station, int image, double u, double v);
  // Where photo `image` of `station` sees the station's point `local` (its own frame): the pixel, or none when
  // the point is outside the photo or behind a nearer surface (the colour mapping's occlusion tolerance).
  std::optional<Eigen::Vector2d> PhotoPixel(int station, int image, const Vec3& local) const;
  void RemoveHandPair(int k);
  void ClearHandPoints();
  void AlignByHand();
  // The selected pair's source placed by hand: moved by d_world (metres) after a turn of yaw_deg
  // (counter-clockwise seen from above) about the vertical through its set-up point, from where it is drawn.
  // AlignFromMovedSource runs the fine stage from there with the same acceptance tests (`stationreg align
  // --transform` with the transform it logs gives the same result); ResetMovedSource draws it at its pose again.
  void MoveSource(const Vec3& d_world, double yaw_deg);
  void ResetMovedSource();
  std::optional<Mat4> MovedSource() const;  // target_from_source, when the selected pair's source was moved
  void AlignFromMovedSource();
  // The pairs in `stationreg align --points` form (target x,y,z then source x,y,z a line), written atomically.
  void SaveHandPoints(const std::string& path);

  // Export: result JSON, matches CSV, HTML report, merged cloud or the registered job as E57 (by
  // extension; `e57_merged`: one merged scan in world coordinates, as `export --merged`). Asks first when
  // stale stations would be included or stations are left out.
  void Export(const std::string& path, bool e57_merged = false);

  // Jobs.
  void Poll();  // once a frame: applies a finished job's outcome
  // Stations of at least this many points are drawn from an octree of their cloud, cached beside the
  // project (in DefaultCacheDir, STATION's entry + ".view.octree") and built by the loading job when missing or stale;
  // 0: every station from memory.
  void SetOctreeMinPoints(size_t points) { octree_min_points_ = points; }
  bool busy() const { return job_.running(); }
  JobKind job_kind() const { return job_.kind; }
  const std::string& job_name() const { return job_.name; }
  double job_fraction() const;
  std::string job_stage() const;
  double job_seconds() const;
  // Register all: per pair ("T-S"), what its task reported last.
  std::map<std::string, std::string> pair_progress() const;
  void Cancel();
  void CancelAndJoin();

  // Problems and questions.
  void ReportError(const std::string& what, const std::string& todo);
  const std::string& problem() const { return problem_; }
  void DismissProblem() { problem_.clear(); }
  const Question* question() const { return question_ ? &*question_ : nullptr; }
  void Answer(int k);
  // Scripts: the answer to the next question (an index or an answer's first word); empty: the first.
  std::string next_answer;
  // Scripts: called with every reported problem (the run ends with it).
  std::function<void(const std::string&)> on_error;

  // The scene needs updating (poses, styles, visibility).
  void MarkSync() { sync_ = true; }
  bool TakeSync() {
    const bool s = sync_;
    sync_ = false;
    return s;
  }
  // Set when a registration brought photo matches and the matches view should come to the front.
  bool show_matches_tab = false;

 private:
  struct Job {
    JobKind kind = JobKind::kNone;
    std::string name;
    std::thread thread;
    std::unique_ptr<JobControl> control;
    std::atomic<bool> finished{false};
    std::function<void()> apply;
    std::string error;
    bool cancelled = false;
    std::chrono::steady_clock::time_point start;
    std::function<void()> finally;  // run when the job ends, whatever the outcome (after apply)
    bool running() const { return thread.joinable(); }
  };
  // What survives replacing the session (adding or removing a station) or is read back on open.
  struct Carry {
    std::vector<RegistrationStep> steps;
    std::map<std::pair<std::string, std::string>, PlaneChoices> choices;
    std::vector<std::pair<std::string, size_t>> grown;  // station id, seed point
    std::string target, source;
    std::set<std::pair<std::string, std::string>> dropped;
    std::vector<CandidateResult> candidates;
  };

  void StartJob(JobKind kind, const std::string& name, std::function<std::function<void()>(JobControl&)> work,
                JobControl::Callback callback = nullptr);
  void ReplaceSession(Project project, const std::string& why, Carry carry);
  Carry CarryNow() const;
  bool ReadWorkFile(const std::string& project_path, Carry* carry);
  void WriteWorkFile(const std::string& project_path);
  void StartPrepare(Carry carry);
  // Register all and Find pairs: each pair's task reports "pair T-S: <stage>", kept per pair.
  JobControl::Callback PairProgressCallback();
  // The project's pairs made explicit (the file-order chain or automatic pairs as the links now).
  void MakePairsExplicit();
  // Poses and statuses from the links in effect; called after every change of the history.
  void Rederive();
  void DoExport(const std::string& path, bool include_stale, bool e57_merged);
  // The options for a run over the whole project (stage all), or none after saying why it cannot start: no
  // project, a job running, a station not loaded, an invalid option.
  std::optional<PipelineOptions> WholeProjectOptions(const std::string& what);
  bool HandPairReady();  // a project, a pair of two loaded stations; else reports what is missing
  void StartHandAlignment(const ManualCoarse& manual, const PipelineOptions& options, std::shared_ptr<HandResult> hr);
  void Ask(Question q);
  static void AppendCloudStations(Project* p, const std::vector<std::string>& clouds, std::string* said);

  SceneSink* sink_;
  bool scripted_;
  Model model_;
  RecentProjects recent_;
  std::unique_ptr<Session> session_;
  PipelineOptions options_;
  std::vector<std::vector<Plane>> planes_;
  std::vector<std::pair<std::string, size_t>> grown_;  // planes grown by the operator, in order
  std::vector<Link> links_;
  Derivation derivation_;
  std::vector<CandidateResult> candidates_;
  Job job_;
  std::atomic<int> job_station_{0};
  int job_stations_ = 0;
  // Octrees of the view opened or built by the loading job, handed to the sink by Poll.
  std::atomic<size_t> octree_min_points_{5000000};
  std::mutex octree_mutex_;
  bool octree_shown_any_ = false;
  std::vector<std::tuple<const Session*, int, std::shared_ptr<OctreeFile>>> octree_ready_;
  void OfferOctree(const Session* session, int station, std::shared_ptr<OctreeFile> octree);
  mutable std::mutex pair_progress_mutex_;
  std::map<std::string, std::string> pair_progress_;
  void StartDistances();
  std::map<int, std::vector<std::array<unsigned char, 3>>> distance_colours_;
  int distance_version_ = 0;
  // What the colours were computed for: the stations and the poses they were drawn at.
  int distance_target_ = -1, distance_source_ = -1;
  Mat4 distance_target_pose_ = Mat4::Zero(), distance_source_pose_ = Mat4::Zero();
  std::mutex notes_mutex_;
  std::vector<std::string> load_notes_;  // warnings of the loading job, logged when it ends
  void UpdateChanges();
  std::vector<std::vector<size_t>> change_points_;
  std::string change_key_;  // what change_points_ were computed for
  HandPoints hand_;
  std::optional<HandResult> hand_result_;
  std::string problem_;
  std::optional<Question> question_;
  bool sync_ = true;
};

}  // namespace stationreg::ui
