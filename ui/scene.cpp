#include "ui/scene.h"

#include <vtkActor.h>
#include <vtkCallbackCommand.h>
#include <vtkCamera.h>
#include <vtkCellArray.h>
#include <vtkCellData.h>
#include <vtkEDLShading.h>
#include <vtkFloatArray.h>
#include <vtkGenericOpenGLRenderWindow.h>
#include <vtkGenericRenderWindowInteractor.h>
#include <vtkIdTypeArray.h>
#include <vtkInteractorStyleTrackballCamera.h>
#include <vtkMatrix4x4.h>
#include <vtkOpenGLFramebufferObject.h>
#include <vtkOpenGLRenderer.h>
#include <vtkPointData.h>
#include <vtkPoints.h>
#include <vtkPolyData.h>
#include <vtkPolyDataMapper.h>
#include <vtkProperty.h>
#include <vtkRenderStepsPass.h>
#include <vtkRenderer.h>
#include <vtkSmartPointer.h>
#include <vtkSphereSource.h>
#include <vtkTextureObject.h>
#include <vtkUnsignedCharArray.h>

#include <GL/gl.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <map>
#include <queue>
#include <thread>

#include "core/io/octree.h"
#include "ui/frame_budget.h"

namespace stationreg::ui {
namespace {

template <class T>
using Ptr = vtkSmartPointer<T>;
template <class T>
Ptr<T> New() {
  return Ptr<T>::New();
}

using Clock = std::chrono::steady_clock;

Ptr<vtkMatrix4x4> ToVtk(const Mat4& m) {
  auto v = New<vtkMatrix4x4>();
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) v->SetElement(r, c, m(r, c));
  return v;
}

// n points as one poly-vertex cell, cheap to build for millions of points; position(i) gives the i-th.
template <typename PositionOf>
Ptr<vtkPolyData> VertexPolyData(vtkIdType n, PositionOf position) {
  auto pts = New<vtkPoints>();
  pts->SetDataTypeToFloat();
  pts->SetNumberOfPoints(n);
  auto* raw = static_cast<float*>(pts->GetVoidPointer(0));
  for (vtkIdType i = 0; i < n; ++i) {
    const Eigen::Vector3f p = position(i);
    raw[3 * i] = p.x();
    raw[3 * i + 1] = p.y();
    raw[3 * i + 2] = p.z();
  }
  auto offsets = New<vtkIdTypeArray>();
  offsets->SetNumberOfValues(2);
  offsets->SetValue(0, 0);
  offsets->SetValue(1, n);
  auto conn = New<vtkIdTypeArray>();
  conn->SetNumberOfValues(n);
  vtkIdType* c = conn->GetPointer(0);
  for (vtkIdType i = 0; i < n; ++i) c[i] = i;
  auto verts = New<vtkCellArray>();
  verts->SetData(offsets, conn);
  auto pd = New<vtkPolyData>();
  pd->SetPoints(pts);
  if (n > 0) pd->SetVerts(verts);
  return pd;
}

// A cloud's points, or those of `subset`.
Ptr<vtkPolyData> PointsPolyData(const std::vector<Eigen::Vector3f>& pos, const std::vector<uint32_t>* subset) {
  const vtkIdType n = subset ? vtkIdType(subset->size()) : vtkIdType(pos.size());
  return VertexPolyData(n, [&](vtkIdType i) { return pos[subset ? (*subset)[i] : size_t(i)]; });
}

// A drawn octree node: its points (shared with the loader) and their draw buffers.
struct NodeActor {
  OctreeLoader::Points points;
  Ptr<vtkPolyData> data;
  Ptr<vtkActor> actor;
  uint64_t last_used = 0;
  bool wanted = false;
};

Ptr<vtkPolyData> NodePolyData(const std::vector<OctreePoint>& pts) {
  return VertexPolyData(vtkIdType(pts.size()), [&](vtkIdType i) {
    const OctreePoint& p = pts[size_t(i)];
    return Eigen::Vector3f(p.x, p.y, p.z);
  });
}

struct StationActors {
  // What the colour modes need, compact: photo colour, quantised intensity, plane id per point.
  std::vector<Eigen::Vector3f> positions;
  std::vector<Rgb> photo;
  std::vector<uint8_t> intensity;       // empty when the cloud has none
  std::vector<int16_t> plane_of_point;  // -1 = none
  std::array<unsigned char, 3> station_colour{200, 200, 200};
  std::optional<ColourMode> own_mode;                          // overrides the view's mode
  std::vector<std::array<unsigned char, 3>> override_colours;  // overrides every mode when not empty
  std::vector<Plane> planes;
  std::vector<PlaneStyle> plane_styles;
  std::vector<uint32_t> lod_subset;
  Ptr<vtkPolyData> full, lod;
  Ptr<vtkActor> full_actor, lod_actor, plane_actor, outline_actor, normal_actor;
  bool visible = true;
  Mat4 pose = Mat4::Identity();
  // Drawn from an octree (then `positions` is empty).
  std::shared_ptr<OctreeFile> octree;
  int tree_id = -1;
  std::vector<Eigen::Vector3f> root_sample;                  // the root node's points (framing the view)
  std::vector<std::pair<uint32_t, int16_t>> plane_of_index;  // sorted by point index
  std::map<int, NodeActor> nodes;
  size_t Points() const { return octree ? octree->points() : positions.size(); }
  int PlaneOf(uint32_t index) const {
    auto it = std::lower_bound(plane_of_index.begin(), plane_of_index.end(), std::make_pair(index, int16_t(-32768)));
    return it != plane_of_index.end() && it->first == index ? it->second : -1;
  }
};

// The moving budget's floor: a sixteenth of the configured budget's points (their spacing on a surface
// four times as wide).
size_t FrameFloor(size_t budget) { return std::max<size_t>(budget / 16, 1000); }
FrameBudget DefaultFrameBudget(size_t budget) {
  FrameBudget b;
  b.SetLimits(FrameFloor(budget), budget);
  return b;
}

}  // namespace

struct Scene::Impl {
  Ptr<vtkGenericOpenGLRenderWindow> window;
  Ptr<vtkOpenGLRenderer> renderer;
  Ptr<vtkGenericRenderWindowInteractor> interactor;
  Ptr<vtkInteractorStyleTrackballCamera> style;
  Ptr<vtkEDLShading> edl_pass;
  Ptr<vtkRenderStepsPass> basic_pass;
  std::map<int, StationActors> stations;
  Ptr<vtkActor> corr_actor, highlight_actor, highlight_points_actor, corner_actor;
  Ptr<vtkActor> change_lines_actor, change_points_actor;
  ColourMode mode = ColourMode::kPhoto;
  bool planes_visible = false, normals_visible = false;
  double point_size = 2.0;
  bool edl = false, lod = true;
  size_t lod_budget = 300000;
  // The moving budget from the frame times measured, and the step of it in use (the in-memory
  // stations' subsamples are built for subset_budget).
  FrameBudget frame_budget = DefaultFrameBudget(300000);
  size_t moving_level = 300000, subset_budget = 300000;
  int w = 800, h = 600;
  bool dirty = true;
  bool interacting = false;
  vtkMTimeType camera_mtime_rendered = 0;
  Clock::time_point last_motion = Clock::now() - std::chrono::seconds(10);
  bool last_lod = false;
  double last_ms = 0;
  size_t last_points = 0;
  bool initialized = false;
  std::unique_ptr<OctreeLoader> loader;
  size_t rest_budget = 1000000, memory_budget = size_t(1) << 30, upload_budget = 150000;
  uint64_t octree_frame = 0;
  bool octree_pending = false;
  Scene::OctreeStats octree_stats;
  std::string octree_error_told;

  bool Moving() const { return interacting || (Clock::now() - last_motion) < std::chrono::milliseconds(250); }
  size_t Total() const {
    size_t n = 0;
    for (const auto& [i, s] : stations)
      if (s.visible) n += s.Points();
    return n;
  }
  bool HasOctrees() const {
    for (const auto& [i, s] : stations)
      if (s.octree) return true;
    return false;
  }

