#pragma once
// What the window shows, as pure functions of the model, the project and the results: the pose each
// station is drawn at, the plane styles, the correspondence lines, where labels go without
// colliding, the operator's pair card. No GL, VTK or ImGui: tested without a display.
#include <array>
#include <optional>
#include <string>
#include <vector>

#include "core/geometry/transform.h"
#include "core/pipeline/pipeline.h"
#include "ui/links.h"
#include "ui/model.h"
#include "ui/scene.h"

namespace stationreg::ui {

std::string Fmt(const char* format, ...) __attribute__((format(printf, 1, 2)));

// The interface's scale. `override_scale` (--ui-scale, > 0) wins; else the window's content scale (the
// monitor's DPI over 96 on X11 and Windows, from Xft.dpi on X11; 2 on a Retina or HiDPI Wayland output). Where
// the framebuffer is larger than the window (macOS, Wayland), ImGui lays out in window units: the layout
// scale is the content scale over that ratio, and the font is rasterised at the framebuffer's pixels and
// drawn at 1 / ratio, so that it stays sharp.
struct UiScale {
  float layout = 1;       // sizes in window units (ImGuiStyle::ScaleAllSizes, panel widths)
  float font_px = 15;     // DejaVu Sans rasterised at this size (framebuffer pixels)
  float font_global = 1;  // ImGuiIO::FontGlobalScale
  std::string source;     // "--ui-scale", "content scale" (for the log)
};
UiScale ChooseUiScale(float override_scale, float content_scale_x, float content_scale_y, int window_width,
                      int framebuffer_width);

// The pose station i is drawn at: its current pose, except the selected pair's source where the operator
// moved it (Model::moved_source) or under PoseView original / coarse / fine (the target stays where it is).
Mat4 DisplayPose(const Model& model, const Project& project, int i);

// The operator's move of a station: world_from_station moved by `d` (world metres) after a turn of `yaw_deg`
// (counter-clockwise seen from above) about the world's vertical through the station's set-up point (its origin).
Mat4 MoveStation(const Mat4& world_from_station, const Vec3& d, double yaw_deg);

// A drag in the 3D view as a move over the ground: the world displacement along the horizontal plane through a
// point whose view pixel is `at`, with `x1` and `y1` the pixels of that point plus 1 m along world x and y,
// that carries the point's pixel by (dx, dy). None when the view sees the plane edge-on.
std::optional<Vec3> GroundDrag(const Eigen::Vector2d& at, const Eigen::Vector2d& x1, const Eigen::Vector2d& y1,
                               double dx, double dy);
// A drag as a turn about the vertical through the point at pixel `at` (x1, y1 as for GroundDrag): the angle the
// cursor sweeps around it from `from` to `to`, in degrees counter-clockwise seen from above (as MoveStation
// takes it), whichever side the view looks from.
double GroundTurnDeg(const Eigen::Vector2d& at, const Eigen::Vector2d& x1, const Eigen::Vector2d& y1,
                     const Eigen::Vector2d& from, const Eigen::Vector2d& to);

// Styles of station i's planes: grey, paired planes of the selected pair in their pair's colour
// (rejected dark red), the selected plane pair brighter, planes picked for pairing by hand white.
std::vector<PlaneStyle> PlaneStyles(const Model& model, const std::vector<Plane>& planes, int station, int target,
                                    int source);

// The 3D lines between the latest coarse result's corresponding points, in world coordinates at the
// drawn poses: inliers always, outliers when model.show_outlier_lines; the highlighted match (or
// `hover_match`) separately.
struct CorrespondenceLines {
  std::vector<Vec3> a, b;
  std::vector<bool> inlier;
  bool highlight = false;
  Vec3 ha = Vec3::Zero(), hb = Vec3::Zero();
};
CorrespondenceLines MakeCorrespondenceLines(const Model& model, const Project& project, int hover_match = -1);

// Labels over the 3D view: each wants a box of w x h pixels next to its anchor (x, y). Placed in order
// (earlier ones first) at the first of eight positions around the anchor that stays in the view and
// overlaps no label placed before; a label with no free position is left out.
struct LabelRequest {
  float x = 0, y = 0, w = 0, h = 0;
};
struct PlacedLabel {
  int index = -1;      // into the requests
  float x = 0, y = 0;  // top-left corner
};
std::vector<PlacedLabel> PlaceLabels(const std::vector<LabelRequest>& labels, float view_w, float view_h);

// Clicks in the 3D view from the queued left-button events (view pixels, seconds): a press and a
// release within 4 px of each other is a click however long the frame between them took (both events
// are queued by GLFW's callbacks); a click within 0.4 s and 6 px of the one before is a double click.
class ClickTracker {
 public:
  enum class Kind { kNone, kClick, kDoubleClick };
  void Press(double x, double y) {
    pending_ = true;
    px_ = x;
    py_ = y;
  }
  Kind Release(double x, double y, double time);

