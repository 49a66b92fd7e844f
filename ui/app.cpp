// The window: GLFW + Dear ImGui + the VTK scene around the controller. This file sets the window
// up, queues GLFW's mouse events, runs the frame as a fixed sequence, keeps the scene in step with
// the model (through the pure view-state functions) and runs scripts from the command table.
#include "ui/app.h"

#define GL_GLEXT_PROTOTYPES 1
#include <GL/gl.h>
#include <GL/glext.h>
#include <GLFW/glfw3.h>
#include <imgui.h>
#include <imgui_impl_glfw.h>
#include <imgui_impl_opengl3.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/common/atomic_file.h"
#include "core/common/error.h"
#include "core/common/resources.h"
#include "core/io/settings.h"
#include "ui/commands.h"
#include "ui/controller.h"
#include "ui/panels/panels.h"
#include "ui/scene.h"
#include "ui/script.h"
#include "ui/view_state.h"

namespace fs = std::filesystem;

namespace stationreg::ui {
namespace {

using Clock = std::chrono::steady_clock;

Vec3 Apply(const Mat4& m, const Vec3& p) { return m.topLeftCorner<3, 3>() * p + m.topRightCorner<3, 1>(); }

class App : public SceneSink, public ScriptHost {
 public:
  explicit App(const GuiOptions& o) : opt_(o), controller_(this, !o.script.empty()) {}
  int Run();

  // SceneSink.
  void ClearStations() override {
    ClearTextures();
    applied_distance_.clear();
    scene_.ClearStations();
    octree_stations_.clear();
  }
  void ShowStation(int index, const Cloud& cloud, const std::vector<Plane>& planes) override {
    if (octree_stations_.count(index)) scene_.SetPlanes(index, planes);  // drawn from its octree
    else scene_.SetStation(index, cloud, planes, index);
  }
  void ShowStationOctree(int index, std::shared_ptr<OctreeFile> octree) override {
    scene_.SetStationOctree(index, std::move(octree), {}, index);
    octree_stations_.insert(index);
    if (const Session* session = controller_.session())
      scene_.SetStationPose(index, DisplayPose(controller_.model(), session->project(), index));
  }
  void ShowPlanes(int index, const std::vector<Plane>& planes) override { scene_.SetPlanes(index, planes); }
  void FitCamera() override {
    SyncScene(true);
    scene_.ApplyCamera(CameraPreset::kFit);
  }
  void FrameBox(const Vec3& lo, const Vec3& hi) override {
    SyncScene(true);
    scene_.FrameBox(lo, hi);
    const Vec3 f = scene_.FocalPoint();
    controller_.model().Info(Fmt("3D view centred on (%.3f, %.3f, %.3f)", f.x(), f.y(), f.z()));
  }
  void ProjectChanged(const std::string& title) override {
    if (win_) glfwSetWindowTitle(win_, ("StationReg - " + title).c_str());
  }
  void WakeUp() override { glfwPostEmptyEvent(); }

  // ScriptHost.
  Controller& controller() override { return controller_; }
  void ApplyCamera(CameraPreset preset) override {
    SyncScene(true);
    scene_.ApplyCamera(preset);
  }
  void Orbit(double degrees, int frames) override {
    orbit_step_ = degrees / frames;
    block_frames_ = frames;
  }
  void WaitFrames(int frames) override { block_frames_ = frames; }
  void Screenshot(const std::string& path) override {
    screenshot_path_ = path;
    screenshot_countdown_ = 2;  // panels changed by earlier commands show from the next frame
  }
  bool StationPointToView(int station, const Vec3& local, double* x, double* y) override {
    SyncScene(true);
    scene_.Render(true);  // the camera's clipping range as drawn
    const Session* session = controller_.session();
    if (!session) return false;
    return scene_.WorldToView(Apply(DisplayPose(controller_.model(), session->project(), station), local), x, y) &&
           *x >= 0 && *y >= 0 && *x < scene_.width() && *y < scene_.height();
  }
  void ClickView(double x, double y) override {
    SyncScene(true);
    ClickInView(panels_, x, y);
  }
  void DragView(double x0, double y0, double x1, double y1, bool turn, int steps) override {
    SyncScene(true);
    if (controller_.model().click_mode != ClickMode::kMoveSource) return;
    panels_.moving_source = true;
    panels_.turning_source = turn;
    panels_.move_x = x0;
    panels_.move_y = y0;
    for (int k = 1; k <= steps; ++k) {
      DragSource(panels_, x0 + (x1 - x0) * k / steps, y0 + (y1 - y0) * k / steps);
      SyncScene(true);
    }
    panels_.moving_source = false;
  }
  void ShowMatchesTab() override { controller_.show_matches_tab = true; }
  void ShowTab(DetailsTab tab) override { panels_.select_tab = tab; }
  void Quit() override {
    quit_ = true;
    controller_.CancelAndJoin();
  }
  void Expectation(int line, const std::string& message) override {
    ScriptFail(opt_.script + ":" + std::to_string(line) + ": " + message, 3);
  }

