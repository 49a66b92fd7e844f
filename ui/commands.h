#pragma once
// The window's script commands as one table: name, arguments, argument checks, the action (on the
// controller, or on the window for what only the window does: camera, frames, screenshots, clicks in
// the view) and help. Parsing (script.h), execution (the window's script runner) and
// `stationreg gui --script-help` all read it.
#include <functional>
#include <string>
#include <vector>

#include "core/geometry/transform.h"
#include "ui/model.h"
#include "ui/script.h"

namespace stationreg::ui {

class Controller;

// What a command may ask of the window beyond the controller.
class ScriptHost {
 public:
  virtual ~ScriptHost() = default;
  virtual Controller& controller() = 0;
  virtual void ApplyCamera(CameraPreset preset) = 0;
  virtual void Orbit(double degrees, int frames) = 0;  // over `frames` frames; the script waits
  virtual void WaitFrames(int frames) = 0;
  virtual void Screenshot(const std::string& path) = 0;  // the whole window, as the next frame draws it
  // Where a point of a station's frame is drawn, in view pixels; false when not in the view.
  virtual bool StationPointToView(int station, const Vec3& local, double* x, double* y) = 0;
  virtual void ClickView(double x, double y) = 0;  // a left click in the 3D view
  // A left drag in the 3D view from (x0, y0) to (x1, y1) in `steps` moves, shift held when `turn`.
  virtual void DragView(double x0, double y0, double x1, double y1, bool turn, int steps) = 0;
  // Brings the photo matches (or the link graph when it is shown, else the log) to the front.
  virtual void ShowMatchesTab() = 0;
  virtual void ShowTab(DetailsTab tab) = 0;  // brings that tab of the panel under the view to the front
  virtual void Quit() = 0;
  // An expectation of the command on script line `line` did not hold: the run ends with exit code 3.
  virtual void Expectation(int line, const std::string& message) = 0;
};

struct CommandSpec {
  std::string name;
  std::string arguments;  // e.g. "TARGET SOURCE"
  size_t min_args = 0, max_args = 0;
  std::string help;
  bool needs_project = false;
  // Throws InputError when the arguments are not valid (at parse time, before anything runs).
  std::function<void(const ScriptCommand&)> check;
  // Runs the command. Returns false when the script must let a frame pass before the next command
  // (it started a job, a wait, a screenshot); the next command also waits for the running job.
  std::function<bool(ScriptHost&, const ScriptCommand&)> run;
};

const std::vector<CommandSpec>& Commands();
const CommandSpec* FindCommand(const std::string& name);
// Every command with its arguments and help, one a line (`--script-help`).
std::string ScriptHelp();

}  // namespace stationreg::ui
