// View: colours, camera presets, point size, eye-dome lighting, level of detail, overlays, click
// mode, mouse style, which pose the source is drawn at, frame times.
#include <imgui.h>

#include <algorithm>

#include "ui/panels/panels.h"
#include "ui/view_state.h"

namespace stationreg::ui {

void DrawViewSection(PanelState& s) {
  if (!ImGui::CollapsingHeader("View", ImGuiTreeNodeFlags_DefaultOpen)) return;
  Controller& c = *s.controller;
  Model& m = c.model();
  int mode = int(m.colour_mode);
  if (ImGui::Combo("colour", &mode, "photo colour\0one colour per station\0intensity\0plane id\0")) {
    m.colour_mode = ColourMode(mode);
    c.MarkSync();
  }
  if (ImGui::Button("Fit")) s.scene->ApplyCamera(CameraPreset::kFit);
  ImGui::SameLine();
  if (ImGui::Button("Top")) s.scene->ApplyCamera(CameraPreset::kTop);
  ImGui::SameLine();
  if (ImGui::Button("Front")) s.scene->ApplyCamera(CameraPreset::kFront);
  ImGui::SameLine();
  if (ImGui::Button("Side")) s.scene->ApplyCamera(CameraPreset::kSide);
  ImGui::SliderFloat("point size", &m.point_size, 1.0f, 8.0f, "%.0f");
  ImGui::Checkbox("eye-dome lighting", &m.edl);
  ImGui::SameLine();
  ImGui::Checkbox("level of detail", &m.lod);
  if (m.lod) {
    ImGui::SliderInt("moving budget", &m.lod_budget, 50000, 2000000, "%d points");
    ImGui::SliderFloat("frame target", &m.lod_target_ms, 0.0f, 1000.0f, m.lod_target_ms > 0 ? "%.0f ms" : "off");
    HelpMarker(
        "While the camera moves, fewer points than the moving budget when the frames measured on this machine "
        "(its renderer, its load) would take longer than this; at rest the full detail again. 0: always the "
        "moving budget.");
  }
  if (ImGui::Checkbox("planes", &m.show_planes)) c.MarkSync();
  ImGui::SameLine();
  if (ImGui::Checkbox("normals", &m.show_normals)) c.MarkSync();
  ImGui::SameLine();
  if (ImGui::Checkbox("station markers", &m.show_markers)) c.MarkSync();
  bool by_distance = m.colour_by_distance;
  if (ImGui::Checkbox("colour the pair by distance to the other station", &by_distance))
    c.SetColourByDistance(by_distance);
  HelpMarker(
      "CloudCompare's cloud-to-cloud distance: each point of the selected pair coloured by its distance to the "
      "nearest point of the other station at the drawn poses.");
  if (m.colour_by_distance) {
    // The legend: the ramp from 0 to the overlap distance, grey beyond.
    const float max_mm = float(c.distance_max_m() * 1000);
    ImDrawList* dl = ImGui::GetWindowDrawList();
    const ImVec2 p = ImGui::GetCursorScreenPos();
    const float w = std::min(ImGui::GetContentRegionAvail().x, 240 * s.scale), h = ImGui::GetTextLineHeight();
    const int steps = 48;
    for (int k = 0; k < steps; ++k) {
      const auto col = DistanceColour(float(c.distance_max_m() * (k + 0.5) / steps), c.distance_max_m());
      dl->AddRectFilled(ImVec2(p.x + w * k / steps, p.y), ImVec2(p.x + w * (k + 1) / steps + 1, p.y + h),
                        IM_COL32(col[0], col[1], col[2], 255));
    }
    ImGui::Dummy(ImVec2(w, h));
    ImGui::TextDisabled("0 mm to %.0f mm; grey: no point of the other station within %.0f mm", max_mm, max_mm);
  }
  if (ImGui::Checkbox("correspondences", &m.show_correspondences)) c.MarkSync();
  ImGui::SameLine();
  if (ImGui::Checkbox("with outliers", &m.show_outlier_lines)) c.MarkSync();
  ImGui::TextUnformatted("click:");
  int cm = int(m.click_mode);
  const char* click_names[] = {"navigate", "pick plane (P)", "grow plane (G)"};
  for (int k = 0; k < 3; ++k) {
    ImGui::SameLine();
    if (ImGui::RadioButton(click_names[k], cm == k)) {
      m.click_mode = ClickMode(k);
      if (m.click_mode != ClickMode::kNavigate && !m.show_planes) m.show_planes = true;
      c.MarkSync();
    }
  }
  int ms = int(m.mouse_style);
  ImGui::TextUnformatted("mouse:");
  ImGui::SameLine();
  if (ImGui::RadioButton("CloudCompare", ms == 0)) m.mouse_style = MouseStyle::kCloudCompare;
  ImGui::SameLine();
  if (ImGui::RadioButton("VTK", ms == 1)) m.mouse_style = MouseStyle::kVtk;
  ImGui::TextUnformatted("source pose:");
  int pv = int(m.pose_view);
  const char* names[] = {"current", "original", "coarse", "fine"};
  for (int k = 0; k < 4; ++k) {
    ImGui::SameLine();
    if (ImGui::RadioButton(names[k], pv == k)) {
      m.pose_view = PoseView(k);
      c.MarkSync();
    }
  }
  ImGui::TextDisabled("frame %.1f ms, 3D render %.1f ms, %zu of %zu points%s", s.last_frame_ms,
                      s.scene->last_render_ms(), s.scene->last_drawn_points(), s.scene->total_points(),
                      s.scene->last_was_lod() ? " (LOD)" : "");
  if (m.lod && m.lod_target_ms > 0)
    ImGui::TextDisabled("moving: %zu points a frame for %.0f ms", s.scene->moving_budget(), double(m.lod_target_ms));
}

}  // namespace stationreg::ui