  // GLFW callbacks (chained by ImGui's backend, which is installed after them).
  std::vector<InputEvent> events_;
  std::vector<std::string> drops_;
  std::set<int> octree_stations_;  // stations drawn from their octree

 private:
  bool InitWindow();
  void Shutdown();
  void Frame();
  // Fonts and sizes from the content scale (or --ui-scale); again when the window changes monitors.
  float ApplyUiScale();
  void Shortcuts();
  void CaptureScreenshot(const std::string& path);
  void SyncScene(bool force = false);
  void ApplyViewSettings();
  GlImage ImageTexture(int station, int image);
  void ClearTextures();
  void StepScript();
  void ScriptFail(const std::string& message, int code = 2);

  GuiOptions opt_;
  GLFWwindow* win_ = nullptr;
  Scene scene_;
  Controller controller_;
  FileBrowser browser_;
  PanelState panels_;
  std::map<std::pair<int, int>, GlImage> textures_;
  std::map<int, int> applied_distance_;  // station -> distance colours' version in the scene
  bool quit_ = false;
  bool rescale_pending_ = false;
  bool fonts_ready_ = false;  // the GL backend holds the font atlas

  // Script state.
  std::vector<ScriptCommand> script_;
  size_t pc_ = 0;
  bool scripted_ = false;
  int block_frames_ = 0;
  double orbit_step_ = 0;
  std::string screenshot_path_;
  int screenshot_countdown_ = 0;
  int exit_code_ = 0;

