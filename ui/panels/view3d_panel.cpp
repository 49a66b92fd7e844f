// The 3D view: VTK's image, the mouse (queued GLFW events, so no click is lost on a slow frame;
// CloudCompare's buttons by default), clicks that pick planes of the selected pair, double-click to
// set the pivot, and the overlays: station markers with their links, plane pair labels placed so
// that they do not collide.
#include <imgui.h>

#include <GLFW/glfw3.h>

#include <algorithm>
#include <cmath>

#include "ui/panels/panels.h"
#include "ui/view_state.h"

namespace stationreg::ui {
namespace {

const ImTextureID kSceneTexture = kSceneTextureId;

Vec3 Apply(const Mat4& m, const Vec3& p) { return m.topLeftCorner<3, 3>() * p + m.topRightCorner<3, 1>(); }

ImU32 Col(const std::array<unsigned char, 3>& c, int alpha = 255) { return IM_COL32(c[0], c[1], c[2], alpha); }

// The scene's button for a mouse button under the mouse style (the scene's own buttons are VTK's:
// left rotates, middle pans, right zooms).
int SceneButton(MouseStyle style, int button) {
  if (style == MouseStyle::kCloudCompare && button == 1) return 2;  // right drag pans
  return button;
}

}  // namespace

void ClickInView(PanelState& s, double x, double y) {
  Controller& c = *s.controller;
  const Model& m = c.model();
  // Only the selected pair's stations can be picked: a point of another station in front is passed over.
  const std::vector<int> pair{m.Find(m.target()), m.Find(m.source())};
  const Scene::Pick pk = s.scene->PickPoint(x, y, std::max(4.0, double(m.point_size) + 2.0), pair);
  PointPick p;
  p.station = pk.station;
  p.point = pk.point;
  p.plane = pk.plane;
  c.Pick(p);
}

void DragSource(PanelState& s, double x, double y) {
  Controller& c = *s.controller;
  const Session* session = c.session();
  const Model& m = c.model();
  const int si = m.Find(m.source());
  if (!session || si < 0) return;
  const Vec3 o = DisplayPose(m, session->project(), si).topRightCorner<3, 1>();
  double ax, ay, xx, xy, yx, yy;
  if (!s.scene->WorldToView(o, &ax, &ay) || !s.scene->WorldToView(o + Vec3::UnitX(), &xx, &xy) ||
      !s.scene->WorldToView(o + Vec3::UnitY(), &yx, &yy))
    return;
  const Eigen::Vector2d at(ax, ay), x1(xx, xy), y1(yx, yy);
  if (s.turning_source) {
    c.MoveSource(Vec3::Zero(), GroundTurnDeg(at, x1, y1, {s.move_x, s.move_y}, {x, y}));
  } else if (const auto d = GroundDrag(at, x1, y1, x - s.move_x, y - s.move_y)) {
    c.MoveSource(*d, 0);
  }
  s.move_x = x;
  s.move_y = y;
}

void Draw3DView(PanelState& s) {
  Controller& c = *s.controller;
  Model& m = c.model();
  const ImVec2 ds = ImGui::GetIO().DisplaySize;
  const float w_all = std::max(64.0f, ds.x - s.left_width);
  ImGui::SetNextWindowPos(ImVec2(s.left_width, 0));
  ImGui::SetNextWindowSize(ImVec2(w_all, s.view_height), ImGuiCond_Appearing);
  ImGui::SetNextWindowSizeConstraints(ImVec2(w_all, std::min(120 * s.scale, ds.y * 0.3f)),
                                      ImVec2(w_all, std::max(120 * s.scale, ds.y - 80 * s.scale)));
  ImGui::PushStyleVar(ImGuiStyleVar_WindowPadding, ImVec2(0, 0));
  ImGui::Begin("3D view", nullptr,
               ImGuiWindowFlags_NoMove | ImGuiWindowFlags_NoCollapse | ImGuiWindowFlags_NoScrollbar |
                   ImGuiWindowFlags_NoScrollWithMouse);
  ImGui::PopStyleVar();
  s.view_height = ImGui::GetWindowHeight();
  const ImVec2 avail = ImGui::GetContentRegionAvail();
  const int w = std::max(16, int(avail.x)), h = std::max(16, int(avail.y));
  s.scene->Resize(w, h);
  const ImVec2 origin = ImGui::GetCursorScreenPos();
  s.view_x = origin.x;
  s.view_y = origin.y;
  ImGui::Image(kSceneTexture, ImVec2(float(w), float(h)), ImVec2(0, 1), ImVec2(1, 0));
  ImGui::SetCursorScreenPos(origin);
  ImGui::InvisibleButton(
      "view", ImVec2(float(w), float(h)),
      ImGuiButtonFlags_MouseButtonLeft | ImGuiButtonFlags_MouseButtonRight | ImGuiButtonFlags_MouseButtonMiddle);
  const bool hovered = ImGui::IsItemHovered() || ImGui::IsItemActive();
  const ImGuiIO& io = ImGui::GetIO();

  // The frame's mouse events in the order they came.
  for (const InputEvent& e : s.input) {
    const double x = e.x - origin.x, y = e.y - origin.y;
    const bool inside = x >= 0 && y >= 0 && x < w && y < h;
    switch (e.kind) {
      case InputEvent::Kind::kMove:
        if (s.moving_source) DragSource(s, x, y);
        else if (s.scene->Interacting() || (inside && hovered)) s.scene->MouseMove(x, y);
        break;
      case InputEvent::Kind::kScroll:
        if (inside && hovered) s.scene->Scroll(e.scroll, x, y);
        break;
      case InputEvent::Kind::kButton: {
        if (e.down) {
          if (!inside || !hovered) break;
          if (e.button == 0 && m.click_mode == ClickMode::kMoveSource) {
            // The left button moves the source instead of the camera.
            s.moving_source = true;
            s.turning_source = e.shift;
            s.move_x = x;
            s.move_y = y;
            break;
          }
          s.scene->MouseButton(SceneButton(m.mouse_style, e.button), true, x, y, e.ctrl, e.shift);
          if (e.button == 0) s.clicks.Press(x, y);
          break;
        }
        if (e.button == 0 && s.moving_source) {
          DragSource(s, x, y);
          s.moving_source = false;
          if (const auto t = c.MovedSource())
            m.Info(Fmt("%s placed by hand at heading %.2f deg, (%.3f, %.3f, %.3f) m in %s's frame", m.source().c_str(),
                       std::atan2((*t)(1, 0), (*t)(0, 0)) * 180 / M_PI, (*t)(0, 3), (*t)(1, 3), (*t)(2, 3),
                       m.target().c_str()));
          break;
        }
        if (s.scene->Interacting())
          s.scene->MouseButton(SceneButton(m.mouse_style, e.button), false, x, y, e.ctrl, e.shift);
        if (e.button != 0) break;
        const ClickTracker::Kind k = s.clicks.Release(x, y, e.time);
        if (k == ClickTracker::Kind::kDoubleClick && m.click_mode == ClickMode::kNavigate) {
          const Scene::Pick pk = s.scene->PickPoint(x, y, std::max(4.0, double(m.point_size) + 2.0));
          if (pk.station >= 0) {
            s.scene->SetPivot(pk.world);
            m.Info(Fmt("pivot set to (%.2f, %.2f, %.2f) on %s", pk.world.x(), pk.world.y(), pk.world.z(),
                       m.stations()[pk.station].id.c_str()));
          }
        } else if (k == ClickTracker::Kind::kClick && m.click_mode != ClickMode::kNavigate) {
          ClickInView(s, x, y);
        }
        break;
      }
    }
  }
  s.input.clear();
  if (ImGui::IsItemHovered() && !io.WantTextInput) {
    if (ImGui::IsKeyPressed(ImGui::GetKeyIndex(ImGuiKey_Home))) s.scene->ApplyCamera(CameraPreset::kFit);
    if (ImGui::IsKeyPressed(ImGui::GetKeyIndex(ImGuiKey_Escape))) m.click_mode = ClickMode::kNavigate;
    if (ImGui::IsKeyPressed(GLFW_KEY_P)) m.click_mode = ClickMode::kSelectPlane;
    if (ImGui::IsKeyPressed(GLFW_KEY_G)) m.click_mode = ClickMode::kSeedPlane;
  }

  // Overlays. Labels are placed in order of importance; one that would collide is left out.
  ImDrawList* dl = ImGui::GetWindowDrawList();
  std::vector<LabelRequest> want;
  struct LabelText {
    std::string text;
    ImU32 colour;
  };
  std::vector<LabelText> texts;
  const float pad = 3 * s.scale;
  auto request = [&](double x, double y, const std::string& text, ImU32 colour) {
    const ImVec2 sz = ImGui::CalcTextSize(text.c_str());
    want.push_back({float(x), float(y), sz.x + 2 * pad, sz.y + 2 * pad});
    texts.push_back({text, colour});
  };
  const Session* session = c.session();
  const int ti = m.Find(m.target()), si = m.Find(m.source());
  const auto& planes = c.planes();
  if (session && m.show_markers) {
    const Project& project = session->project();
    std::vector<ImVec2> at(project.stations.size());
    std::vector<bool> shown(project.stations.size(), false);
    for (int i = 0; i < int(project.stations.size()); ++i) {
      if (i >= int(m.stations().size()) || !m.stations()[i].loaded || !m.stations()[i].visible) continue;
      double x, y;
      if (!s.scene->WorldToView(Apply(DisplayPose(m, project, i), session->Data(i).origin), &x, &y)) continue;
      at[i] = ImVec2(origin.x + float(x), origin.y + float(y));
      shown[i] = true;
    }
    for (const LinkRow& r : LinkRows(c.links(), c.derivation())) {
      const int a = project.FindStation(r.target), b = project.FindStation(r.source);
      if (a < 0 || b < 0 || !shown[a] || !shown[b]) continue;
      const bool sel = a == ti && b == si;
      dl->AddLine(at[a], at[b], Col(StatusColour(r.status), sel ? 255 : 150), (sel ? 3.0f : 1.5f) * s.scale);
    }
    for (int i = 0; i < int(project.stations.size()); ++i) {
      if (!shown[i]) continue;
      const auto sc = StationColour(i);
      dl->AddCircleFilled(at[i], 6 * s.scale, Col(sc));
      dl->AddCircle(at[i], 7 * s.scale, Col(StatusColour(m.stations()[i].status)), 0, 2 * s.scale);
      request(at[i].x - origin.x, at[i].y - origin.y, m.stations()[i].id + " " + m.stations()[i].status,
              Col(StatusColour(m.stations()[i].status)));
    }
  }
  const PairResult* fr = m.LatestFine();
  if (session && m.show_planes && fr && fr->fine && ti >= 0 && si >= 0 && ti < int(planes.size()) &&
      si < int(planes.size())) {
    const Mat4 wt = DisplayPose(m, session->project(), ti);
    const auto& pairs = fr->fine->plane_pairs;
    for (int k = 0; k < int(pairs.size()); ++k) {
      const auto& cp = fr->fine->corner_pairs;
      const bool corner_pair = k == cp[0] || k == cp[1] || k == cp[2];
      if (!corner_pair && k != m.selected_plane_pair) continue;
      for (const auto& p : planes[ti]) {
        if (p.id != pairs[k].target_plane) continue;
        double x, y;
        if (s.scene->WorldToView(Apply(wt, p.centroid), &x, &y))
          request(x, y, Fmt("#%d T%d/S%d", k, pairs[k].target_plane, pairs[k].source_plane), Col(PaletteColour(k)));
      }
    }
    if (fr->fine->has_corner) {
      double x, y;
      if (s.scene->WorldToView(Apply(wt, fr->fine->corner), &x, &y))
        request(x, y, "corner", IM_COL32(255, 60, 160, 255));
    }
  }
  if (session && m.show_planes) {
    for (int side = 0; side < 2; ++side) {
      const int st = side == 0 ? ti : si;
      const int id = side == 0 ? m.hand_target_plane : m.hand_source_plane;
      if (st < 0 || id < 0 || st >= int(planes.size())) continue;
      for (const auto& p : planes[st]) {
        if (p.id != id) continue;
        double x, y;
        if (s.scene->WorldToView(Apply(DisplayPose(m, session->project(), st), p.centroid), &x, &y))
          request(x, y, Fmt("picked %s%d", side == 0 ? "T" : "S", id), IM_COL32(255, 255, 255, 255));
        break;
      }
    }
  }
  // The point pairs picked for the alignment by hand: a ring on each point, numbered, the target's in white,
  // the source's in its station colour.
  if (session && c.hand_points().target == m.target() && c.hand_points().source == m.source()) {
    const Controller::HandPoints& hp = c.hand_points();
    auto mark = [&](int station, const Vec3& local, const std::string& text, ImU32 colour) {
      if (station < 0) return;
      double x, y;
      if (!s.scene->WorldToView(Apply(DisplayPose(m, session->project(), station), local), &x, &y)) return;
      const ImVec2 at(origin.x + float(x), origin.y + float(y));
      dl->AddCircle(at, 6 * s.scale, colour, 0, 2 * s.scale);
      request(x, y, text, colour);
    };
    for (int k = 0; k < int(hp.pairs.size()); ++k) {
      mark(ti, hp.pairs[k].first, Fmt("T%d", k + 1), IM_COL32(255, 255, 255, 255));
      mark(si, hp.pairs[k].second, Fmt("S%d", k + 1), Col(StationColour(si)));
    }
    if (hp.target_point) mark(ti, *hp.target_point, "T?", IM_COL32(255, 220, 80, 255));
    if (hp.source_point) mark(si, *hp.source_point, "S?", IM_COL32(255, 220, 80, 255));
  }
  for (const PlacedLabel& p : PlaceLabels(want, float(w), float(h))) {
    const LabelRequest& r = want[p.index];
    const ImVec2 a(origin.x + p.x, origin.y + p.y);
    dl->AddRectFilled(a, ImVec2(a.x + r.w, a.y + r.h), IM_COL32(0, 0, 0, 160), 2 * s.scale);
    dl->AddText(ImVec2(a.x + pad, a.y + pad), texts[p.index].colour, texts[p.index].text.c_str());
  }
  if (!session) {
    dl->AddText(ImVec2(origin.x + 20, origin.y + 20), IM_COL32(200, 200, 200, 255),
                "Open a project (Ctrl+O), or drop a project file or cloud files here.");
  }
  const char* click_hint =
      m.click_mode == ClickMode::kSelectPlane ? "click: pick a plane of the pair (Esc: navigate)   "
      : m.click_mode == ClickMode::kSeedPlane ? "click: grow a plane from the point (Esc: navigate)   "
      : m.click_mode == ClickMode::kPickPoints
          ? "click: a point of the target or the source for a pair (Esc: navigate)   "
      : m.click_mode == ClickMode::kMoveSource
          ? "left drag: move the source over the ground   shift+left drag: turn it (Esc: navigate)   "
          : "P: pick planes   G: grow a plane   ";
  const char* mouse_hint = m.mouse_style == MouseStyle::kCloudCompare
                               ? "left: rotate   right / middle: pan   wheel: zoom   double-click: pivot   Home: fit"
                               : "left: rotate   shift+left / middle: pan   right / wheel: zoom   Home: fit";
  const std::string hint = std::string(click_hint) + mouse_hint;
  ImGui::SetCursorScreenPos(ImVec2(origin.x + 8, origin.y + h - ImGui::GetTextLineHeight() - 6 * s.scale));
  ImGui::PushTextWrapPos(origin.x + w - 8);
  ImGui::TextColored(ImVec4(0.75f, 0.75f, 0.75f, 0.85f), "%s", hint.c_str());
  ImGui::PopTextWrapPos();
  ImGui::End();
}

}  // namespace stationreg::ui