  // The colour of point i of the station's cloud (photo colour, intensity and plane given).
  void PointColour(const StationActors& s, size_t i, const uint8_t* photo, uint8_t intens, int plane,
                   unsigned char* o) const {
    if (!s.override_colours.empty() && i < s.override_colours.size()) {
      const auto& c = s.override_colours[i];
      o[0] = c[0];
      o[1] = c[1];
      o[2] = c[2];
      return;
    }
    switch (s.own_mode.value_or(mode)) {
      case ColourMode::kPhoto:
        o[0] = photo[0];
        o[1] = photo[1];
        o[2] = photo[2];
        break;
      case ColourMode::kStation:
        o[0] = s.station_colour[0];
        o[1] = s.station_colour[1];
        o[2] = s.station_colour[2];
        break;
      case ColourMode::kIntensity: o[0] = o[1] = o[2] = intens; break;
      case ColourMode::kPlane: {
        if (plane < 0) {
          o[0] = o[1] = o[2] = 90;
        } else {
          const auto c = PaletteColour(s.planes[plane].id);
          o[0] = c[0];
          o[1] = c[1];
          o[2] = c[2];
        }
        break;
      }
    }
  }

  Ptr<vtkUnsignedCharArray> NodeColours(const StationActors& s, const std::vector<OctreePoint>& pts) const {
    auto a = New<vtkUnsignedCharArray>();
    a->SetName("colour");
    a->SetNumberOfComponents(3);
    a->SetNumberOfTuples(vtkIdType(pts.size()));
    unsigned char* out = a->GetPointer(0);
    const bool planes_needed = s.own_mode.value_or(mode) == ColourMode::kPlane && s.override_colours.empty();
    for (size_t k = 0; k < pts.size(); ++k) {
      const OctreePoint& p = pts[k];
      const int plane = planes_needed ? s.PlaneOf(p.index) : -1;
      PointColour(s, p.index, &p.r, p.intensity, plane, out + 3 * k);
    }
    return a;
  }

  Ptr<vtkUnsignedCharArray> Colours(const StationActors& s, const std::vector<uint32_t>* subset) const {
    const size_t n = subset ? subset->size() : s.positions.size();
    auto a = New<vtkUnsignedCharArray>();
    a->SetName("colour");
    a->SetNumberOfComponents(3);
    a->SetNumberOfTuples(vtkIdType(n));
    unsigned char* out = a->GetPointer(0);
    const bool planes_needed = s.own_mode.value_or(mode) == ColourMode::kPlane && s.override_colours.empty();
    static const uint8_t kGrey[3] = {128, 128, 128};
    for (size_t k = 0; k < n; ++k) {
      const size_t i = subset ? (*subset)[k] : k;
      const uint8_t* photo = i < s.photo.size() ? s.photo[i].data() : kGrey;
      const uint8_t intens = s.intensity.empty() ? 150 : s.intensity[i];
      PointColour(s, i, photo, intens, planes_needed ? s.plane_of_point[i] : -1, out + 3 * k);
    }
    return a;
  }

  void Recolour(StationActors& s) {
    for (auto& [k, n] : s.nodes) {
      n.data->GetPointData()->SetScalars(NodeColours(s, *n.points));
      n.data->Modified();
    }
    s.full->GetPointData()->SetScalars(Colours(s, nullptr));
    s.lod->GetPointData()->SetScalars(Colours(s, &s.lod_subset));
    s.full->Modified();
    s.lod->Modified();
  }

  // The budget for the next moving frame: the frame budget's in steps of a quarter octave below the
  // configured one. A step down is taken at once, a step up only when the frame budget is two steps
  // above the step in use, so the in-memory subsamples are rebuilt seldom.
  size_t MovingLevel() const {
    static const double kStep = std::pow(2.0, 0.25);
    const size_t want = frame_budget.Budget();
    if (want >= lod_budget) return lod_budget;
    const size_t cur = std::min(moving_level, lod_budget);
    if (cur <= want && double(want) < double(cur) * kStep * kStep) return cur;
    double level = double(lod_budget);
    while (level > double(want) * (1 + 1e-9)) level /= kStep;
    return std::max(size_t(std::lround(level)), frame_budget.floor());
  }
  bool HasInMemory() const {
    for (const auto& [i, s] : stations)
      if (!s.octree) return true;
    return false;
  }

  void RebuildLodSubsets() {
    const size_t total = Total();
    for (auto& [i, s] : stations) {
      const size_t n = s.positions.size();
      size_t want = n;
      if (total > subset_budget && total > 0) want = std::max<size_t>(1, size_t(double(subset_budget) * n / total));
      std::vector<uint32_t> sub;
      if (want >= n) {
        sub.resize(n);
        for (size_t k = 0; k < n; ++k) sub[k] = uint32_t(k);
      } else {
        // Even stride with a fractional step: deterministic and spread over the whole cloud.
        const double step = double(n) / double(want);
        sub.reserve(want);
        for (size_t k = 0; k < want; ++k) sub.push_back(uint32_t(std::min<double>(n - 1, std::floor(k * step))));
      }
      if (sub == s.lod_subset && s.lod) continue;
      s.lod_subset = std::move(sub);
      s.lod = PointsPolyData(s.positions, &s.lod_subset);
      s.lod->GetPointData()->SetScalars(Colours(s, &s.lod_subset));
      vtkPolyDataMapper::SafeDownCast(s.lod_actor->GetMapper())->SetInputData(s.lod);
    }
  }

  // The box holding the 2nd to 98th percentile of the visible points along each world axis (from an
  // even subsample), padded by 5 %; false when no point is visible.
  bool RobustBounds(double b[6]) const {
    std::array<std::vector<double>, 3> v;
    const size_t total = Total();
    if (total == 0) return false;
    const size_t stride = std::max<size_t>(1, total / 200000);
    for (const auto& [i, s] : stations) {
      if (!s.visible) continue;
      const auto& pos = s.octree ? s.root_sample : s.positions;
      for (size_t k = 0; k < pos.size(); k += s.octree ? 1 : stride) {
        if (!pos[k].allFinite()) continue;
        const Eigen::Vector3d w = (s.pose * pos[k].cast<double>().homogeneous()).head<3>();
        for (int a = 0; a < 3; ++a) v[a].push_back(w[a]);
      }
    }
    if (v[0].empty()) return false;
    for (int a = 0; a < 3; ++a) {
      auto& x = v[a];
      const size_t lo = x.size() / 50, hi = x.size() - 1 - x.size() / 50;
      std::nth_element(x.begin(), x.begin() + lo, x.end());
      const double l = x[lo];
      std::nth_element(x.begin(), x.begin() + hi, x.end());
      const double h = x[hi];
      const double pad = 0.05 * (h - l) + 1e-3;
      b[2 * a] = l - pad;
      b[2 * a + 1] = h + pad;
    }
    return true;
  }

  Ptr<vtkActor> PointActor(vtkPolyData* pd) {
    auto mapper = New<vtkPolyDataMapper>();
    mapper->SetInputData(pd);
    mapper->SetColorModeToDirectScalars();
    mapper->ScalarVisibilityOn();
    mapper->SetScalarModeToUsePointData();
    auto actor = New<vtkActor>();
    actor->SetMapper(mapper);
    actor->GetProperty()->SetPointSize(float(point_size));
    actor->GetProperty()->SetRepresentationToPoints();
    actor->GetProperty()->LightingOff();
    return actor;
  }

