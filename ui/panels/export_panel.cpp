// Export: result JSON, merged cloud, the registered job as E57, HTML report, matches CSV.
#include <imgui.h>

#include "ui/panels/panels.h"

namespace stationreg::ui {

void DrawExportSection(PanelState& s) {
  if (!ImGui::CollapsingHeader("Export", ImGuiTreeNodeFlags_DefaultOpen)) return;
  Controller& c = *s.controller;
  ImGui::BeginDisabled(!c.session());
  const std::string start = c.session() && !c.session()->project().path.empty() ? c.session()->project().BaseDir() : "";
  auto to = [&c](const std::string& p) { c.Export(p); };
  if (ImGui::Button("Transforms (JSON)..."))
    s.browser->Open("Export result", FileBrowser::Mode::kSave, {".json"}, start, to, "result.json");
  ImGui::SameLine();
  if (ImGui::Button("Merged cloud..."))
    s.browser->Open("Export merged colour cloud (.ply .pcd .xyz .las)", FileBrowser::Mode::kSave,
                    {".ply", ".pcd", ".xyz", ".las"}, start, to, "merged.ply");
  ImGui::SameLine();
  if (ImGui::Button("Registered job (E57)...")) {
    const bool merged = s.e57_merged;
    s.browser->Open(
        merged ? "Export one merged scan in world coordinates (.e57)"
               : "Export the registered job: one scan per station with its pose, and the photos (.e57)",
        FileBrowser::Mode::kSave, {".e57"}, start, [&c, merged](const std::string& p) { c.Export(p, merged); },
        merged ? "merged.e57" : "job.e57");
  }
  ImGui::SameLine();
  ImGui::Checkbox("one merged scan", &s.e57_merged);
  if (ImGui::IsItemHovered())
    ImGui::SetTooltip(
        "E57: one scan of every registered station's points in world coordinates (export --merged),\n"
        "instead of one scan per station with its registered pose and its photos");
  if (ImGui::Button("Report (HTML)..."))
    s.browser->Open("Export report", FileBrowser::Mode::kSave, {".html"}, start, to, "report.html");
  ImGui::SameLine();
  if (ImGui::Button("Matches CSV..."))
    s.browser->Open("Export matches", FileBrowser::Mode::kSave, {".csv"}, start, to, "matches.csv");
  ImGui::EndDisabled();
}

}  // namespace stationreg::ui
