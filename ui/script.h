#pragma once
// Command scripts for the window (`stationreg gui PROJECT --script FILE`): one command a line, `#`
// starts a comment. Used for end-to-end tests and demos; an error ends the program non-zero.
//
//   open PROJECT                 select-pair TARGET SOURCE      run coarse|fine|all
//   coarse-from auto|photos|planes|geometry   (how the next coarse step aligns the pair)
//   wait                         show-planes on|off             show-matches on|off
//   show-normals on|off          show-correspondences on|off    camera top|front|side|fit
//   colour-mode photo|station|intensity|plane                   point-size N
//   station-colour STATION view|photo|station|intensity|plane   (one station's own colour mode)
//   lod on|off                   edl on|off                     pose original|coarse|fine|current
//   reject-plane-pair T S        force-plane-pair T S           highlight-match N
//   inliers-only on|off          visible STATION on|off         undo        redo
//   orbit DEGREES [FRAMES]       frames N                       screenshot FILE.png
//   export FILE                  save FILE                      quit
//   expect-status STATION STATUS (STATUS may be two words, e.g. `not registered`; a different
//   status ends the program with exit code 3)
//   drop FILE...                 (as if the files were dropped on the window: a project opens, clouds
//                                 are added as stations)
// Plane picks (as the operator does them with the mouse):
//   click-mode navigate|select-plane|seed-plane   click X Y (a left click at view pixels)
//   click-point STATION X Y Z  (a left click where that point of the station's frame is drawn)
//   seed-plane STATION X Y Z   (grow a plane from the station's point nearest X Y Z, without the view)
//   select-plane-pair N        pair-picked-planes (pair the picked target and source planes by hand)
//   expect-planes STATION N    expect-picked-planes T S (-1: none)    expect-selected-plane-pair N
//   (a different count or pick ends the program with exit code 3)
#include <string>
#include <vector>

namespace stationreg::ui {

struct ScriptCommand {
  int line = 0;  // 1-based line in the script
  std::string name;
  std::vector<std::string> args;
};

// Parses and checks the script text (command names and argument counts and values). Throws
// InputError naming `source` and the line for an unknown command or a bad argument.
std::vector<ScriptCommand> ParseScript(const std::string& text, const std::string& source = "script");
std::vector<ScriptCommand> LoadScript(const std::string& path);

// "on"/"off" (also true/false, 1/0); throws InputError naming the command's line otherwise.
bool ParseOnOff(const ScriptCommand& c, size_t arg);

}  // namespace stationreg::ui