  void BuildPlaneActors(StationActors& s) {
    for (auto* a : {s.plane_actor.Get(), s.outline_actor.Get(), s.normal_actor.Get()})
      if (a) renderer->RemoveActor(a);
    // Polygons (translucent), outlines (opaque) and normals, all in the station frame.
    auto pts = New<vtkPoints>();
    auto polys = New<vtkCellArray>();
    auto lines = New<vtkCellArray>();
    auto poly_colours = New<vtkUnsignedCharArray>();
    poly_colours->SetNumberOfComponents(4);
    auto line_colours = New<vtkUnsignedCharArray>();
    line_colours->SetNumberOfComponents(3);
    auto npts = New<vtkPoints>();
    auto nlines = New<vtkCellArray>();
    for (size_t k = 0; k < s.planes.size(); ++k) {
      const Plane& p = s.planes[k];
      const PlaneStyle st = k < s.plane_styles.size() ? s.plane_styles[k] : PlaneStyle{};
      if (!st.visible || p.outline.size() < 3) continue;
      std::vector<vtkIdType> ids;
      for (const auto& q : p.outline) ids.push_back(pts->InsertNextPoint(q.x(), q.y(), q.z()));
      polys->InsertNextCell(vtkIdType(ids.size()), ids.data());
      const unsigned char rgba[4] = {st.colour[0], st.colour[1], st.colour[2],
                                     (unsigned char)std::clamp(st.opacity * 255.0, 0.0, 255.0)};
      poly_colours->InsertNextTypedTuple(rgba);
      ids.push_back(ids.front());
      lines->InsertNextCell(vtkIdType(ids.size()), ids.data());
      line_colours->InsertNextTypedTuple(st.colour.data());
      const vtkIdType a = npts->InsertNextPoint(p.centroid.x(), p.centroid.y(), p.centroid.z());
      const Eigen::Vector3d tip = p.centroid + 0.6 * p.normal;
      const vtkIdType b = npts->InsertNextPoint(tip.x(), tip.y(), tip.z());
      const vtkIdType seg[2] = {a, b};
      nlines->InsertNextCell(2, seg);
    }
    auto make = [&](vtkPoints* p, vtkCellArray* cells, bool is_poly, vtkUnsignedCharArray* colours) {
      auto pd = New<vtkPolyData>();
      pd->SetPoints(p);
      if (is_poly) pd->SetPolys(cells);
      else pd->SetLines(cells);
      if (colours) pd->GetCellData()->SetScalars(colours);
      auto m = New<vtkPolyDataMapper>();
      m->SetInputData(pd);
      m->SetColorModeToDirectScalars();
      m->SetScalarModeToUseCellData();
      m->SetScalarVisibility(colours != nullptr);
      auto actor = New<vtkActor>();
      actor->SetMapper(m);
      actor->GetProperty()->LightingOff();
      return actor;
    };
    s.plane_actor = make(pts, polys, true, poly_colours);
    s.plane_actor->ForceTranslucentOn();
    s.outline_actor = make(pts, lines, false, line_colours);
    s.outline_actor->GetProperty()->SetLineWidth(2.0f);
    s.normal_actor = make(npts, nlines, false, nullptr);
    s.normal_actor->GetProperty()->SetColor(1.0, 1.0, 0.2);
    s.normal_actor->GetProperty()->SetLineWidth(2.0f);
    for (auto* a : {s.plane_actor.Get(), s.outline_actor.Get(), s.normal_actor.Get()}) {
      a->SetUserMatrix(ToVtk(s.pose));
      renderer->AddActor(a);
    }
    UpdateVisibility(s);
  }

  void UpdateVisibility(StationActors& s) {
    const bool use_lod = last_lod;
    s.full_actor->SetVisibility(s.visible && !use_lod);
    s.lod_actor->SetVisibility(s.visible && use_lod);
    if (s.plane_actor) {
      s.plane_actor->SetVisibility(s.visible && planes_visible);
      s.outline_actor->SetVisibility(s.visible && planes_visible);
      s.normal_actor->SetVisibility(s.visible && planes_visible && normals_visible);
    }
  }

  OctreeCamera Camera() const {
    vtkCamera* cam = renderer->GetActiveCamera();
    vtkMatrix4x4* vp = cam->GetCompositeProjectionTransformMatrix(double(w) / double(h), -1, 1);
    OctreeCamera c;
    for (int r = 0; r < 4; ++r)
      for (int k = 0; k < 4; ++k) c.clip_from_world(r, k) = vp->GetElement(r, k);
    double p[3];
    cam->GetPosition(p);
    c.eye = Vec3(p[0], p[1], p[2]);
    c.pixels_per_radian = 0.5 * h / std::tan(0.5 * cam->GetViewAngle() * M_PI / 180.0);
    return c;
  }

  // The clipping range over what is drawn and every octree's whole cube (nodes not drawn yet included).
  void ResetClipping() const {
    if (!HasOctrees()) {
      renderer->ResetCameraClippingRange();
      return;
    }
    double b[6];
    renderer->ComputeVisiblePropBounds(b);
    for (const auto& [i, s] : stations) {
      if (!s.octree || !s.visible || s.octree->nodes().empty()) continue;
      const OctreeNode& n = s.octree->nodes()[0];
      for (int c = 0; c < 8; ++c) {
        const Eigen::Vector3d p((c & 1) ? n.lo.x() + n.size : n.lo.x(), (c & 2) ? n.lo.y() + n.size : n.lo.y(),
                                (c & 4) ? n.lo.z() + n.size : n.lo.z());
        const Vec3 wp = (s.pose * p.homogeneous()).head<3>();
        for (int a = 0; a < 3; ++a) {
          if (!(b[2 * a] <= b[2 * a + 1])) b[2 * a] = b[2 * a + 1] = wp[a];
          b[2 * a] = std::min(b[2 * a], wp[a]);
          b[2 * a + 1] = std::max(b[2 * a + 1], wp[a]);
        }
      }
    }
    renderer->ResetCameraClippingRange(b);
  }

  void RemoveNodes(StationActors& s) {
    for (auto& [k, n] : s.nodes) renderer->RemoveActor(n.actor);
    s.nodes.clear();
    if (s.tree_id >= 0 && loader) loader->RemoveTree(s.tree_id);
    s.tree_id = -1;
  }

  // Chooses the octrees' nodes for the camera, asks the loader for them and turns those it has read
  // into draw buffers (within the upload budget). Returns whether what is drawn changed.
  bool UpdateOctrees(bool moving, size_t moving_budget) {
    octree_pending = false;
    if (!HasOctrees() || !loader) return false;
    ++octree_frame;
    const OctreeCamera cam = Camera();
    std::vector<OctreeInView> trees;
    std::vector<StationActors*> owner;
    for (auto& [i, s] : stations) {
      if (!s.octree || !s.visible) continue;
      trees.push_back({s.octree.get(), s.pose});
      owner.push_back(&s);
    }
    const size_t budget = (lod && moving) ? moving_budget : std::max(rest_budget, lod_budget);
    const auto t_select = Clock::now();
    const std::vector<SelectedNode> sel = SelectOctreeNodes(trees, cam, budget, std::max(1.0, point_size));
    const double select_ms = std::chrono::duration<double, std::milli>(Clock::now() - t_select).count();
    double upload_ms = 0;
    std::vector<SelectedNode> want = sel;
    for (auto& x : want) x.tree = owner[x.tree]->tree_id;
    loader->Want(want);
    for (auto& [i, s] : stations)
      for (auto& [k, n] : s.nodes) n.wanted = false;
    bool changed = false;
    size_t uploaded = 0;
    Scene::OctreeStats st;
    st.nodes_wanted = sel.size();
    size_t wanted_bytes = 0;
    for (const SelectedNode& x : sel) {
      StationActors& s = *owner[x.tree];
      wanted_bytes += s.octree->nodes()[x.node].count * sizeof(OctreePoint);
      auto it = s.nodes.find(x.node);
      if (it == s.nodes.end()) {
        OctreeLoader::Points pts = loader->Get(s.tree_id, x.node);
        // Beyond the memory budget, or damaged: the loader will not bring it, so nothing waits for it.
        if (!pts && (wanted_bytes > loader->budget() || loader->Failed(s.tree_id, x.node))) continue;
        // While the camera moves, a third of the uploads: the frame stays short.
        const size_t upload = moving ? std::max<size_t>(1, upload_budget / 3) : upload_budget;
        if (!pts || (uploaded > 0 && uploaded + pts->size() > upload)) {
          octree_pending = true;
          continue;
        }
        const auto t_upload = Clock::now();
        NodeActor na;
        na.points = pts;
        na.data = NodePolyData(*pts);
        na.data->GetPointData()->SetScalars(NodeColours(s, *pts));
        na.actor = PointActor(na.data);
        na.actor->SetUserMatrix(ToVtk(s.pose));
        renderer->AddActor(na.actor);
        uploaded += pts->size();
        it = s.nodes.emplace(x.node, std::move(na)).first;
        upload_ms += std::chrono::duration<double, std::milli>(Clock::now() - t_upload).count();
        changed = true;
      }
      it->second.wanted = true;
      it->second.last_used = octree_frame;
      ++st.nodes_drawn;
      st.points_drawn += it->second.points->size();
    }
    // Draw buffers not wanted now stay for a while (the camera often comes back), within the budgets.
    size_t held = 0;
    std::vector<std::tuple<uint64_t, StationActors*, int>> idle;
    for (auto& [i, s] : stations) {
      for (auto& [k, n] : s.nodes) {
        const bool vis = s.visible && n.wanted;
        if (bool(n.actor->GetVisibility()) != vis) {
          n.actor->SetVisibility(vis);
          changed = true;
        }
        held += n.points->size();
        if (!n.wanted) idle.emplace_back(n.last_used, &s, k);
      }
    }
    std::sort(idle.begin(), idle.end(), [](const auto& a, const auto& b) {
      return std::get<0>(a) != std::get<0>(b) ? std::get<0>(a) < std::get<0>(b) : std::get<2>(a) < std::get<2>(b);
    });
    const size_t keep = budget + rest_budget;
    for (auto& [t, s, k] : idle) {
      if (held <= keep) break;
      NodeActor& n = s->nodes.at(k);
      held -= n.points->size();
      renderer->RemoveActor(n.actor);
      s->nodes.erase(k);
    }
    // Points in draw buffers: position, colour and vertex id here, position and colour again in the
    // renderer's buffers.
    st.resident_bytes = loader->resident_bytes() + held * (12 + 3 + 8 + 16);
    st.select_ms = select_ms;
    st.upload_ms = upload_ms;
    octree_stats = st;
    return changed;
  }

