#pragma once
// The window's state, apart from rendering: stations shown, colour mode, the pair being registered,
// the history of registration steps (undo/redo), the operator's plane choices, match filters, the
// log and the recent-projects list. Panels change this state; the frame loop turns it into scene
// changes. It holds no GL or VTK object, so it is tested without a display.
#include <array>
#include <deque>
#include <functional>
#include <map>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "core/common/enum_names.h"
#include "core/geometry/transform.h"
#include "core/pipeline/pipeline.h"

namespace stationreg::ui {

enum class ColourMode { kPhoto, kStation, kIntensity, kPlane };
// Which pose the source of the selected pair is drawn at.
enum class PoseView { kCurrent, kOriginal, kCoarse, kFine };
enum class CameraPreset { kFit, kTop, kFront, kSide };
// What a left click (press and release without dragging) does in the 3D view; dragging always
// moves the camera.
// kPickPoints: a point of the selected pair's target or source for the alignment by hand.
// kMoveSource: the left button drags the selected pair's source over the ground (shift: turns it about the
// vertical through its set-up point) instead of turning the camera.
enum class ClickMode { kNavigate, kSelectPlane, kSeedPlane, kPickPoints, kMoveSource };
// Mouse buttons in the 3D view. kCloudCompare: left rotates, right and middle pan, wheel zooms,
// double-click sets the pivot. kVtk: left rotates, shift+left and middle pan, right zooms.
enum class MouseStyle { kCloudCompare, kVtk };
// The tabs of the panel under the 3D view, in their order there.
enum class DetailsTab { kMatches, kPlanePairs, kLinkGraph, kLog, kChanges, kExplain, kAlignByHand };
STATIONREG_ENUM_NAMES(DetailsTab, {DetailsTab::kMatches, "matches"}, {DetailsTab::kPlanePairs, "plane-pairs"},
                      {DetailsTab::kLinkGraph, "link-graph"}, {DetailsTab::kLog, "log"},
                      {DetailsTab::kChanges, "changes"}, {DetailsTab::kExplain, "explain"},
                      {DetailsTab::kAlignByHand, "align-by-hand"});

ColourMode ParseColourMode(const std::string& s);  // photo|station|intensity|plane; throws InputError
const char* ColourModeName(ColourMode m);
CameraPreset ParseCameraPreset(const std::string& s);  // fit|top|front|side; throws InputError
ClickMode ParseClickMode(const std::string& s);  // navigate|select-plane|seed-plane|pick-points; throws InputError
const char* ClickModeName(ClickMode m);
MouseStyle ParseMouseStyle(const std::string& s);  // cloudcompare|vtk; throws InputError

struct StationView {
  std::string id;
  bool visible = true;
  size_t points = 0;
  bool loaded = false;
  // "not loaded", "not registered", "reference", "coarse", "fine", "stale" (its pose rests on a link
  // whose last run failed, or on a station not yet joined to the reference), "failed" (its files)
  std::string status = "not loaded";
  std::string reason;
  Mat4 original_world_from_station = Mat4::Identity();  // as the project file had it
  std::optional<ColourMode> colour_mode;                // this station's own colour mode; none = the view's
  bool had_pose = false;
};

// One registration of a pair the operator ran (or one pair of a "register all", or one read back
// with a saved project). The stations' poses are derived from the steps in effect (links.h), so a
// step stores only the pair's result.
struct RegistrationStep {
  std::string target, source;
  Stage stage = Stage::kAll;
  PairResult result;
  int batch = 0;  // steps with the same non-zero batch were made together and are undone together
};

struct LogEntry {
  enum class Level { kInfo, kWarning, kError };
  Level level = Level::kInfo;
  std::string text;
};

struct MatchFilter {
  bool inliers_only = false;
  int image_pair = -1;  // index into ImagePairs(), -1 = all
};

// The 2D matches of a coarse result that pass the filter, as indices into image_matches.
std::vector<int> FilterMatches(const CoarseResult& coarse, const MatchFilter& filter);
// The distinct (target image, source image) pairs of a coarse result, in order of first appearance.
std::vector<std::pair<int, int>> ImagePairs(const CoarseResult& coarse);

// A distinct colour for station i (0-255).
std::array<unsigned char, 3> StationColour(int i);
// A distinct colour for plane pair or plane id i.
std::array<unsigned char, 3> PaletteColour(int i);

class Model {
 public:
  // Stations from the project; statuses reset.
  void SetProject(const Project& project);
  std::vector<StationView>& stations() { return stations_; }
  const std::vector<StationView>& stations() const { return stations_; }
  int Find(const std::string& id) const;

  // Selected pair (target, source) by station id; throws InputError for an unknown id or a pair of
  // one station with itself.
  void SelectPair(const std::string& target, const std::string& source);
  const std::string& target() const { return target_; }
  const std::string& source() const { return source_; }

  // Records a finished registration step; drops the redo tail. Returns the step.
  const RegistrationStep& PushStep(RegistrationStep step);
  // A new batch id for steps made together (PushStep them with it).
  int NewBatch() { return ++last_batch_; }
  bool CanUndo() const { return position_ > 0; }
  bool CanRedo() const { return position_ < history_.size(); }
  // Steps back (forward) over one step, or over a whole batch; returns the first step of what was
  // undone (redone), or null.
  const RegistrationStep* Undo();
  const RegistrationStep* Redo();
  // The latest step still in effect for the pair (target, source), or null.
  const RegistrationStep* LatestStep(const std::string& target, const std::string& source) const;
  // The latest step in effect for the pair whose result is ok, or null.
  const RegistrationStep* LatestAccepted(const std::string& target, const std::string& source) const;
  // The latest result in effect with a coarse part (from photos, planes or geometry) or a fine part for
  // the selected pair.
  const PairResult* LatestCoarse() const;
  const PairResult* LatestFine() const;
  size_t history_size() const { return history_.size(); }
  size_t history_position() const { return position_; }
  const std::vector<RegistrationStep>& history() const { return history_; }

