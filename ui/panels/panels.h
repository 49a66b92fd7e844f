#pragma once
// The window's panels. Each draws with ImGui and calls the controller (ui/controller.h); none holds
// registration state of its own. The window (ui/app.cpp) calls them in a fixed order every frame.
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "ui/controller.h"
#include "ui/file_browser.h"
#include "ui/scene.h"
#include "ui/view_state.h"

namespace stationreg::ui {

// A mouse event as GLFW delivered it, queued so that a press and release within one slow frame both
// reach the 3D view (window pixels, origin top-left).
struct InputEvent {
  enum class Kind { kButton, kMove, kScroll };
  Kind kind = Kind::kMove;
  int button = 0;  // 0 left, 1 right, 2 middle
  bool down = false;
  double x = 0, y = 0;
  double scroll = 0;
  bool ctrl = false, shift = false;
  double time = 0;  // seconds (glfwGetTime)
};

// Stands for the 3D view's texture in ImGui draw commands until VTK has rendered this frame; the
// window patches the real GL name in (a resize recreates VTK's framebuffer).
inline void* const kSceneTextureId = reinterpret_cast<void*>(intptr_t(-7));

// A photo uploaded as a GL texture.
struct GlImage {
  unsigned id = 0;
  int w = 0, h = 0;
};

// What the panels share that is the window's own: layout, what the mouse is over, view-only state.
struct PanelState {
  Controller* controller = nullptr;
  Scene* scene = nullptr;
  FileBrowser* browser = nullptr;
  float scale = 1.0f;     // the UI scale (the monitor's content scale, or --ui-scale)
  float left_width = 0;   // the control panel's width; the operator drags its edge
  float view_height = 0;  // the 3D view's height; the operator drags its lower edge
  int selected_station = -1;
  int hover_match = -1;
  float match_zoom = 1.0f, match_pan_x = 0, match_pan_y = 0;
  std::optional<DetailsTab> select_tab;  // brought to the front by the next frame
  bool show_details = false;             // the pair card's raw notes
  bool e57_merged = false;               // Export: the E57 as one merged scan, not one scan per station
  // A drag of the selected pair's source in the 3D view (ClickMode::kMoveSource): the cursor's last pixel.
  bool moving_source = false;
  bool turning_source = false;  // shift held at the press: the drag turns the source
  double move_x = 0, move_y = 0;
  float move_step_m = 0.1f, move_step_deg = 1.0f;    // the Align by hand tab's steps
  int hand_photo_target = 0, hand_photo_source = 0;  // the photos the Align by hand tab shows for picking
  double last_frame_ms = 0;
  std::vector<InputEvent> input;  // this frame's mouse events
  ClickTracker clicks;            // left clicks and double clicks in the 3D view
  std::function<GlImage(int station, int image)> image;
  // The view's top-left corner in window pixels (set by Draw3DView).
  float view_x = 0, view_y = 0;
};

// Left column.
void DrawControlPanel(PanelState& s);
void DrawProjectSection(PanelState& s);
void DrawStationsSection(PanelState& s);
void DrawLinksSection(PanelState& s);
void DrawRegistrationSection(PanelState& s);
void DrawPairCardSection(PanelState& s);
void DrawViewSection(PanelState& s);
void DrawExportSection(PanelState& s);
// The 3D view with its overlays (labels, station markers) and mouse handling.
void Draw3DView(PanelState& s);
// A click in the 3D view at view pixels: a pick limited to the selected pair, given to the controller.
void ClickInView(PanelState& s, double x, double y);
// One step of a drag of the selected pair's source (ClickMode::kMoveSource) from the last cursor pixel
// (s.move_x, s.move_y) to (x, y): over the ground through its set-up point, or with s.turning_source a turn about
// its vertical.
void DragSource(PanelState& s, double x, double y);
// Bottom: photo matches, plane pairs, link graph, log, changes, explanation, alignment by hand.
void DrawBottomPanel(PanelState& s);
void DrawMatchesTab(PanelState& s);
void DrawPlanePairsTab(PanelState& s);
void DrawLinkGraphTab(PanelState& s);
void DrawLogTab(PanelState& s);
// The selected pair's site changes, its explanation, its alignment by hand.
void DrawChangesTab(PanelState& s);
void DrawExplainTab(PanelState& s);
void DrawHandAlignTab(PanelState& s);
// Problem pop-up and questions.
void DrawDialogs(PanelState& s);

// Shared helpers.
void TextColour(const std::array<unsigned char, 3>& c, const char* text);
void HelpMarker(const char* text);

}  // namespace stationreg::ui