  // Frame statistics.
  size_t frames_ = 0, renders_ = 0;
  double frame_ms_sum_ = 0, render_ms_sum_ = 0, render_ms_max_ = 0;
  size_t window_frames_ = 0, window_renders_ = 0;
  double window_frame_ms_ = 0, window_render_ms_ = 0;
  Clock::time_point window_start_ = Clock::now();
};

App* AppOf(GLFWwindow* w) { return static_cast<App*>(glfwGetWindowUserPointer(w)); }

void DropCallback(GLFWwindow* w, int count, const char** paths) {
  for (int i = 0; i < count; ++i) AppOf(w)->drops_.push_back(paths[i]);
}

void MouseButtonCallback(GLFWwindow* w, int button, int action, int mods) {
  if (button < 0 || button > 2) return;
  double x = 0, y = 0;
  glfwGetCursorPos(w, &x, &y);
  InputEvent e;
  e.kind = InputEvent::Kind::kButton;
  e.button = button == GLFW_MOUSE_BUTTON_LEFT ? 0 : button == GLFW_MOUSE_BUTTON_RIGHT ? 1 : 2;
  e.down = action == GLFW_PRESS;
  e.x = x;
  e.y = y;
  e.ctrl = (mods & GLFW_MOD_CONTROL) != 0;
  e.shift = (mods & GLFW_MOD_SHIFT) != 0;
  e.time = glfwGetTime();
  AppOf(w)->events_.push_back(e);
}

void CursorCallback(GLFWwindow* w, double x, double y) {
  auto& ev = AppOf(w)->events_;
  // Consecutive moves collapse into the latest: only the path's end matters between other events.
  if (!ev.empty() && ev.back().kind == InputEvent::Kind::kMove) {
    ev.back().x = x;
    ev.back().y = y;
    return;
  }
  InputEvent e;
  e.kind = InputEvent::Kind::kMove;
  e.x = x;
  e.y = y;
  e.time = glfwGetTime();
  ev.push_back(e);
}

void ScrollCallback(GLFWwindow* w, double, double dy) {
  double x = 0, y = 0;
  glfwGetCursorPos(w, &x, &y);
  InputEvent e;
  e.kind = InputEvent::Kind::kScroll;
  e.scroll = dy;
  e.x = x;
  e.y = y;
  e.time = glfwGetTime();
  AppOf(w)->events_.push_back(e);
}

bool App::InitWindow() {
  glfwSetErrorCallback([](int code, const char* msg) { std::cerr << "GLFW error " << code << ": " << msg << "\n"; });
  if (!glfwInit()) {
    std::cerr << "stationreg gui: cannot open a window (no display? set DISPLAY or run under xvfb-run)\n";
    return false;
  }
  glfwWindowHint(GLFW_CONTEXT_VERSION_MAJOR, 3);
  glfwWindowHint(GLFW_CONTEXT_VERSION_MINOR, 2);
  glfwWindowHint(GLFW_OPENGL_PROFILE, GLFW_OPENGL_CORE_PROFILE);
  glfwWindowHint(GLFW_OPENGL_FORWARD_COMPAT, GL_TRUE);
  glfwWindowHint(GLFW_SAMPLES, 0);
  win_ = glfwCreateWindow(opt_.width, opt_.height, "StationReg", nullptr, nullptr);
  if (!win_) {
    std::cerr << "stationreg gui: cannot create an OpenGL 3.2 window\n";
    glfwTerminate();
    return false;
  }
  glfwMakeContextCurrent(win_);
  glfwSwapInterval(scripted_ ? 0 : 1);
  glfwSetWindowUserPointer(win_, this);
  glfwSetDropCallback(win_, DropCallback);
  glfwSetMouseButtonCallback(win_, MouseButtonCallback);
  glfwSetCursorPosCallback(win_, CursorCallback);
  glfwSetScrollCallback(win_, ScrollCallback);

  glfwSetWindowContentScaleCallback(win_, [](GLFWwindow* w, float, float) { AppOf(w)->rescale_pending_ = true; });

  IMGUI_CHECKVERSION();
  ImGui::CreateContext();
  ImGuiIO& io = ImGui::GetIO();
  io.IniFilename = nullptr;  // the layout starts the same every time
  const float scale = ApplyUiScale();
  ImGui_ImplGlfw_InitForOpenGL(win_, true);
  ImGui_ImplOpenGL3_Init("#version 150");
  fonts_ready_ = true;
  scene_.Initialize(800, 600);
  const Model& m = controller_.model();
  scene_.SetLod(m.lod, size_t(m.lod_budget));
  scene_.SetLodTarget(m.lod_target_ms);
  scene_.SetPointSize(m.point_size);
  panels_.controller = &controller_;
  panels_.scene = &scene_;
  panels_.browser = &browser_;
  panels_.left_width = std::min(430.0f * scale, 0.45f * opt_.width);
  panels_.view_height = std::floor(opt_.height * 0.6f);
  panels_.image = [this](int station, int image) { return ImageTexture(station, image); };
  return true;
}

float App::ApplyUiScale() {
  // The interface scale: --ui-scale, else the window's content scale (and its framebuffer's density).
  float xs = 1, ys = 1;
  glfwGetWindowContentScale(win_, &xs, &ys);
  int ww = 0, wh = 0, fw = 0, fh = 0;
  glfwGetWindowSize(win_, &ww, &wh);
  glfwGetFramebufferSize(win_, &fw, &fh);
  const UiScale u = ChooseUiScale(opt_.ui_scale, xs, ys, ww, fw);
  const float old_scale = panels_.scale;
  panels_.scale = u.layout;
  ImGuiIO& io = ImGui::GetIO();
  io.Fonts->Clear();
  io.FontGlobalScale = u.font_global;
  const std::string font = FontPath("DejaVuSans.ttf");
  if (!font.empty() && io.Fonts->AddFontFromFileTTF(font.c_str(), u.font_px)) {
    controller_.model().Info("interface font " + font +
                             Fmt(" at %.0f px (scale %.2f from the %s %.2f x %.2f, framebuffer %d of %d px)", u.font_px,
                                 u.layout, u.source.c_str(), xs, ys, fw, ww));
  } else {
    ImFontConfig cfg;
    cfg.SizePixels = std::round(13.0f * u.layout / u.font_global);
    io.Fonts->AddFontDefault(&cfg);
    controller_.model().Log(LogEntry::Level::kWarning,
                            "DejaVu Sans not found (package fonts-dejavu-core): ImGui's built-in font is used");
  }
  ImGuiStyle& style = ImGui::GetStyle();
  style = ImGuiStyle();
  ImGui::StyleColorsDark();
  style.WindowRounding = 0;
  style.ScaleAllSizes(u.layout);
  if (fonts_ready_) {
    // The window moved to a monitor of another density: the font atlas again, the panel kept in proportion.
    ImGui_ImplOpenGL3_DestroyFontsTexture();
    ImGui_ImplOpenGL3_CreateFontsTexture();
    if (old_scale > 0) panels_.left_width *= u.layout / old_scale;
  }
  return u.layout;
}

void App::Shutdown() {
  controller_.CancelAndJoin();
  ClearTextures();
  scene_.ClearStations();
  ImGui_ImplOpenGL3_Shutdown();
  ImGui_ImplGlfw_Shutdown();
  ImGui::DestroyContext();
  glfwDestroyWindow(win_);
  glfwTerminate();
}

int App::Run() {
  if (!opt_.script.empty()) {
    try {
      script_ = LoadScript(opt_.script);
    } catch (const InputError& e) {
      std::cerr << "stationreg gui: " << e.what() << "\n";
      return 2;
    }
    scripted_ = true;
    controller_.model().on_log = [](const LogEntry& e) {
      std::cout << (e.level == LogEntry::Level::kError     ? "error: "
                    : e.level == LogEntry::Level::kWarning ? "warning: "
                                                           : "log: ")
                << e.text << std::endl;
    };
    controller_.on_error = [this](const std::string& what) { ScriptFail(what); };
  }
  try {
    const WindowSettings settings = LoadWindowSettings();
    Model& m = controller_.model();
    m.lod_budget = settings.point_budget_moving;
    m.lod_target_ms = float(settings.frame_target_ms);
    scene_.SetRestBudget(size_t(settings.point_budget_rest));
    scene_.SetMemoryBudget(size_t(settings.octree_memory_mb) << 20);
    controller_.SetOctreeMinPoints(size_t(settings.octree_min_points));
    m.point_size = float(settings.point_size_px);
    controller_.recent() = RecentProjects(RecentProjects::DefaultFile(), size_t(settings.recent_projects_max));
  } catch (const InputError& e) {
    std::cerr << "stationreg gui: " << e.what() << " (starting with the built-in settings)\n";
  }
  controller_.recent().Load();
  if (!InitWindow()) return 2;
  controller_.model().Info("StationReg " STATIONREG_VERSION
                           " ready; open a project (Project > Open, Ctrl+O) or drop one on the window");
  if (!opt_.project.empty()) {
    controller_.OpenProject(opt_.project);
  } else if (!scripted_ && controller_.recent().paths().empty()) {
    // First start: the bundled sample, so there is something to look at and try.
    const std::string sample = SampleProjectPath();
    if (!sample.empty()) {
      controller_.model().Info("no project given and none opened before: opening the bundled sample " + sample);
      controller_.OpenProject(sample);
    }
  }
  while (!quit_ && !glfwWindowShouldClose(win_)) Frame();
  if (scripted_ || frames_ > 0) {
    std::cout << Fmt("frames: %zu, mean frame %.1f ms; 3D renders: %zu, mean %.1f ms, max %.1f ms\n", frames_,
                     frames_ ? frame_ms_sum_ / frames_ : 0.0, renders_, renders_ ? render_ms_sum_ / renders_ : 0.0,
                     render_ms_max_);
  }
  Shutdown();
  return exit_code_;
}

// The frame, always in this order: events, the finished job, drops and shortcuts, panels (they
// change the model through the controller), the script's next commands, the scene brought in step
// with the model, render, draw, swap.
void App::Frame() {
  const auto t0 = Clock::now();
  const bool busy = controller_.busy() || scripted_ || scene_.Interacting() || scene_.NeedsRefine() ||
                    block_frames_ > 0 || !drops_.empty();
  if (busy) glfwPollEvents();
  else glfwWaitEventsTimeout(0.25);
  controller_.Poll();
  if (const std::string e = scene_.TakeOctreeError(); !e.empty())
    controller_.model().Error(e +
                              "; that node is not drawn, and the cache file is removed so that opening the "
                              "project again builds it anew");
  if (rescale_pending_) {
    rescale_pending_ = false;
    ApplyUiScale();
  }
  if (!drops_.empty()) {
    std::vector<std::string> drops;
    drops.swap(drops_);
    controller_.Drop(drops);
  }

  ImGui_ImplOpenGL3_NewFrame();
  ImGui_ImplGlfw_NewFrame();
  ImGui::NewFrame();
  Shortcuts();
  panels_.input.swap(events_);
  events_.clear();
  DrawControlPanel(panels_);
  Draw3DView(panels_);
  DrawBottomPanel(panels_);
  browser_.Draw();
  DrawDialogs(panels_);
  StepScript();
  if (orbit_step_ != 0) scene_.Orbit(orbit_step_);
  ApplyViewSettings();
  SyncScene();
  ImGui::Render();

  scene_.SetBackgroundWork(controller_.busy());
  const bool rendered = scene_.Render();
  if (rendered) {
    ++renders_;
    ++window_renders_;
    render_ms_sum_ += scene_.last_render_ms();
    window_render_ms_ += scene_.last_render_ms();
    render_ms_max_ = std::max(render_ms_max_, scene_.last_render_ms());
  }
  // Patch the 3D view's texture into this frame's draw commands.
  ImDrawData* dd = ImGui::GetDrawData();
  const ImTextureID tex = reinterpret_cast<ImTextureID>(intptr_t(scene_.Texture()));
  for (int l = 0; l < dd->CmdListsCount; ++l)
    for (auto& cmd : dd->CmdLists[l]->CmdBuffer)
      if (cmd.TextureId == kSceneTextureId) cmd.TextureId = tex;

  int fw = 0, fh = 0;
  glfwGetFramebufferSize(win_, &fw, &fh);
  glBindFramebuffer(GL_FRAMEBUFFER, 0);
  glViewport(0, 0, fw, fh);
  glClearColor(0.09f, 0.09f, 0.1f, 1.0f);
  glClear(GL_COLOR_BUFFER_BIT);
  ImGui_ImplOpenGL3_RenderDrawData(dd);
  if (!screenshot_path_.empty() && screenshot_countdown_ == 0) {
    CaptureScreenshot(screenshot_path_);
    screenshot_path_.clear();
  }
  glfwSwapBuffers(win_);

  const double frame_ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
  panels_.last_frame_ms = frame_ms;
  ++frames_;
  frame_ms_sum_ += frame_ms;
  if (rendered || busy) {
    ++window_frames_;
    window_frame_ms_ += frame_ms;
  }
  if (Clock::now() - window_start_ > std::chrono::seconds(10)) {
    if (window_renders_ > 0)
      controller_.model().Info(Fmt(
          "frame time: mean %.1f ms over %zu frames; 3D render mean %.1f ms over %zu renders, %zu points%s",
          window_frames_ ? window_frame_ms_ / window_frames_ : 0.0, window_frames_, window_render_ms_ / window_renders_,
          window_renders_, scene_.last_drawn_points(), scene_.last_was_lod() ? " (level of detail)" : ""));
    window_frames_ = window_renders_ = 0;
    window_frame_ms_ = window_render_ms_ = 0;
    window_start_ = Clock::now();
  }
  if (screenshot_countdown_ > 0) --screenshot_countdown_;
  if (block_frames_ > 0 && --block_frames_ == 0) orbit_step_ = 0;
}

// Ctrl+O open, Ctrl+S save (save as when the project has no file yet), Ctrl+Z undo, Ctrl+Shift+Z or
// Ctrl+Y redo.
void App::Shortcuts() {
  const ImGuiIO& io = ImGui::GetIO();
  if (!io.KeyCtrl || io.WantTextInput || browser_.is_open()) return;
  Controller& c = controller_;
  const Session* session = c.session();
  const std::string start = session && !session->project().path.empty() ? session->project().BaseDir() : "";
  try {
    if (ImGui::IsKeyPressed(GLFW_KEY_O, false)) {
      browser_.Open("Open project", FileBrowser::Mode::kOpen, {".stationreg.json", ".json"}, start,
                    [&c](const std::string& p) { c.OpenProject(p); });
    } else if (ImGui::IsKeyPressed(GLFW_KEY_S, false) && session) {
      if (!session->project().path.empty()) c.SaveProject(session->project().path);
      else
        browser_.Open(
            "Save project", FileBrowser::Mode::kSave, {".stationreg.json"}, start,
            [&c](const std::string& p) { c.SaveProject(p); }, "site.stationreg.json");
    } else if (ImGui::IsKeyPressed(GLFW_KEY_Z, false) && !io.KeyShift && c.model().CanUndo() && !c.busy()) {
      c.Undo();
    } else if (((ImGui::IsKeyPressed(GLFW_KEY_Z, false) && io.KeyShift) || ImGui::IsKeyPressed(GLFW_KEY_Y, false)) &&
               c.model().CanRedo() && !c.busy()) {
      c.Redo();
    }
  } catch (const std::exception& e) {
    c.ReportError(e.what(), "");
  }
}

void App::CaptureScreenshot(const std::string& path) {
  int fw = 0, fh = 0;
  glfwGetFramebufferSize(win_, &fw, &fh);
  cv::Mat rgba(fh, fw, CV_8UC4);
  glPixelStorei(GL_PACK_ALIGNMENT, 1);
  glReadBuffer(GL_BACK);
  glReadPixels(0, 0, fw, fh, GL_RGBA, GL_UNSIGNED_BYTE, rgba.data);
  cv::Mat flipped, bgr;
  cv::flip(rgba, flipped, 0);
  cv::cvtColor(flipped, bgr, cv::COLOR_RGBA2BGR);
  try {
    std::error_code ec;
    const fs::path parent = fs::path(path).parent_path();
    if (!parent.empty()) fs::create_directories(parent, ec);
    std::vector<uchar> png;
    if (!cv::imencode(".png", bgr, png, {cv::IMWRITE_PNG_COMPRESSION, 3}))
      throw InputError(path + ": cannot encode the screenshot as PNG");
    WriteFileAtomically(path,
                        [&](std::ostream& os) { os.write(reinterpret_cast<const char*>(png.data()), png.size()); });
    controller_.model().Info("screenshot written to " + path);
  } catch (const std::exception& e) {
    controller_.ReportError(e.what(), "choose a folder you can write to");
  }
}

void App::ScriptFail(const std::string& message, int code) {
  if (exit_code_ != 0) return;
  std::cerr << "stationreg gui: " << message << "\n";
  exit_code_ = code;
  quit_ = true;
}

// ---------------------------------------------------------------------------------------------
// Scene

void App::ApplyViewSettings() {
  const Model& m = controller_.model();
  scene_.SetPointSize(m.point_size);
  scene_.SetEdl(m.edl);
  scene_.SetLod(m.lod, size_t(m.lod_budget));
  scene_.SetLodTarget(m.lod_target_ms);
}

void App::SyncScene(bool force) {
  if (!controller_.TakeSync() && !force) return;
  const Session* session = controller_.session();
  if (!session) return;
  const Model& m = controller_.model();
  const Project& project = session->project();
  const auto& st = m.stations();
  for (int i = 0; i < int(st.size()); ++i) {
    if (!st[i].loaded) continue;
    scene_.SetStationVisible(i, st[i].visible);
    scene_.SetStationColourMode(i, st[i].colour_mode);
    scene_.SetStationPose(i, DisplayPose(m, project, i));
  }
  scene_.SetColourMode(m.colour_mode);
  scene_.SetPlanesVisible(m.show_planes);
  scene_.SetNormalsVisible(m.show_normals);
  // The selected pair coloured by distance to the other station, when on and computed.
  const int pt = m.Find(m.target()), ps = m.Find(m.source());
  for (int i = 0; i < int(st.size()); ++i) {
    if (!st[i].loaded) continue;
    const auto* colours = m.colour_by_distance && (i == pt || i == ps) ? controller_.DistanceColours(i) : nullptr;
    const int version = colours ? controller_.distance_version() : -1;
    auto it = applied_distance_.find(i);
    if (it != applied_distance_.end() && it->second == version) continue;
    if (version < 0 && it == applied_distance_.end()) continue;
    scene_.SetStationColours(i, colours ? *colours : std::vector<std::array<unsigned char, 3>>{});
    if (version < 0) applied_distance_.erase(i);
    else applied_distance_[i] = version;
  }
  const CorrespondenceLines lines = MakeCorrespondenceLines(m, project, panels_.hover_match);
  scene_.SetCorrespondences(lines.a, lines.b, lines.inlier, m.show_correspondences);
  scene_.SetHighlight(lines.highlight, lines.ha, lines.hb);
  const int ti = m.Find(m.target()), si = m.Find(m.source());
  const auto& planes = controller_.planes();
  for (int i = 0; i < int(st.size()); ++i) {
    if (!st[i].loaded || i >= int(planes.size())) continue;
    scene_.SetPlaneStyles(i, PlaneStyles(m, planes[i], i, ti, si));
  }
  // The site's changes of the selected pair's latest run, as their own layer.
  if (const PairResult* cr = controller_.ChangesResult()) {
    const ChangeLayer layer = MakeChangeLayer(m, project, *cr, controller_.change_points(), m.selected_change);
    scene_.SetChanges(layer.a, layer.b, layer.selected, layer.points, m.change_colour, m.show_changes);
  } else {
    scene_.SetChanges({}, {}, {}, {}, m.change_colour, false);
  }
  const PairResult* fr = m.LatestFine();
  const bool corner = fr && fr->fine && fr->fine->has_corner && m.show_planes;
  scene_.SetCorner(corner, corner ? Apply(DisplayPose(m, project, ti), fr->fine->corner) : Vec3::Zero());
}

GlImage App::ImageTexture(int station, int image) {
  auto key = std::make_pair(station, image);
  auto it = textures_.find(key);
  if (it != textures_.end()) return it->second;
  GlImage& t = textures_[key];
  const Session* session = controller_.session();
  if (!session || station < 0 || station >= int(session->project().stations.size())) return t;
  const auto& imgs = session->project().stations[station].images;
  if (image < 0 || image >= int(imgs.size()) || imgs[image].image.empty()) return t;
  cv::Mat rgba;
  const cv::Mat& src = imgs[image].image;
  if (src.channels() == 1) cv::cvtColor(src, rgba, cv::COLOR_GRAY2RGBA);
  else cv::cvtColor(src, rgba, cv::COLOR_BGR2RGBA);
  GLuint id = 0;
  glGenTextures(1, &id);
  glBindTexture(GL_TEXTURE_2D, id);
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MIN_FILTER, GL_LINEAR);
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MAG_FILTER, GL_LINEAR);
  glPixelStorei(GL_UNPACK_ALIGNMENT, 1);
  glTexImage2D(GL_TEXTURE_2D, 0, GL_RGBA, rgba.cols, rgba.rows, 0, GL_RGBA, GL_UNSIGNED_BYTE, rgba.data);
  t.id = id;
  t.w = rgba.cols;
  t.h = rgba.rows;
  return t;
}