  // Operator plane choices for the selected pair's next fine run (each pair keeps its own).
  PlaneChoices& choices() { return choices_[{target_, source_}]; }
  const PlaneChoices& choices() const;
  const std::map<std::pair<std::string, std::string>, PlaneChoices>& all_choices() const { return choices_; }
  void SetChoices(const std::string& target, const std::string& source, PlaneChoices c) {
    choices_[{target, source}] = std::move(c);
  }
  void RejectPlanePair(int target_plane, int source_plane);
  void RestorePlanePair(int target_plane, int source_plane);
  void ForcePlanePair(int target_plane, int source_plane);
  void ClearPlaneChoices() { choices_.erase({target_, source_}); }
  bool IsRejected(int target_plane, int source_plane) const;
  // The operator picked plane `plane_id` of the selected pair's target (is_target) or source: it
  // becomes that side's plane for pairing by hand, and the latest fine result's candidate pair that
  // holds it is selected (selected_plane_pair; -1 when no pair holds it). Returns the selected pair.
  int PickPlane(bool is_target, int plane_id);
  // Pairs the two hand-picked planes (ForcePlanePair); throws InputError naming the missing side.
  void PairPickedPlanes();

  // Log (bounded; newest last).
  void Log(LogEntry::Level level, const std::string& text);
  void Info(const std::string& t) { Log(LogEntry::Level::kInfo, t); }
  void Error(const std::string& t) { Log(LogEntry::Level::kError, t); }
  const std::deque<LogEntry>& log() const { return log_; }
  // Called with every new log entry (the script runner echoes the log to standard output).
  std::function<void(const LogEntry&)> on_log;

  ColourMode colour_mode = ColourMode::kPhoto;
  PoseView pose_view = PoseView::kCurrent;
  MatchFilter match_filter;
  bool show_planes = false;
  bool show_normals = false;
  bool show_correspondences = true;
  bool show_outlier_lines = false;  // 3D lines of the coarse outliers too (inliers are always drawn)
  bool show_markers = true;         // station markers and the link lines between them
  bool colour_by_distance = false;  // the selected pair coloured by distance to the other station
  // The site's changes of the selected pair's latest run, drawn as their own layer (boxes and points).
  bool show_changes = true;
  std::array<unsigned char, 3> change_colour{255, 0, 255};
  int selected_change = -1;      // index into the run's free_space->changes, -1 = none
  bool show_matches = false;     // the matches view is in front
  bool show_link_graph = false;  // the link graph is in front
  int highlighted_match = -1;    // index into the latest coarse result's image_matches
  int selected_plane_pair = -1;  // index into the latest fine result's plane_pairs
  ClickMode click_mode = ClickMode::kNavigate;
  MouseStyle mouse_style = MouseStyle::kCloudCompare;
  // Drawing (applied to the 3D view by the window).
  float point_size = 2.0f;
  bool edl = false;
  bool lod = true;
  int lod_budget = 300000;  // points drawn while the camera moves (at most)
  // Fewer points while moving when the frames measured would take longer (ui/frame_budget.h); 0: off.
  float lod_target_ms = 100.0f;
  // The selected pair's source as the operator placed it (moved and turned in the 3D view or by numbers in
  // the Align by hand tab): drawn at world_from_target * target_from_source while the pair is selected, and the
  // coarse estimate the fine stage starts from when the operator aligns from it.
  struct MovedSource {
    std::string target, source;
    Mat4 target_from_source = Mat4::Identity();
  };
  std::optional<MovedSource> moved_source;
  // Planes (Plane::id) picked for pairing by hand, -1 = none.
  int hand_target_plane = -1, hand_source_plane = -1;
  // Links (target, source) the operator dropped: left out of the links in effect, whatever ran on them,
  // until added again.
  std::set<std::pair<std::string, std::string>> dropped_links;

 private:
  std::vector<StationView> stations_;
  std::string target_, source_;
  std::vector<RegistrationStep> history_;
  size_t position_ = 0;  // steps [0, position_) are in effect
  int last_batch_ = 0;
  std::map<std::pair<std::string, std::string>, PlaneChoices> choices_;
  std::deque<LogEntry> log_;
};

// A copy of the project's description (no loaded clouds or images) to be written to `new_path`:
// relative paths are rewritten as absolute ones when the folder changes, so they still resolve.
Project ProjectForSaving(const Project& project, const std::string& new_path);

// Recently opened projects, newest first, persisted as JSON in a config folder
// ($XDG_CONFIG_HOME/stationreg or ~/.config/stationreg).
class RecentProjects {
 public:
  explicit RecentProjects(std::string file = DefaultFile(), size_t limit = 10);
  static std::string DefaultFile();
  void Load();                        // a missing or unreadable file gives an empty list
  void Save() const;                  // atomically; throws InputError when the folder cannot be written
  void Add(const std::string& path);  // moves to front, drops the oldest beyond the limit
  void Remove(const std::string& path);
  const std::vector<std::string>& paths() const { return paths_; }

 private:
  std::string file_;
  size_t limit_;
  std::vector<std::string> paths_;
};

}  // namespace stationreg::ui