  Ptr<vtkActor> LineActor(const std::vector<Vec3>& a, const std::vector<Vec3>& b, const std::vector<bool>* inlier,
                          const double rgb[3], float width) {
    auto pts = New<vtkPoints>();
    auto lines = New<vtkCellArray>();
    auto colours = New<vtkUnsignedCharArray>();
    colours->SetNumberOfComponents(3);
    for (size_t i = 0; i < a.size() && i < b.size(); ++i) {
      const vtkIdType seg[2] = {pts->InsertNextPoint(a[i].data()), pts->InsertNextPoint(b[i].data())};
      lines->InsertNextCell(2, seg);
      const bool in = inlier && i < inlier->size() && (*inlier)[i];
      const unsigned char c[3] = {(unsigned char)(in ? 40 : 230), (unsigned char)(in ? 220 : 50),
                                  (unsigned char)(in ? 60 : 40)};
      colours->InsertNextTypedTuple(c);
    }
    auto pd = New<vtkPolyData>();
    pd->SetPoints(pts);
    pd->SetLines(lines);
    if (inlier) pd->GetCellData()->SetScalars(colours);
    auto m = New<vtkPolyDataMapper>();
    m->SetInputData(pd);
    m->SetColorModeToDirectScalars();
    m->SetScalarModeToUseCellData();
    m->SetScalarVisibility(inlier != nullptr);
    auto actor = New<vtkActor>();
    actor->SetMapper(m);
    actor->GetProperty()->SetColor(rgb[0], rgb[1], rgb[2]);
    actor->GetProperty()->SetLineWidth(width);
    actor->GetProperty()->LightingOff();
    return actor;
  }
};

Scene::Scene() : impl_(std::make_unique<Impl>()) {}

Scene::~Scene() {
  if (impl_ && impl_->initialized) {
    // The eye-dome pass owns textures on the window's context: free them while it is current.
    impl_->renderer->SetPass(nullptr);
    impl_->edl_pass->ReleaseGraphicsResources(impl_->window);
    impl_->renderer->RemoveAllViewProps();
    impl_->window->Finalize();
  }
}

void Scene::Initialize(int width, int height) {
  auto& d = *impl_;
  d.w = std::max(width, 16);
  d.h = std::max(height, 16);
  d.window = New<vtkGenericOpenGLRenderWindow>();
  d.window->SetOwnContext(false);
  d.window->SetIsCurrent(true);
  d.window->SetReadyForRendering(true);
  d.window->SetMapped(1);
  d.window->SetFrameBlitModeToNoBlit();
  d.window->SetSwapBuffers(true);  // Frame() then copies the render into the display framebuffer; GLFW swaps
  d.window->SetMultiSamples(0);
  d.window->SetSize(d.w, d.h);
  d.renderer = New<vtkOpenGLRenderer>();
  d.renderer->SetBackground(0.11, 0.12, 0.14);
  d.renderer->SetBackground2(0.28, 0.30, 0.34);
  d.renderer->GradientBackgroundOn();
  d.renderer->SetBackgroundAlpha(1.0);
  d.window->AddRenderer(d.renderer);
  d.interactor = New<vtkGenericRenderWindowInteractor>();
  d.interactor->SetRenderWindow(d.window);
  d.interactor->EnableRenderOff();
  d.style = New<vtkInteractorStyleTrackballCamera>();
  d.interactor->SetInteractorStyle(d.style);
  d.interactor->UpdateSize(d.w, d.h);
  d.basic_pass = New<vtkRenderStepsPass>();
  d.edl_pass = New<vtkEDLShading>();
  d.edl_pass->SetDelegatePass(d.basic_pass);

  const double yellow[3] = {1.0, 0.9, 0.1};
  d.highlight_actor = d.LineActor({}, {}, nullptr, yellow, 4.0f);
  d.highlight_actor->VisibilityOff();
  d.renderer->AddActor(d.highlight_actor);
  d.highlight_points_actor = New<vtkActor>();
  d.corner_actor = New<vtkActor>();
  {
    auto sphere = New<vtkSphereSource>();
    sphere->SetRadius(0.12);
    sphere->SetThetaResolution(16);
    sphere->SetPhiResolution(12);
    auto m = New<vtkPolyDataMapper>();
    m->SetInputConnection(sphere->GetOutputPort());
    d.corner_actor->SetMapper(m);
    d.corner_actor->GetProperty()->SetColor(1.0, 0.1, 0.6);
    d.corner_actor->VisibilityOff();
    d.renderer->AddActor(d.corner_actor);
  }
  d.initialized = true;
  d.dirty = true;
}

void Scene::Resize(int width, int height) {
  auto& d = *impl_;
  width = std::max(width, 16);
  height = std::max(height, 16);
  if (width == d.w && height == d.h) return;
  d.w = width;
  d.h = height;
  d.window->SetSize(d.w, d.h);
  d.interactor->UpdateSize(d.w, d.h);
  d.dirty = true;
}

int Scene::width() const { return impl_->w; }
int Scene::height() const { return impl_->h; }

void Scene::ClearStations() {
  auto& d = *impl_;
  for (auto& [i, s] : d.stations) {
    for (auto* a :
         {s.full_actor.Get(), s.lod_actor.Get(), s.plane_actor.Get(), s.outline_actor.Get(), s.normal_actor.Get()})
      if (a) d.renderer->RemoveActor(a);
    d.RemoveNodes(s);
  }
  d.stations.clear();
  d.frame_budget.Reset();  // another project: its own cost per point
  d.dirty = true;
}

void Scene::RemoveStation(int index) {
  auto& d = *impl_;
  auto it = d.stations.find(index);
  if (it == d.stations.end()) return;
  for (auto* a : {it->second.full_actor.Get(), it->second.lod_actor.Get(), it->second.plane_actor.Get(),
                  it->second.outline_actor.Get(), it->second.normal_actor.Get()})
    if (a) d.renderer->RemoveActor(a);
  d.RemoveNodes(it->second);
  d.stations.erase(it);
  d.RebuildLodSubsets();
  d.dirty = true;
}

