#pragma once
// The 3D view: the stations' clouds, plane overlays, correspondences and the corner point, rendered
// by VTK into its own framebuffer on the window's OpenGL context (shown as an ImGui image). VTK
// stays inside scene.cpp. A level of detail draws a subsample within a point budget while the
// camera moves and the full clouds once it rests; the moving budget follows the frame times measured
// (ui/frame_budget.h) within the one configured.
#include <array>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/geometry/transform.h"
#include "core/registration/planes.h"
#include "core/station/cloud.h"
#include "ui/model.h"

namespace stationreg {
class OctreeFile;
}

namespace stationreg::ui {

struct PlaneStyle {
  std::array<unsigned char, 3> colour{160, 160, 160};
  double opacity = 0.25;
  bool visible = true;
};

class Scene {
 public:
  Scene();
  ~Scene();
  Scene(const Scene&) = delete;
  Scene& operator=(const Scene&) = delete;

  // Needs the window's OpenGL context current.
  void Initialize(int width, int height);
  void Resize(int width, int height);
  int width() const;
  int height() const;

  void ClearStations();
  // Adds or replaces station `index` (copies what it draws). `planes` give the plane colour mode.
  void SetStation(int index, const Cloud& cloud, const std::vector<Plane>& planes, int colour_index);
  void RemoveStation(int index);
  // Adds or replaces station `index` drawn from its octree (core/io/octree.h) instead of a copy of its
  // cloud: nodes chosen by their size on screen within the point budget (SetLod's while the camera
  // moves, SetRestBudget's at rest), read on a worker thread within the memory budget, and at most
  // SetUploadBudget's points turned into draw buffers a frame, so no frame waits for the disk. Planes and
  // per-point colours refer to the points' indices in the station's cloud, as with SetStation.
  void SetStationOctree(int index, std::shared_ptr<OctreeFile> octree, const std::vector<Plane>& planes,
                        int colour_index);
  void SetRestBudget(size_t points);
  void SetMemoryBudget(size_t bytes);
  void SetUploadBudget(size_t points_per_frame);
  struct OctreeStats {
    size_t nodes_drawn = 0, points_drawn = 0;  // of the last render
    size_t nodes_wanted = 0;                   // selected for the last render (drawn or still loading)
    size_t resident_bytes = 0;                 // node points held in memory (loader and draw buffers)
    double select_ms = 0, upload_ms = 0;       // of the last render: choosing the nodes, new draw buffers
  };
  OctreeStats octree_stats() const;
  // A read error of an octree's node (damaged cache file: the node is not drawn), once; empty otherwise.
  std::string TakeOctreeError();
  // Replaces the planes drawn for station `index` (e.g. after the operator seeded one), keeping its
  // points; plane styles given before keep their order.
  void SetPlanes(int index, const std::vector<Plane>& planes);
  void SetStationVisible(int index, bool visible);
  void SetStationPose(int index, const Mat4& world_from_station);
  void SetColourMode(ColourMode mode);
  // A station's own colour mode (none: the view's, SetColourMode).
  void SetStationColourMode(int index, std::optional<ColourMode> mode);
  // Colours per point that override every colour mode (e.g. the distance to the other station);
  // empty: the colour mode again.
  void SetStationColours(int index, std::vector<std::array<unsigned char, 3>> colours);
  // Per plane (same order as the planes given to SetStation).
  void SetPlaneStyles(int index, const std::vector<PlaneStyle>& styles);
  void SetPlanesVisible(bool on);
  void SetNormalsVisible(bool on);
  // Lines between corresponding points, both in world coordinates.
  void SetCorrespondences(const std::vector<Vec3>& a, const std::vector<Vec3>& b, const std::vector<bool>& inlier,
                          bool visible);
  void SetHighlight(bool on, const Vec3& a = Vec3::Zero(), const Vec3& b = Vec3::Zero());
  void SetCorner(bool on, const Vec3& world = Vec3::Zero());
  // The site's changes as their own layer: box edges a[i]-b[i] and the changes' points, world coordinates,
  // in `colour`; the edges of the selected change (selected[i]) white and wider.
  void SetChanges(const std::vector<Vec3>& a, const std::vector<Vec3>& b, const std::vector<bool>& selected,
                  const std::vector<Vec3>& points, const std::array<unsigned char, 3>& colour, bool visible);

  void SetPointSize(double px);
  double point_size() const;
  void SetEdl(bool on);
  bool edl() const;
  void SetLod(bool on, size_t budget_points);
  bool lod() const;
  size_t lod_budget() const;
  // While moving, fewer points than SetLod's budget when the moving frames measured would take longer
  // than `ms` (their rate in points per ms, within a floor of a sixteenth of SetLod's budget); 0: always
  // SetLod's budget.
  void SetLodTarget(double ms);
  // A fixed rate (points per ms) instead of the measured one, for views that must be deterministic;
  // 0: measured.
  void SetLodRate(double points_per_ms);
  // The points the next moving frame draws at most (SetLod's budget or less).
  size_t moving_budget() const;
  // The window runs a job beside the view (registration, export): the moving budget is lowered at once
  // by the slowdown measured under the last job.
  void SetBackgroundWork(bool on);

  // Camera presets jump (no level of detail); Orbit moves (level of detail while moving).
  void ApplyCamera(CameraPreset preset);
  void Orbit(double degrees);
  // Centres the view on a world box, keeping the view direction, near enough that the box fills it.
  void FrameBox(const Vec3& lo, const Vec3& hi);
  Vec3 FocalPoint() const;

  // Mouse in view pixels, origin top-left. button: 0 left, 1 right, 2 middle.
  void MouseMove(double x, double y);
  void MouseButton(int button, bool down, double x, double y, bool ctrl, bool shift);
  void Scroll(double dy, double x, double y);
  bool Interacting() const;

  // Renders when something changed (or `force`); returns true when it rendered.
  bool Render(bool force = false);
  // Whether a further render is due without new input (the level of detail is waiting to refine).
  bool NeedsRefine() const;
  // The colour texture of the last render (GL name), 0 before the first.
  unsigned Texture() const;
  struct Pick {
    int station = -1;  // -1: no point under the cursor
    size_t point = 0;  // index into the station's cloud
    int plane = -1;    // index into the station's planes holding the point, -1 = none
    Vec3 world = Vec3::Zero();
    double distance_px = 0;  // from the cursor
  };
  // The visible point of the full clouds under view pixel (x, y) (origin top-left): the front-most
  // of those whose drawn square covers it, else the nearest within `radius_px`; at the stations'
  // current poses. Only the stations in `only` when it is not empty.
  Pick PickPoint(double x, double y, double radius_px = 5, const std::vector<int>& only = {}) const;
  // Turns the camera about `world` from now on: the focal point moves there, the view direction and
  // distance stay (CloudCompare's double-click).
  void SetPivot(const Vec3& world);
  // World point to view pixels (origin top-left); false when behind the camera.
  bool WorldToView(const Vec3& world, double* x, double* y) const;

  double last_render_ms() const;
  size_t last_drawn_points() const;
  bool last_was_lod() const;
  size_t total_points() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace stationreg::ui
