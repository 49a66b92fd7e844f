// The bottom panel under the 3D view: photo matches, plane pairs, link graph, log, the site's changes,
// the pair's explanation, its alignment by hand.
#include <imgui.h>

#include <algorithm>

#include "ui/panels/panels.h"

namespace stationreg::ui {

void DrawBottomPanel(PanelState& s) {
  const ImVec2 ds = ImGui::GetIO().DisplaySize;
  const float top = std::min(s.view_height, ds.y - 40);
  ImGui::SetNextWindowPos(ImVec2(s.left_width, top));
  ImGui::SetNextWindowSize(ImVec2(std::max(64.0f, ds.x - s.left_width), ds.y - top));
  ImGui::Begin(
      "details", nullptr,
      ImGuiWindowFlags_NoMove | ImGuiWindowFlags_NoResize | ImGuiWindowFlags_NoCollapse | ImGuiWindowFlags_NoTitleBar);
  Controller& c = *s.controller;
  if (c.show_matches_tab) {
    c.show_matches_tab = false;
    s.select_tab = c.model().show_link_graph ? DetailsTab::kLinkGraph
                   : c.model().show_matches  ? DetailsTab::kMatches
                                             : DetailsTab::kLog;
  }
  struct Tab {
    DetailsTab tab;
    const char* label;
    void (*draw)(PanelState&);
  };
  static const Tab kTabs[] = {
      {DetailsTab::kMatches, "Matches", DrawMatchesTab},
      {DetailsTab::kPlanePairs, "Plane pairs", DrawPlanePairsTab},
      {DetailsTab::kLinkGraph, "Link graph", DrawLinkGraphTab},
      {DetailsTab::kLog, "Log", DrawLogTab},
      {DetailsTab::kChanges, "Changes", DrawChangesTab},
      {DetailsTab::kExplain, "Explain", DrawExplainTab},
      {DetailsTab::kAlignByHand, "Align by hand", DrawHandAlignTab},
  };
  if (ImGui::BeginTabBar("tabs")) {
    const std::optional<DetailsTab> select = s.select_tab;
    s.select_tab.reset();
    for (const Tab& t : kTabs) {
      if (ImGui::BeginTabItem(t.label, nullptr, select == t.tab ? ImGuiTabItemFlags_SetSelected : 0)) {
        t.draw(s);
        ImGui::EndTabItem();
      }
    }
    ImGui::EndTabBar();
  }
  ImGui::End();
}

void DrawLogTab(PanelState& s) {
  ImGui::BeginChild("log", ImVec2(0, 0), false);
  ImGui::PushTextWrapPos(0.0f);
  for (const auto& e : s.controller->model().log()) {
    const ImVec4 col = e.level == LogEntry::Level::kError     ? ImVec4(1, 0.4f, 0.4f, 1)
                       : e.level == LogEntry::Level::kWarning ? ImVec4(1, 0.8f, 0.3f, 1)
                                                              : ImVec4(0.85f, 0.85f, 0.85f, 1);
    ImGui::TextColored(col, "%s", e.text.c_str());
  }
  ImGui::PopTextWrapPos();
  if (ImGui::GetScrollY() >= ImGui::GetScrollMaxY() - 20) ImGui::SetScrollHereY(1.0f);
  ImGui::EndChild();
}

void DrawDialogs(PanelState& s) {
  Controller& c = *s.controller;
  const float width = 520 * s.scale;
  if (!c.problem().empty()) {
    if (!ImGui::IsPopupOpen("Problem")) ImGui::OpenPopup("Problem");
    ImGui::SetNextWindowSize(ImVec2(width, 0), ImGuiCond_Appearing);
    if (ImGui::BeginPopupModal("Problem", nullptr, ImGuiWindowFlags_AlwaysAutoResize)) {
      ImGui::PushTextWrapPos(width - 20 * s.scale);
      ImGui::TextUnformatted(c.problem().c_str());
      ImGui::PopTextWrapPos();
      if (ImGui::Button("OK", ImVec2(120 * s.scale, 0))) {
        c.DismissProblem();
        ImGui::CloseCurrentPopup();
      }
      ImGui::EndPopup();
    }
    return;
  }
  if (const Question* q = c.question()) {
    if (!ImGui::IsPopupOpen("Before exporting")) ImGui::OpenPopup("Before exporting");
    ImGui::SetNextWindowSize(ImVec2(width, 0), ImGuiCond_Appearing);
    if (ImGui::BeginPopupModal("Before exporting", nullptr, ImGuiWindowFlags_AlwaysAutoResize)) {
      ImGui::PushTextWrapPos(width - 20 * s.scale);
      ImGui::TextUnformatted(q->text.c_str());
      ImGui::PopTextWrapPos();
      int chosen = -1;
      for (int k = 0; k < int(q->answers.size()); ++k) {
        if (k) ImGui::SameLine();
        if (ImGui::Button(q->answers[k].c_str())) chosen = k;
      }
      if (chosen >= 0) {
        ImGui::CloseCurrentPopup();
        c.Answer(chosen);
      }
      ImGui::EndPopup();
    }
  }
}

}  // namespace stationreg::ui