void Scene::SetStation(int index, const Cloud& cloud, const std::vector<Plane>& planes, int colour_index) {
  auto& d = *impl_;
  RemoveStation(index);
  StationActors& s = d.stations[index];
  s.positions = cloud.positions;
  const size_t n = cloud.size();
  s.photo.assign(n, Rgb{150, 150, 150});
  if (cloud.HasColors()) s.photo = cloud.colors;
  if (cloud.HasIntensity()) {
    // Robust range (2nd to 98th percentile) so a few bright returns do not grey out the rest.
    std::vector<float> sorted = cloud.intensity;
    const size_t lo_i = n / 50, hi_i = n - 1 - n / 50;
    std::nth_element(sorted.begin(), sorted.begin() + lo_i, sorted.end());
    const float lo = sorted[lo_i];
    std::nth_element(sorted.begin(), sorted.begin() + hi_i, sorted.end());
    const float hi = std::max(sorted[hi_i], lo + 1e-6f);
    s.intensity.resize(n);
    for (size_t i = 0; i < n; ++i)
      s.intensity[i] = uint8_t(std::clamp((cloud.intensity[i] - lo) / (hi - lo), 0.0f, 1.0f) * 235 + 20);
  }
  s.planes = planes;
  s.plane_of_point.assign(n, -1);
  for (size_t k = 0; k < planes.size(); ++k)
    for (uint32_t i : planes[k].inliers)
      if (i < n) s.plane_of_point[i] = int16_t(k);
  s.station_colour = StationColour(colour_index);
  s.full = PointsPolyData(s.positions, nullptr);
  s.full->GetPointData()->SetScalars(d.Colours(s, nullptr));
  s.full_actor = d.PointActor(s.full);
  s.lod = New<vtkPolyData>();
  s.lod_actor = d.PointActor(s.lod);
  s.full_actor->SetUserMatrix(ToVtk(s.pose));
  s.lod_actor->SetUserMatrix(ToVtk(s.pose));
  d.renderer->AddActor(s.full_actor);
  d.renderer->AddActor(s.lod_actor);
  s.lod_subset.clear();
  s.lod = nullptr;
  d.RebuildLodSubsets();
  d.BuildPlaneActors(s);
  d.dirty = true;
}

void Scene::SetStationOctree(int index, std::shared_ptr<OctreeFile> octree, const std::vector<Plane>& planes,
                             int colour_index) {
  auto& d = *impl_;
  RemoveStation(index);
  if (!octree) return;
  if (!d.loader) d.loader = std::make_unique<OctreeLoader>(d.memory_budget);
  StationActors& s = d.stations[index];
  s.octree = std::move(octree);
  s.tree_id = d.loader->AddTree(s.octree);
  // The root node is an even sample of the whole cloud: it frames the view.
  if (auto root = d.loader->Fetch(s.tree_id, 0)) {
    s.root_sample.reserve(root->size());
    for (const OctreePoint& p : *root) s.root_sample.emplace_back(p.x, p.y, p.z);
  }
  s.planes = planes;
  for (size_t k = 0; k < planes.size(); ++k)
    for (uint32_t i : planes[k].inliers) s.plane_of_index.emplace_back(i, int16_t(k));
  std::sort(s.plane_of_index.begin(), s.plane_of_index.end());
  s.station_colour = StationColour(colour_index);
  s.full = New<vtkPolyData>();
  s.full_actor = d.PointActor(s.full);
  s.lod = New<vtkPolyData>();
  s.lod_actor = d.PointActor(s.lod);
  s.full_actor->SetUserMatrix(ToVtk(s.pose));
  s.lod_actor->SetUserMatrix(ToVtk(s.pose));
  d.renderer->AddActor(s.full_actor);
  d.renderer->AddActor(s.lod_actor);
  d.RebuildLodSubsets();
  d.BuildPlaneActors(s);
  d.dirty = true;
}

void Scene::SetRestBudget(size_t points) {
  impl_->rest_budget = std::max<size_t>(points, 1000);
  impl_->dirty = true;
}

void Scene::SetMemoryBudget(size_t bytes) {
  impl_->memory_budget = bytes;
  if (impl_->loader) impl_->loader->SetBudget(bytes);
  impl_->dirty = true;
}

void Scene::SetUploadBudget(size_t points_per_frame) { impl_->upload_budget = std::max<size_t>(points_per_frame, 1); }

Scene::OctreeStats Scene::octree_stats() const { return impl_->octree_stats; }

std::string Scene::TakeOctreeError() {
  auto& d = *impl_;
  if (!d.loader) return "";
  const std::string e = d.loader->error();
  if (e.empty() || e == d.octree_error_told) return "";
  d.octree_error_told = e;
  // Never trusted again: the file goes, and the next opening builds it anew.
  for (const auto& [i, s] : d.stations) {
    if (!s.octree || e.find(s.octree->path()) != 0) continue;
    std::error_code ec;
    std::filesystem::remove(s.octree->path(), ec);
  }
  return e;
}

void Scene::SetPlanes(int index, const std::vector<Plane>& planes) {
  auto& d = *impl_;
  auto it = d.stations.find(index);
  if (it == d.stations.end()) return;
  StationActors& s = it->second;
  s.planes = planes;
  const size_t n = s.positions.size();
  if (s.octree) {
    s.plane_of_index.clear();
    for (size_t k = 0; k < planes.size(); ++k)
      for (uint32_t i : planes[k].inliers) s.plane_of_index.emplace_back(i, int16_t(k));
    std::sort(s.plane_of_index.begin(), s.plane_of_index.end());
  }
  s.plane_of_point.assign(n, -1);
  for (size_t k = 0; k < planes.size(); ++k)
    for (uint32_t i : planes[k].inliers)
      if (i < n) s.plane_of_point[i] = int16_t(k);
  if (d.mode == ColourMode::kPlane) d.Recolour(s);
  d.BuildPlaneActors(s);
  d.dirty = true;
}

