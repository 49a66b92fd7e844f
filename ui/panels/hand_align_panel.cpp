// Alignment by hand of the selected pair, for a pair the automatic steps refused (as CloudCompare's
// point-pair tool): pick a point of the target in the 3D view and its counterpart on the source, three
// pairs or more; Align runs the operator's estimate and the fine stage with the same acceptance tests on
// the worker (`stationreg align --points` with the pairs saved here gives the same result).
#include <imgui.h>

#include <algorithm>
#include <cmath>

#include "core/pipeline/pipeline.h"
#include "ui/panels/panels.h"
#include "ui/view_state.h"

namespace stationreg::ui {

// The other way: place the source by hand (Cyclone's visual alignment): drag it over the ground in the 3D view
// (best from the top view), shift+drag to turn it, or step it by numbers; then align from there.
namespace {

void DrawMoveSource(PanelState& s) {
  Controller& c = *s.controller;
  Model& m = c.model();
  ImGui::Separator();
  bool moving = m.click_mode == ClickMode::kMoveSource;
  if (ImGui::Checkbox("move the source in the 3D view", &moving)) {
    m.click_mode = moving ? ClickMode::kMoveSource : ClickMode::kNavigate;
    c.MarkSync();
  }
  ImGui::SameLine();
  if (ImGui::SmallButton("top view")) s.scene->ApplyCamera(CameraPreset::kTop);
  ImGui::SameLine();
  HelpMarker(
      "Drag the source with the left button over its place on the target, best in the top view; shift+drag turns it "
      "about its set-up point. The steps below move it by fixed amounts. 'Align from here' runs the fine stage from "
      "where it is drawn, with the usual acceptance tests.");
  ImGui::SetNextItemWidth(70 * s.scale);
  ImGui::DragFloat("m", &s.move_step_m, 0.01f, 0.001f, 10.0f, "%.3f");
  ImGui::SameLine();
  ImGui::SetNextItemWidth(70 * s.scale);
  ImGui::DragFloat("deg a step", &s.move_step_deg, 0.1f, 0.01f, 90.0f, "%.2f");
  ImGui::BeginDisabled(c.busy());
  const double d = s.move_step_m, a = s.move_step_deg;
  if (ImGui::SmallButton("-x")) c.MoveSource(Vec3(-d, 0, 0), 0);
  ImGui::SameLine();
  if (ImGui::SmallButton("+x")) c.MoveSource(Vec3(d, 0, 0), 0);
  ImGui::SameLine();
  if (ImGui::SmallButton("-y")) c.MoveSource(Vec3(0, -d, 0), 0);
  ImGui::SameLine();
  if (ImGui::SmallButton("+y")) c.MoveSource(Vec3(0, d, 0), 0);
  ImGui::SameLine();
  if (ImGui::SmallButton("down")) c.MoveSource(Vec3(0, 0, -d), 0);
  ImGui::SameLine();
  if (ImGui::SmallButton("up")) c.MoveSource(Vec3(0, 0, d), 0);
  ImGui::SameLine();
  if (ImGui::SmallButton("turn left")) c.MoveSource(Vec3::Zero(), a);
  ImGui::SameLine();
  if (ImGui::SmallButton("turn right")) c.MoveSource(Vec3::Zero(), -a);
  const std::optional<Mat4> t = c.MovedSource();
  ImGui::BeginDisabled(!t);
  if (ImGui::Button("Align from here")) c.AlignFromMovedSource();
  ImGui::SameLine();
  if (ImGui::Button("Back to its pose")) c.ResetMovedSource();
  ImGui::EndDisabled();
  ImGui::EndDisabled();
  if (t) {
    ImGui::SameLine();
    ImGui::Text("heading %.2f deg, (%.3f, %.3f, %.3f) m in %s's frame", std::atan2((*t)(1, 0), (*t)(0, 0)) * 180 / M_PI,
                (*t)(0, 3), (*t)(1, 3), (*t)(2, 3), m.target().c_str());
  }
}

// The pair's photos side by side for picking: a click on either takes the point that photo sees at the pixel
// (the colour mapping's map, occlusion included); every picked point, from the 3D view or a photo, is marked on
// the photos that see it.
void DrawHandPhotos(PanelState& s) {
  Controller& c = *s.controller;
  Model& m = c.model();
  const Session* session = c.session();
  const int ti = m.Find(m.target()), si = m.Find(m.source());
  if (!session || ti < 0 || si < 0) return;
  const Project& project = session->project();
  const int tn = int(project.stations[size_t(ti)].images.size()), sn = int(project.stations[size_t(si)].images.size());
  if (tn == 0 && sn == 0) return;
  if (!ImGui::CollapsingHeader("Pick on the photos", ImGuiTreeNodeFlags_DefaultOpen)) return;
  s.hand_photo_target = std::clamp(s.hand_photo_target, 0, std::max(0, tn - 1));
  s.hand_photo_source = std::clamp(s.hand_photo_source, 0, std::max(0, sn - 1));
  ImGui::SetNextItemWidth(110 * s.scale);
  ImGui::SliderInt("target photo", &s.hand_photo_target, 0, std::max(0, tn - 1));
  ImGui::SameLine();
  ImGui::SetNextItemWidth(110 * s.scale);
  ImGui::SliderInt("source photo", &s.hand_photo_source, 0, std::max(0, sn - 1));
  ImGui::SameLine();
  HelpMarker(
      "Click a spot on either photo: the point that photo sees there is picked, as a click in the 3D view "
      "picks it. Picked points show on the photos that see them (T1, S1, ...), and in the 3D view.");
  const Controller::HandPoints& hp = c.hand_points();
  const bool this_pair = hp.target == m.target() && hp.source == m.source();
  const ImVec2 avail = ImGui::GetContentRegionAvail();
  // The photos are the tab's last rows: they take the rest of it (drag the view's lower edge up for larger ones).
  const float height = std::max(120 * s.scale, avail.y - ImGui::GetStyle().ItemSpacing.y), gap = 8 * s.scale;
  const float half = (avail.x - gap) / 2;
  for (int side = 0; side < 2; ++side) {
    const int st = side == 0 ? ti : si, n = side == 0 ? tn : sn;
    const int k = side == 0 ? s.hand_photo_target : s.hand_photo_source;
    if (side == 1) ImGui::SameLine(0, gap);
    ImGui::BeginGroup();
    if (n == 0) {
      ImGui::TextDisabled("%s has no photos", project.stations[size_t(st)].id.c_str());
      ImGui::EndGroup();
      continue;
    }
    const GlImage img = s.image(st, k);
    const float w = float(std::max(img.w, 1)), h = float(std::max(img.h, 1));
    const float scale = std::min(half / w, height / h);
    const ImVec2 p0 = ImGui::GetCursorScreenPos();
    ImGui::PushID(side);
    ImGui::InvisibleButton("photo", ImVec2(w * scale, h * scale));
    const bool clicked = ImGui::IsItemClicked(0);
    ImGui::PopID();
    ImDrawList* dl = ImGui::GetWindowDrawList();
    if (img.id)
      dl->AddImage(reinterpret_cast<ImTextureID>(intptr_t(img.id)), p0, ImVec2(p0.x + w * scale, p0.y + h * scale));
    dl->AddText(
        ImVec2(p0.x + 4, p0.y + 4), IM_COL32(255, 255, 255, 230),
        Fmt("%s %s photo %d", side == 0 ? "target" : "source", project.stations[size_t(st)].id.c_str(), k).c_str());
    auto mark = [&](const Vec3& local, const std::string& text, ImU32 colour) {
      const auto px = c.PhotoPixel(st, k, local);
      if (!px) return;
      const ImVec2 at(p0.x + float(px->x() + 0.5) * scale, p0.y + float(px->y() + 0.5) * scale);
      dl->AddCircle(at, 6 * s.scale, colour, 0, 2 * s.scale);
      dl->AddText(ImVec2(at.x + 7 * s.scale, at.y - 7 * s.scale), colour, text.c_str());
    };
    if (this_pair) {
      for (int q = 0; q < int(hp.pairs.size()); ++q)
        mark(side == 0 ? hp.pairs[q].first : hp.pairs[q].second, Fmt("%s%d", side == 0 ? "T" : "S", q + 1),
             side == 0 ? IM_COL32(255, 255, 255, 255) : IM_COL32(120, 220, 255, 255));
      const auto& pending = side == 0 ? hp.target_point : hp.source_point;
      if (pending) mark(*pending, side == 0 ? "T?" : "S?", IM_COL32(255, 220, 80, 255));
    }
    if (clicked && !c.busy()) {
      const ImVec2 mp = ImGui::GetIO().MousePos;
      try {
        c.PickOnPhoto(st, k, (mp.x - p0.x) / scale - 0.5, (mp.y - p0.y) / scale - 0.5);
      } catch (const std::exception& e) {
        m.Error(e.what());
      }
    }
    ImGui::EndGroup();
  }
}

}  // namespace

void DrawHandAlignTab(PanelState& s) {
  Controller& c = *s.controller;
  Model& m = c.model();
  if (!c.session()) {
    ImGui::TextDisabled("open a project first");
    return;
  }
  const Controller::HandPoints& hp = c.hand_points();
  const bool this_pair = hp.target == m.target() && hp.source == m.source();
  bool picking = m.click_mode == ClickMode::kPickPoints;
  if (ImGui::Checkbox("pick points in the 3D view", &picking)) {
    m.click_mode = picking ? ClickMode::kPickPoints : ClickMode::kNavigate;
    c.MarkSync();
  }
  ImGui::SameLine();
  HelpMarker(
      "Click a point of the target, then the same spot on the source (either order); repeat for three pairs or more, "
      "spread over the site and not on one line. Hide a station (Stations panel) to reach the other's points. The "
      "fine stage then runs from the pairs' estimate with the usual acceptance tests.");
  ImGui::Text("%s -> %s: %zu point pair(s)", m.source().c_str(), m.target().c_str(), this_pair ? hp.pairs.size() : 0);
  if (this_pair && (hp.target_point || hp.source_point)) {
    const Vec3 p = hp.target_point ? *hp.target_point : *hp.source_point;
    ImGui::SameLine();
    ImGui::TextColored(ImVec4(1, 0.85f, 0.3f, 1), "(%s point at %.2f, %.2f, %.2f waits for its counterpart on %s)",
                       hp.target_point ? hp.target.c_str() : hp.source.c_str(), p.x(), p.y(), p.z(),
                       hp.target_point ? hp.source.c_str() : hp.target.c_str());
  }
  const auto& hr = c.hand_result();
  const bool result_here =
      hr && hr->target == m.target() && hr->source == m.source() && this_pair && hr->pairs == hp.pairs;
  ImGui::BeginDisabled(c.busy() || !this_pair || hp.pairs.size() < 3);
  if (ImGui::Button("Align")) c.AlignByHand();
  ImGui::EndDisabled();
  ImGui::SameLine();
  ImGui::BeginDisabled(c.busy() || !this_pair || hp.pairs.empty());
  if (ImGui::Button("Clear")) c.ClearHandPoints();
  ImGui::SameLine();
  if (ImGui::Button("Save points...")) {
    const Session* session = c.session();
    const std::string start = session->project().path.empty() ? "" : session->project().BaseDir();
    s.browser->Open(
        "Save point pairs", FileBrowser::Mode::kSave, {".csv"}, start,
        [&c](const std::string& p) { c.SaveHandPoints(p); }, m.source() + "-" + m.target() + "-points.csv");
  }
  ImGui::EndDisabled();
  if (c.busy() && c.job_kind() == JobKind::kRegisterPair) {
    ImGui::ProgressBar(float(c.job_fraction()), ImVec2(-90 * s.scale, 0), c.job_stage().c_str());
    ImGui::SameLine();
    if (ImGui::Button("Cancel")) c.Cancel();
  }
  if (result_here) {
    const PairResult& r = hr->result;
    if (r.ok) ImGui::TextColored(ImVec4(0.4f, 0.9f, 0.4f, 1), "aligned by hand: ok");
    else ImGui::TextColored(ImVec4(1, 0.45f, 0.4f, 1), "aligned by hand: failed: %s", r.reason.c_str());
    ImGui::Text("estimate from the pairs: residual %.1f mm", hr->estimate_rmse_m * 1000);
    if (r.ok) {
      const PoseError d = ComparePoses(r.target_from_source, hr->estimate);
      ImGui::SameLine();
      ImGui::Text("; the fine stage moved it by %.3f deg, %.1f mm", d.rotation_error_deg, d.translation_error_m * 1000);
    }
  }
  DrawMoveSource(s);
  DrawHandPhotos(s);
  if (!this_pair || hp.pairs.empty()) return;
  if (ImGui::BeginTable("hand", 6, ImGuiTableFlags_RowBg | ImGuiTableFlags_ScrollY | ImGuiTableFlags_BordersInnerH,
                        ImVec2(0, std::max(60.0f, ImGui::GetContentRegionAvail().y)))) {
    ImGui::TableSetupScrollFreeze(0, 1);
    for (const char* h : {"#", "target point m", "source point m", "estimate mm", "result mm", ""})
      ImGui::TableSetupColumn(h);
    ImGui::TableHeadersRow();
    for (int k = 0; k < int(hp.pairs.size()); ++k) {
      const auto& [t, q] = hp.pairs[k];
      ImGui::PushID(k);
      ImGui::TableNextRow();
      ImGui::TableNextColumn();
      ImGui::Text("%d", k + 1);
      ImGui::TableNextColumn();
      ImGui::Text("%.3f, %.3f, %.3f", t.x(), t.y(), t.z());
      ImGui::TableNextColumn();
      ImGui::Text("%.3f, %.3f, %.3f", q.x(), q.y(), q.z());
      ImGui::TableNextColumn();
      if (result_here && k < int(hr->estimate_residuals.size())) ImGui::Text("%.1f", hr->estimate_residuals[k] * 1000);
      ImGui::TableNextColumn();
      if (result_here && k < int(hr->residuals.size())) ImGui::Text("%.1f", hr->residuals[k] * 1000);
      ImGui::TableNextColumn();
      ImGui::BeginDisabled(c.busy());
      if (ImGui::SmallButton("remove")) c.RemoveHandPair(k);
      ImGui::EndDisabled();
      ImGui::PopID();
    }
    ImGui::EndTable();
  }
}

}  // namespace stationreg::ui
