#pragma once
// The window's settings file (resources/settings.json, installed as share/stationreg/settings.json): the
// defaults the window starts from. Every key in the file is read here; a key that is missing keeps the
// default below, a key of the wrong type or out of range is an InputError naming the file and the key.
//
//   { "format": "stationreg-settings", "version": 1,
//     "window": { "width": 1600, "height": 1000 },
//     "interface": { "recent_projects_max": 10 },
//     "view": { "point_size_px": 2.0, "point_budget_moving": 300000, "frame_target_ms": 100,
//               "point_budget_rest": 1000000, "octree_min_points": 5000000, "octree_memory_mb": 1024 } }
#include <string>
#include <vector>

namespace stationreg {

struct WindowSettings {
  int width = 1600, height = 1000;   // window size in pixels at start
  int recent_projects_max = 10;      // projects listed under "Recent projects"
  double point_size_px = 2.0;        // point size in the 3D view
  int point_budget_moving = 300000;  // points drawn while the camera moves (level of detail)
  // While the camera moves, fewer points than point_budget_moving when the frames measured would take
  // longer than this (ui/frame_budget.h); 0: always point_budget_moving.
  double frame_target_ms = 100;
  // Stations of at least octree_min_points points are drawn from an octree (out of core): at most
  // point_budget_rest points at rest, node points held in memory within octree_memory_mb.
  int point_budget_rest = 1000000;
  int octree_min_points = 5000000;  // 0: every station from memory
  int octree_memory_mb = 1024;
};

// The settings in a settings file's text; `where` names it in messages. `unused` (when given) receives the
// dotted names of keys this reader does not know (a shipped settings file has none).
WindowSettings ParseWindowSettings(const std::string& json_text, const std::string& where,
                                   std::vector<std::string>* unused = nullptr);
// The settings file at `path`. InputError naming the file when it cannot be read or is not valid.
WindowSettings ReadWindowSettings(const std::string& path);
// The installed settings file (core/common/resources.h), or the defaults when there is no resource folder.
WindowSettings LoadWindowSettings();

}  // namespace stationreg