void App::ClearTextures() {
  for (auto& [k, t] : textures_) {
    GLuint id = t.id;
    if (id) glDeleteTextures(1, &id);
  }
  textures_.clear();
}

// ---------------------------------------------------------------------------------------------
// Script

void App::StepScript() {
  if (!scripted_ || quit_) return;
  while (pc_ < script_.size() && !quit_) {
    if (block_frames_ > 0 || !screenshot_path_.empty()) return;
    const ScriptCommand& c = script_[pc_];
    // Every command but these waits for the running job, so a script reads like a sequence.
    if (controller_.busy() && c.name != "frames" && c.name != "quit" && c.name != "cancel") return;
    const CommandSpec* spec = FindCommand(c.name);
    try {
      if (!spec) throw InputError("unknown command '" + c.name + "'");
      if (spec->needs_project && !controller_.session()) throw InputError(c.name + " needs an open project");
      const bool go_on = spec->run(*this, c);
      ++pc_;
      if (!go_on) return;
    } catch (const std::exception& e) {
      ScriptFail(opt_.script + ":" + std::to_string(c.line) + ": " + e.what());
      return;
    }
  }
}

}  // namespace

std::string ScriptHelpText() { return ScriptHelp(); }

int RunGui(const GuiOptions& options) {
  App app(options);
  return app.Run();
}

}  // namespace stationreg::ui