Scene::Pick Scene::PickPoint(double x, double y, double radius_px, const std::vector<int>& only) const {
  const auto& d = *impl_;
  Pick none;
  if (!d.initialized || d.w <= 0 || d.h <= 0) return none;
  vtkCamera* cam = d.renderer->GetActiveCamera();
  d.ResetClipping();
  vtkMatrix4x4* vp = cam->GetCompositeProjectionTransformMatrix(double(d.w) / double(d.h), -1, 1);
  Eigen::Matrix4d P;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) P(r, c) = vp->GetElement(r, c);
  // The points drawn under the cursor (their square covers it) win, front-most first; else the
  // point nearest the cursor within the radius. Ties keep the earlier point, so the answer does not
  // depend on how the search is split over threads.
  const double cover = std::max(1.0, 0.5 * d.point_size + 0.5);
  const double r2 = radius_px * radius_px;
  struct Best {
    bool found = false, covered = false;
    double depth = 2, d2 = 0;
    int station = -1;
    size_t point = 0;
    Eigen::Vector3f local = Eigen::Vector3f::Zero();
    // Whether a candidate beats this one.
    bool Beaten(bool under, double depth_c, double d2_c) const {
      if (!found) return true;
      if (covered != under) return under;
      return under ? depth_c < depth : d2_c < d2;
    }
  };
  auto scan = [&](int station, const StationActors& s, const Eigen::Matrix4f& M, size_t b, size_t e, Best* best) {
    for (size_t i = b; i < e; ++i) {
      const Eigen::Vector4f c = M * s.positions[i].homogeneous();
      if (!(c.w() > 0)) continue;
      const float iw = 1.0f / c.w();
      const double depth = c.z() * iw;
      if (depth < -1 || depth > 1) continue;
      const double px = (c.x() * iw + 1.0) * 0.5 * d.w, py = (1.0 - c.y() * iw) * 0.5 * d.h;
      const double dx = px - x, dy = py - y, dd = dx * dx + dy * dy;
      if (dd > r2) continue;
      const bool under = std::abs(dx) <= cover && std::abs(dy) <= cover;
      if (!best->Beaten(under, depth, dd)) continue;
      *best = Best{true, under, depth, dd, station, i, s.positions[i]};
    }
  };
  Best best;
  const unsigned hc = std::max(1u, std::min(8u, std::thread::hardware_concurrency()));
  for (const auto& [index, s] : d.stations) {
    if (!s.visible || s.positions.empty()) continue;
    if (!only.empty() && std::find(only.begin(), only.end(), index) == only.end()) continue;
    const Eigen::Matrix4f M = (P * s.pose).cast<float>();
    const size_t n = s.positions.size();
    const size_t chunks = n < 200000 ? 1 : hc;
    std::vector<Best> part(chunks);
    std::vector<std::thread> pool;
    const size_t step = (n + chunks - 1) / chunks;
    for (size_t t = 1; t < chunks; ++t)
      pool.emplace_back([&, t] { scan(index, s, M, std::min(n, t * step), std::min(n, (t + 1) * step), &part[t]); });
    scan(index, s, M, 0, std::min(n, step), &part[0]);
    for (auto& th : pool) th.join();
    for (const Best& b : part)
      if (b.found && best.Beaten(b.covered, b.depth, b.d2)) best = b;
  }
  // Octrees: every node whose cube covers the cursor on screen, front to back, at full resolution (the
  // nodes read from the file when not in memory), until no nearer point can be under the cursor.
  for (const auto& [index, s] : d.stations) {
    if (!s.visible || !s.octree || !d.loader) continue;
    if (!only.empty() && std::find(only.begin(), only.end(), index) == only.end()) continue;
    const Eigen::Matrix4f M = (P * s.pose).cast<float>();
    const auto& nodes = s.octree->nodes();
    struct Cand {
      double near;
      int node;
      bool operator<(const Cand& o) const { return near != o.near ? near > o.near : node > o.node; }
    };
    std::priority_queue<Cand> queue;
    auto consider = [&](int k) {
      const OctreeNode& n = nodes[k];
      double x0 = 1e300, x1 = -1e300, y0 = 1e300, y1 = -1e300, near = 1e300;
      for (int c = 0; c < 8; ++c) {
        const Eigen::Vector4f q =
            M * Eigen::Vector4f((c & 1) ? n.lo.x() + n.size : n.lo.x(), (c & 2) ? n.lo.y() + n.size : n.lo.y(),
                                (c & 4) ? n.lo.z() + n.size : n.lo.z(), 1.0f);
        if (!(q.w() > 0)) {
          queue.push({-1.0, k});  // reaches behind the eye: cannot be ruled out
          return;
        }
        const double px = (q.x() / q.w() + 1.0) * 0.5 * d.w, py = (1.0 - q.y() / q.w()) * 0.5 * d.h;
        x0 = std::min(x0, px);
        x1 = std::max(x1, px);
        y0 = std::min(y0, py);
        y1 = std::max(y1, py);
        near = std::min(near, double(q.z() / q.w()));
      }
      if (x < x0 - radius_px || x > x1 + radius_px || y < y0 - radius_px || y > y1 + radius_px) return;
      queue.push({near, k});
    };
    consider(0);
    int read = 0;
    while (!queue.empty() && read < 96) {
      const Cand c = queue.top();
      queue.pop();
      if (best.found && best.covered && c.near > best.depth) break;  // all further nodes lie behind
      const OctreeLoader::Points pts = d.loader->Fetch(s.tree_id, c.node);
      ++read;
      if (pts) {
        for (const OctreePoint& p : *pts) {
          const Eigen::Vector3f v(p.x, p.y, p.z);
          const Eigen::Vector4f q = M * v.homogeneous();
          if (!(q.w() > 0)) continue;
          const float iw = 1.0f / q.w();
          const double depth = q.z() * iw;
          if (depth < -1 || depth > 1) continue;
          const double px = (q.x() * iw + 1.0) * 0.5 * d.w, py = (1.0 - q.y() * iw) * 0.5 * d.h;
          const double dx = px - x, dy = py - y, dd = dx * dx + dy * dy;
          if (dd > r2) continue;
          const bool under = std::abs(dx) <= cover && std::abs(dy) <= cover;
          if (!best.Beaten(under, depth, dd)) continue;
          best = Best{true, under, depth, dd, index, p.index, v};
        }
      }
      for (int k : nodes[c.node].children)
        if (k >= 0) consider(k);
    }
  }
  Pick pk;
  if (!best.found) return pk;
  const StationActors& s = d.stations.at(best.station);
  pk.station = best.station;
  pk.point = best.point;
  if (s.octree) pk.plane = s.PlaneOf(uint32_t(best.point));
  else pk.plane = s.plane_of_point.empty() ? -1 : s.plane_of_point[best.point];
  pk.world = (s.pose * best.local.cast<double>().homogeneous()).head<3>();
  pk.distance_px = std::sqrt(best.d2);
  return pk;
}

void Scene::SetPivot(const Vec3& world) {
  auto& d = *impl_;
  if (!d.initialized) return;
  vtkCamera* cam = d.renderer->GetActiveCamera();
  double f[3], p[3];
  cam->GetFocalPoint(f);
  cam->GetPosition(p);
  cam->SetFocalPoint(world.x(), world.y(), world.z());
  cam->SetPosition(p[0] + world.x() - f[0], p[1] + world.y() - f[1], p[2] + world.z() - f[2]);
  d.renderer->ResetCameraClippingRange();
  d.dirty = true;
}

void Scene::SetStationVisible(int index, bool visible) {
  auto& d = *impl_;
  auto it = d.stations.find(index);
  if (it == d.stations.end() || it->second.visible == visible) return;
  it->second.visible = visible;
  d.RebuildLodSubsets();
  d.UpdateVisibility(it->second);
  d.dirty = true;
}

void Scene::SetStationPose(int index, const Mat4& pose) {
  auto& d = *impl_;
  auto it = d.stations.find(index);
  if (it == d.stations.end()) return;
  if (it->second.pose.isApprox(pose, 1e-12) && it->second.full_actor->GetUserMatrix()) return;
  it->second.pose = pose;
  auto m = ToVtk(pose);
  for (auto* a : {it->second.full_actor.Get(), it->second.lod_actor.Get(), it->second.plane_actor.Get(),
                  it->second.outline_actor.Get(), it->second.normal_actor.Get()})
    if (a) a->SetUserMatrix(m);
  for (auto& [k, n] : it->second.nodes) n.actor->SetUserMatrix(m);
  d.dirty = true;
}

void Scene::SetColourMode(ColourMode mode) {
  auto& d = *impl_;
  if (mode == d.mode) return;
  d.mode = mode;
  for (auto& [i, s] : d.stations)
    if (!s.own_mode) d.Recolour(s);
  d.dirty = true;
}

void Scene::SetStationColourMode(int index, std::optional<ColourMode> mode) {
  auto& d = *impl_;
  auto it = d.stations.find(index);
  if (it == d.stations.end() || it->second.own_mode == mode) return;
  it->second.own_mode = mode;
  d.Recolour(it->second);
  d.dirty = true;
}

void Scene::SetStationColours(int index, std::vector<std::array<unsigned char, 3>> colours) {
  auto& d = *impl_;
  auto it = d.stations.find(index);
  if (it == d.stations.end()) return;
  if (!colours.empty() && colours.size() != it->second.Points()) return;  // not this cloud's
  if (colours.empty() && it->second.override_colours.empty()) return;
  it->second.override_colours = std::move(colours);
  d.Recolour(it->second);
  d.dirty = true;
}

void Scene::SetPlaneStyles(int index, const std::vector<PlaneStyle>& styles) {
  auto& d = *impl_;
  auto it = d.stations.find(index);
  if (it == d.stations.end()) return;
  it->second.plane_styles = styles;
  d.BuildPlaneActors(it->second);
  d.dirty = true;
}

void Scene::SetPlanesVisible(bool on) {
  auto& d = *impl_;
  if (d.planes_visible == on) return;
  d.planes_visible = on;
  for (auto& [i, s] : d.stations) d.UpdateVisibility(s);
  d.dirty = true;
}

void Scene::SetNormalsVisible(bool on) {
  auto& d = *impl_;
  if (d.normals_visible == on) return;
  d.normals_visible = on;
  for (auto& [i, s] : d.stations) d.UpdateVisibility(s);
  d.dirty = true;
}