 private:
  bool pending_ = false;
  double px_ = 0, py_ = 0;
  double last_time_ = -1, lx_ = 0, ly_ = 0;
};

// How a figure stands against its limit: pass, amber (passes, within a third of the limit), fail.
enum class Verdict { kPass, kAmber, kFail, kInfo };
const char* VerdictName(Verdict v);
// At least `limit` (higher is better) or at most `limit` (lower is better).
Verdict AtLeast(double value, double limit);
Verdict AtMost(double value, double limit);

struct CardLine {
  std::string label, value, limit;
  Verdict verdict = Verdict::kInfo;
};

// A pair's result as an operator reads it.
struct PairCard {
  Verdict verdict = Verdict::kInfo;
  std::string headline;               // "ok: photos + planes" or the real cause of a failure
  std::vector<CardLine> lines;        // the tests with their figures and limits
  std::string rotation, translation;  // the transform, degrees and millimetres
  std::vector<CardLine> deviation;    // Table 1: per-axis deviation from ground truth
  std::vector<std::string> details;   // the raw notes and step reasons
};
PairCard MakePairCard(const PairResult& result, const PipelineOptions& options, const LinkRow* row = nullptr);

// What to do after a failed pair, from its cause.
std::string FailureAdvice(const PairResult& result);

// CloudCompare's cloud-to-cloud distance (C2C): for each point of `a`, the distance to the nearest
// point of `b`, both placed at their poses (shifts included); +inf where `b` has no point within max_m.
std::vector<float> CloudToCloudDistances(const Cloud& a, const Mat4& world_from_a, const Cloud& b,
                                         const Mat4& world_from_b, double max_m);
// The colour of a C2C distance: blue at 0, green, yellow, red at max_m; grey beyond (no counterpart).
std::array<unsigned char, 3> DistanceColour(float d, double max_m);
// The median of the finite distances (-1 when there is none) and their count.
double MedianFinite(const std::vector<float>& d, size_t* finite = nullptr);

// The site's changes of a pair's run (the free-space test's clusters, registration/free_space.h), as the
// Changes panel lists them and the 3D view draws them as their own layer.
struct ChangeRow {
  int number = 0;                                   // 1-based, as the report and `register --explain` number them
  std::string station;                              // whose points stand where the other's scanner saw through
  int station_index = -1;                           // into the project's stations
  int points = 0;                                   // test points in the cluster (a sample of the cloud)
  size_t cloud_points = 0;                          // points of the station's cloud inside the cluster's box
  Vec3 centre = Vec3::Zero(), size = Vec3::Zero();  // the box, target frame, metres
  double depth_m = 0;                               // in front of the other's surface
  // The box at the drawn poses (world): its centre and axis-aligned bounds.
  Vec3 world_centre = Vec3::Zero(), world_min = Vec3::Zero(), world_max = Vec3::Zero();
};
// For each change of `result`, the indices of `cloud`'s points inside its box, when `cloud` is the change's
// station (`station_id`); the box is in the target's frame, the source's points are brought there by the
// result's target_from_source. Empty for the other station's changes.
std::vector<std::vector<size_t>> ChangePointIndices(const PairResult& result, const Cloud& cloud,
                                                    const std::string& station_id);
struct ChangeLayer {
  std::vector<ChangeRow> rows;
  std::vector<Vec3> a, b;      // the boxes' edges, world
  std::vector<bool> selected;  // per edge: of the selected change
  std::vector<Vec3> points;    // the changes' cloud points, world
};
// `indices`: per change, its station's points (ChangePointIndices); `selected`: 0-based, -1 none.
ChangeLayer MakeChangeLayer(const Model& model, const Project& project, const PairResult& result,
                            const std::vector<std::vector<size_t>>& indices, int selected);

// The operator's point pairs after a transform: |target_from_source * source - target| for each (metres).
std::vector<double> PairResiduals(const std::vector<std::pair<Vec3, Vec3>>& pairs, const Mat4& target_from_source);

// Status colours (0-255) shared by the stations list, the links table and the station markers.
std::array<unsigned char, 3> StatusColour(const std::string& status);

}  // namespace stationreg::ui