void Scene::SetCorrespondences(const std::vector<Vec3>& a, const std::vector<Vec3>& b, const std::vector<bool>& inlier,
                               bool visible) {
  auto& d = *impl_;
  if (d.corr_actor) d.renderer->RemoveActor(d.corr_actor);
  const double white[3] = {1, 1, 1};
  d.corr_actor = d.LineActor(a, b, &inlier, white, 1.5f);
  d.corr_actor->SetVisibility(visible);
  d.renderer->AddActor(d.corr_actor);
  d.dirty = true;
}

void Scene::SetHighlight(bool on, const Vec3& a, const Vec3& b) {
  auto& d = *impl_;
  d.renderer->RemoveActor(d.highlight_actor);
  d.renderer->RemoveActor(d.highlight_points_actor);
  const double yellow[3] = {1.0, 0.9, 0.1};
  d.highlight_actor = d.LineActor({a}, {b}, nullptr, yellow, 5.0f);
  d.highlight_actor->SetVisibility(on);
  d.renderer->AddActor(d.highlight_actor);
  // The two end points, large, so the pair is found even when the line is short.
  auto pd = New<vtkPolyData>();
  auto pts = New<vtkPoints>();
  pts->InsertNextPoint(a.data());
  pts->InsertNextPoint(b.data());
  auto verts = New<vtkCellArray>();
  const vtkIdType ids[2] = {0, 1};
  verts->InsertNextCell(2, ids);
  pd->SetPoints(pts);
  pd->SetVerts(verts);
  auto m = New<vtkPolyDataMapper>();
  m->SetInputData(pd);
  d.highlight_points_actor = New<vtkActor>();
  d.highlight_points_actor->SetMapper(m);
  d.highlight_points_actor->GetProperty()->SetColor(1.0, 0.9, 0.1);
  d.highlight_points_actor->GetProperty()->SetPointSize(12.0f);
  d.highlight_points_actor->GetProperty()->LightingOff();
  d.highlight_points_actor->SetVisibility(on);
  d.renderer->AddActor(d.highlight_points_actor);
  d.dirty = true;
}

void Scene::SetCorner(bool on, const Vec3& world) {
  auto& d = *impl_;
  d.corner_actor->SetPosition(world.x(), world.y(), world.z());
  d.corner_actor->SetVisibility(on);
  d.dirty = true;
}

void Scene::SetChanges(const std::vector<Vec3>& a, const std::vector<Vec3>& b, const std::vector<bool>& selected,
                       const std::vector<Vec3>& points, const std::array<unsigned char, 3>& colour, bool visible) {
  auto& d = *impl_;
  if (!d.initialized) return;
  if (d.change_lines_actor) d.renderer->RemoveActor(d.change_lines_actor);
  if (d.change_points_actor) d.renderer->RemoveActor(d.change_points_actor);
  d.change_lines_actor = nullptr;
  d.change_points_actor = nullptr;
  d.dirty = true;
  if (a.empty() && points.empty()) return;
  {
    auto pts = New<vtkPoints>();
    auto lines = New<vtkCellArray>();
    auto colours = New<vtkUnsignedCharArray>();
    colours->SetNumberOfComponents(3);
    for (size_t i = 0; i < a.size() && i < b.size(); ++i) {
      const vtkIdType seg[2] = {pts->InsertNextPoint(a[i].data()), pts->InsertNextPoint(b[i].data())};
      lines->InsertNextCell(2, seg);
      const bool sel = i < selected.size() && selected[i];
      const unsigned char c[3] = {sel ? (unsigned char)255 : colour[0], sel ? (unsigned char)255 : colour[1],
                                  sel ? (unsigned char)255 : colour[2]};
      colours->InsertNextTypedTuple(c);
    }
    auto pd = New<vtkPolyData>();
    pd->SetPoints(pts);
    pd->SetLines(lines);
    pd->GetCellData()->SetScalars(colours);
    auto m = New<vtkPolyDataMapper>();
    m->SetInputData(pd);
    m->SetColorModeToDirectScalars();
    m->SetScalarModeToUseCellData();
    d.change_lines_actor = New<vtkActor>();
    d.change_lines_actor->SetMapper(m);
    d.change_lines_actor->GetProperty()->SetLineWidth(2.5f);
    d.change_lines_actor->GetProperty()->LightingOff();
    d.change_lines_actor->SetVisibility(visible);
    d.renderer->AddActor(d.change_lines_actor);
  }
  if (!points.empty()) {
    auto pts = New<vtkPoints>();
    pts->SetNumberOfPoints(vtkIdType(points.size()));
    for (size_t i = 0; i < points.size(); ++i) pts->SetPoint(vtkIdType(i), points[i].data());
    auto verts = New<vtkCellArray>();
    for (size_t i = 0; i < points.size(); ++i) {
      const vtkIdType id = vtkIdType(i);
      verts->InsertNextCell(1, &id);
    }
    auto pd = New<vtkPolyData>();
    pd->SetPoints(pts);
    pd->SetVerts(verts);
    auto m = New<vtkPolyDataMapper>();
    m->SetInputData(pd);
    m->ScalarVisibilityOff();
    // The changes' points are points of the clouds drawn again: drawn in front of them, and larger.
    m->SetRelativeCoincidentTopologyPointOffsetParameter(-8);
    d.change_points_actor = New<vtkActor>();
    d.change_points_actor->SetMapper(m);
    d.change_points_actor->GetProperty()->SetColor(colour[0] / 255.0, colour[1] / 255.0, colour[2] / 255.0);
    d.change_points_actor->GetProperty()->SetPointSize(float(d.point_size + 2.0));
    d.change_points_actor->GetProperty()->LightingOff();
    d.change_points_actor->SetVisibility(visible);
    d.renderer->AddActor(d.change_points_actor);
  }
}

void Scene::FrameBox(const Vec3& lo, const Vec3& hi) {
  auto& d = *impl_;
  if (!d.initialized) return;
  vtkCamera* cam = d.renderer->GetActiveCamera();
  const Vec3 c = 0.5 * (lo + hi);
  const double radius = std::max(0.5, 0.5 * (hi - lo).norm());
  double dop[3];
  cam->GetDirectionOfProjection(dop);
  const double half = 0.5 * cam->GetViewAngle() * M_PI / 180.0;
  const double dist = 1.2 * radius / std::max(1e-3, std::sin(half));
  cam->SetFocalPoint(c.x(), c.y(), c.z());
  cam->SetPosition(c.x() - dop[0] * dist, c.y() - dop[1] * dist, c.z() - dop[2] * dist);
  d.renderer->ResetCameraClippingRange();
  d.camera_mtime_rendered = cam->GetMTime();
  d.last_motion = Clock::now() - std::chrono::seconds(10);
  d.dirty = true;
}

Vec3 Scene::FocalPoint() const {
  const auto& d = *impl_;
  if (!d.initialized) return Vec3::Zero();
  double f[3];
  d.renderer->GetActiveCamera()->GetFocalPoint(f);
  return Vec3(f[0], f[1], f[2]);
}

void Scene::SetPointSize(double px) {
  auto& d = *impl_;
  if (px == d.point_size) return;
  d.point_size = px;
  for (auto& [i, s] : d.stations) {
    s.full_actor->GetProperty()->SetPointSize(float(px));
    s.lod_actor->GetProperty()->SetPointSize(float(px));
    for (auto& [k, n] : s.nodes) n.actor->GetProperty()->SetPointSize(float(px));
  }
  d.dirty = true;
}
double Scene::point_size() const { return impl_->point_size; }

void Scene::SetEdl(bool on) {
  auto& d = *impl_;
  if (on == d.edl) return;
  d.edl = on;
  d.renderer->SetPass(on ? static_cast<vtkRenderPass*>(d.edl_pass) : nullptr);
  d.dirty = true;
}
bool Scene::edl() const { return impl_->edl; }

void Scene::SetLod(bool on, size_t budget) {
  auto& d = *impl_;
  budget = std::max<size_t>(budget, 1000);
  if (on == d.lod && budget == d.lod_budget) return;
  d.lod = on;
  if (budget != d.lod_budget) {
    d.lod_budget = budget;
    d.frame_budget.SetLimits(FrameFloor(budget), budget);
    d.moving_level = d.subset_budget = budget;
    d.RebuildLodSubsets();
  }
  d.dirty = true;
}
bool Scene::lod() const { return impl_->lod; }
size_t Scene::lod_budget() const { return impl_->lod_budget; }

void Scene::SetLodTarget(double ms) {
  auto& d = *impl_;
  ms = std::max(0.0, ms);
  if (ms == d.frame_budget.target_ms()) return;  // the window applies its settings every frame
  d.frame_budget.SetTarget(ms);
  d.dirty = true;
}

void Scene::SetLodRate(double points_per_ms) {
  auto& d = *impl_;
  d.frame_budget.SetFixedRate(points_per_ms);
  d.dirty = true;
}

void Scene::SetBackgroundWork(bool on) { impl_->frame_budget.SetBackgroundWork(on); }

size_t Scene::moving_budget() const { return impl_->lod ? impl_->MovingLevel() : impl_->lod_budget; }

void Scene::ApplyCamera(CameraPreset preset) {
  auto& d = *impl_;
  vtkCamera* cam = d.renderer->GetActiveCamera();
  double b[6];
  // Frame the bulk of the points: a few far, sparse returns (a distant facade, a lone pole) would
  // otherwise shrink the site to the middle of the view.
  if (!d.RobustBounds(b)) d.renderer->ComputeVisiblePropBounds(b);
  double c[3] = {0, 0, 0};
  if (b[0] <= b[1]) {
    for (int k = 0; k < 3; ++k) c[k] = 0.5 * (b[2 * k] + b[2 * k + 1]);
  }
  cam->SetFocalPoint(c);
  switch (preset) {
    case CameraPreset::kTop:
      cam->SetPosition(c[0], c[1], c[2] + 10);
      cam->SetViewUp(0, 1, 0);
      break;
    case CameraPreset::kFront:
      cam->SetPosition(c[0], c[1] - 10, c[2]);
      cam->SetViewUp(0, 0, 1);
      break;
    case CameraPreset::kSide:
      cam->SetPosition(c[0] + 10, c[1], c[2]);
      cam->SetViewUp(0, 0, 1);
      break;
    case CameraPreset::kFit:
      cam->SetPosition(c[0] - 6, c[1] - 8, c[2] + 7);
      cam->SetViewUp(0, 0, 1);
      break;
  }
  d.renderer->ResetCamera(b);
  // ResetCamera fits the box's bounding sphere; its corners are rarely all in view, so come closer.
  cam->Zoom(1.3);
  d.renderer->ResetCameraClippingRange();
  // A jump, not a motion: the next frame draws everything.
  d.camera_mtime_rendered = cam->GetMTime();
  d.last_motion = Clock::now() - std::chrono::seconds(10);
  d.dirty = true;
}

void Scene::Orbit(double degrees) {
  auto& d = *impl_;
  vtkCamera* cam = d.renderer->GetActiveCamera();
  cam->Azimuth(degrees);
  cam->OrthogonalizeViewUp();
  d.renderer->ResetCameraClippingRange();
  d.last_motion = Clock::now();
  d.dirty = true;
}

void Scene::MouseMove(double x, double y) {
  auto& d = *impl_;
  d.interactor->SetEventInformationFlipY(int(x), int(y), 0, 0);
  d.interactor->MouseMoveEvent();
  if (d.interacting) {
    d.last_motion = Clock::now();
    d.dirty = true;
  }
}

void Scene::MouseButton(int button, bool down, double x, double y, bool ctrl, bool shift) {
  auto& d = *impl_;
  d.interactor->SetEventInformationFlipY(int(x), int(y), ctrl ? 1 : 0, shift ? 1 : 0);
  if (button == 0) down ? d.interactor->LeftButtonPressEvent() : d.interactor->LeftButtonReleaseEvent();
  if (button == 1) down ? d.interactor->RightButtonPressEvent() : d.interactor->RightButtonReleaseEvent();
  if (button == 2) down ? d.interactor->MiddleButtonPressEvent() : d.interactor->MiddleButtonReleaseEvent();
  d.interacting = down;
  d.last_motion = Clock::now();
  d.dirty = true;
}

void Scene::Scroll(double dy, double x, double y) {
  auto& d = *impl_;
  d.interactor->SetEventInformationFlipY(int(x), int(y), 0, 0);
  if (dy > 0) d.interactor->MouseWheelForwardEvent();
  if (dy < 0) d.interactor->MouseWheelBackwardEvent();
  d.last_motion = Clock::now();
  d.dirty = true;
}

bool Scene::Interacting() const { return impl_->interacting; }

bool Scene::NeedsRefine() const {
  const auto& d = *impl_;
  return (d.last_lod && !d.Moving()) || d.octree_pending;
}

bool Scene::Render(bool force) {
  auto& d = *impl_;
  if (!d.initialized) return false;
  vtkCamera* cam = d.renderer->GetActiveCamera();
  if (cam->GetMTime() != d.camera_mtime_rendered) {
    // Moved by the interactor since the last render.
    if (d.camera_mtime_rendered != 0) d.last_motion = Clock::now();
    d.dirty = true;
  }
  const bool moving = d.lod && d.Moving();
  const size_t budget = moving ? d.MovingLevel() : d.lod_budget;
  const bool want_lod = moving && d.Total() > budget;
  if (want_lod != d.last_lod) d.dirty = true;
  const auto t0 = Clock::now();
  double rebuild_ms = 0;
  if (want_lod && budget != d.subset_budget && (d.dirty || force)) {
    // Another step of the moving budget: the in-memory subsamples for it (a cost of this frame only,
    // left out of the frame time the budget is measured on).
    d.subset_budget = budget;
    if (d.HasInMemory()) {
      d.RebuildLodSubsets();
      rebuild_ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
    }
  }
  if (want_lod) d.moving_level = budget;
  if (d.HasOctrees() && (d.dirty || force || d.octree_pending)) {
    if (d.UpdateOctrees(want_lod, budget)) d.dirty = true;
  }
  if (!d.dirty && !force) return false;
  d.last_lod = want_lod;
  for (auto& [i, s] : d.stations) d.UpdateVisibility(s);
  d.ResetClipping();
  d.window->Render();
  glFinish();
  d.last_ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
  size_t drawn = 0;
  for (const auto& [i, s] : d.stations)
    if (s.visible && !s.octree) drawn += want_lod ? s.lod_subset.size() : s.positions.size();
  if (d.HasOctrees()) drawn += d.octree_stats.points_drawn;
  d.last_points = drawn;
  // Moving frames measure the rate; until one did, the last frame at rest gives the first estimate (so
  // the first moving frame on a slow or loaded machine is already near the target).
  if (moving) d.frame_budget.AddFrame(drawn, d.last_ms - rebuild_ms);
  else if (d.lod) d.frame_budget.AddRestFrame(drawn, d.last_ms);
  d.camera_mtime_rendered = cam->GetMTime();
  d.dirty = false;
  return true;
}

unsigned Scene::Texture() const {
  const auto& d = *impl_;
  if (!d.initialized) return 0;
  auto* fbo = d.window->GetDisplayFramebuffer();
  if (!fbo) return 0;
  auto* tex = fbo->GetColorAttachmentAsTextureObject(0);
  return tex ? tex->GetHandle() : 0;
}

bool Scene::WorldToView(const Vec3& world, double* x, double* y) const {
  auto& d = *impl_;
  d.renderer->SetWorldPoint(world.x(), world.y(), world.z(), 1.0);
  d.renderer->WorldToDisplay();
  double p[3];
  d.renderer->GetDisplayPoint(p);
  if (p[2] < 0 || p[2] > 1) return false;
  *x = p[0];
  *y = d.h - p[1];
  return true;
}

double Scene::last_render_ms() const { return impl_->last_ms; }
size_t Scene::last_drawn_points() const { return impl_->last_points; }
bool Scene::last_was_lod() const { return impl_->last_lod; }
size_t Scene::total_points() const { return impl_->Total(); }

}  // namespace stationreg::ui
