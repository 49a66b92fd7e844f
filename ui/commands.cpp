#include "ui/commands.h"

#include <algorithm>
#include <functional>
#include <iostream>
#include <sstream>

#include "core/common/error.h"
#include "core/pipeline/options_table.h"
#include "ui/controller.h"
#include "ui/links.h"
#include "ui/view_state.h"

namespace stationreg::ui {
namespace {

bool IsInt(const std::string& s) {
  if (s.empty()) return false;
  size_t i = (s[0] == '-') ? 1 : 0;
  if (i == s.size()) return false;
  for (; i < s.size(); ++i)
    if (s[i] < '0' || s[i] > '9') return false;
  return true;
}

bool IsNumber(const std::string& s) {
  try {
    size_t used = 0;
    std::stod(s, &used);
    return used == s.size();
  } catch (...) {
    return false;
  }
}

void OneOf(const ScriptCommand& c, size_t arg, const std::vector<std::string>& choices) {
  if (std::find(choices.begin(), choices.end(), c.args[arg]) != choices.end()) return;
  std::string list;
  for (size_t i = 0; i < choices.size(); ++i) list += (i ? (i + 1 == choices.size() ? " or " : ", ") : "") + choices[i];
  throw InputError(c.name + " expects " + list + ", got '" + c.args[arg] + "'");
}

void Ints(const ScriptCommand& c, std::initializer_list<size_t> args, const std::string& what) {
  for (size_t a : args)
    if (!IsInt(c.args[a])) throw InputError(c.name + " expects " + what + ", got '" + c.args[a] + "'");
}

void Numbers(const ScriptCommand& c, size_t from, size_t to, const std::string& what) {
  for (size_t a = from; a < to && a < c.args.size(); ++a)
    if (!IsNumber(c.args[a])) throw InputError(c.name + " expects " + what + ", got '" + c.args[a] + "'");
}

// A registration option by its dotted name from the option table (as `register --set`), and its value as the
// table takes it (a bool also as on/off, like the script's other switches).
const OptionInfo& ScriptOption(const ScriptCommand& c) {
  const OptionInfo* f = FindOption(c.args[0]);
  if (!f) {
    // The table's own message: the nearest names, as `register --set` gives them.
    PipelineOptions o;
    try {
      SetOption(&o, c.args[0], c.args[1]);
    } catch (const InputError& e) {
      throw InputError("set: " + std::string(e.what()));
    }
    throw InputError("set: unknown option '" + c.args[0] + "'");
  }
  return *f;
}

std::string OptionValue(const ScriptCommand& c) {
  const OptionInfo& f = ScriptOption(c);
  if (f.type == OptionType::kBool && (c.args[1] == "on" || c.args[1] == "off"))
    return c.args[1] == "on" ? "true" : "false";
  return c.args[1];
}

int Station(Controller& ctl, const std::string& id, bool loaded = false) {
  const int i = ctl.model().Find(id);
  if (i < 0) throw InputError("no station '" + id + "'");
  if (loaded && !ctl.model().stations()[i].loaded) throw InputError("station " + id + " is not loaded");
  return i;
}

// An on/off command that sets one model flag and refreshes the scene.
CommandSpec Toggle(const std::string& name, const std::string& help, bool Model::*flag) {
  return {name,
          "on|off",
          1,
          1,
          help,
          false,
          [](const ScriptCommand& c) { ParseOnOff(c, 0); },
          [flag](ScriptHost& h, const ScriptCommand& c) {
            h.controller().model().*flag = ParseOnOff(c, 0);
            h.controller().MarkSync();
            return true;
          }};
}

std::vector<CommandSpec> MakeCommands() {
  std::vector<CommandSpec> t;
  auto none = [](const ScriptCommand&) {};
  // Project.
  t.push_back({"open", "PROJECT", 1, 1, "open a project file (its saved registration is read back)", false, none,
               [](ScriptHost& h, const ScriptCommand& c) {
                 h.controller().OpenProject(c.args[0]);
                 return false;
               }});
  t.push_back({"save", "PROJECT", 1, 1, "save the project and, beside it, its registration (PROJECT.result.json)", true,
               none, [](ScriptHost& h, const ScriptCommand& c) {
                 h.controller().SaveProject(c.args[0]);
                 return true;
               }});
  t.push_back({"drop", "FILE...", 1, 64,
               "as if the files were dropped on the window: a project opens, clouds are added as stations", false, none,
               [](ScriptHost& h, const ScriptCommand& c) {
                 h.controller().Drop(c.args);
                 return false;
               }});
  t.push_back({"remove-station", "STATION", 1, 1, "remove a station (the registration of the others is kept)", true,
               none, [](ScriptHost& h, const ScriptCommand& c) {
                 h.controller().RemoveStation(Station(h.controller(), c.args[0]));
                 return false;
               }});
  t.push_back({"export", "FILE [merged]", 1, 2,
               "write the result in effect (.json, as register --json), the matches (.csv), the report (.html) or the "
               "merged cloud (.ply .pcd .xyz .las) or the registered job (.e57, one scan per station; with `merged`, "
               "one merged scan in world coordinates as export --merged)",
               true,
               [](const ScriptCommand& c) {
                 if (c.args.size() == 2) OneOf(c, 1, {"merged"});
               },
               [](ScriptHost& h, const ScriptCommand& c) {
                 h.controller().Export(c.args[0], c.args.size() == 2);
                 return !h.controller().busy();
               }});
  t.push_back({"answer", "WORD|N", 1, 1,
               "the answer to the next question (its first word, e.g. leave, include, cancel, export; or its number)",
               false, none, [](ScriptHost& h, const ScriptCommand& c) {
                 std::string a = c.args[0];
                 std::transform(a.begin(), a.end(), a.begin(), [](unsigned char ch) { return std::tolower(ch); });
                 h.controller().next_answer = a;
                 return true;
               }});
  // Registration.
  t.push_back({"select-pair", "TARGET SOURCE", 2, 2, "select the pair to register (source onto target)", true, none,
               [](ScriptHost& h, const ScriptCommand& c) {
                 h.controller().SelectPair(c.args[0], c.args[1]);
                 return true;
               }});
  t.push_back({"run", "coarse|fine|all", 1, 1, "register the selected pair", true,
               [](const ScriptCommand& c) {
                 OneOf(c, 0, {"coarse", "fine", "all"});
               },
               [](ScriptHost& h, const ScriptCommand& c) {
                 const std::string& v = c.args[0];
                 h.controller().Register(v == "coarse" ? Stage::kCoarse : v == "fine" ? Stage::kFine : Stage::kAll);
                 return false;
               }});
  t.push_back({"register-all", "", 0, 0,
               "register every pair of the project as `stationreg register` does (pose graph and loop check included)",
               true, none, [](ScriptHost& h, const ScriptCommand&) {
                 h.controller().RegisterAll();
                 return false;
               }});
  t.push_back({"find-pairs", "", 0, 0,
               "find the project's pairs as `stationreg register --pairs auto` does (candidates from photos, poses and "
               "plane layout, each verified); the accepted ones become the project's pairs",
               true, none, [](ScriptHost& h, const ScriptCommand&) {
                 h.controller().FindPairs();
                 return false;
               }});
  t.push_back({"drop-link", "TARGET SOURCE", 2, 2,
               "drop a link: left out of the poses at once and of the project's pairs (Register all runs without it)",
               true, none, [](ScriptHost& h, const ScriptCommand& c) {
                 h.controller().DropLink(c.args[0], c.args[1]);
                 return true;
               }});
  t.push_back({"add-link", "TARGET SOURCE", 2, 2,
               "add a link to the project's pairs (not run until register-all or a run of the pair)", true, none,
               [](ScriptHost& h, const ScriptCommand& c) {
                 h.controller().AddLink(c.args[0], c.args[1]);
                 return true;
               }});
  t.push_back({"cancel", "", 0, 0, "cancel the running job (does not wait for it)", false, none,
               [](ScriptHost& h, const ScriptCommand&) {
                 h.controller().Cancel();
                 return false;
               }});
  t.push_back({"coarse-from", "auto|photos|planes|geometry", 1, 1, "how the next coarse step aligns the pair", false,
               [](const ScriptCommand& c) { OneOf(c, 0, EnumNames<CoarseMode>()); },
               [](ScriptHost& h, const ScriptCommand& c) {
                 h.controller().options().coarse_mode = EnumFromString<CoarseMode>(c.args[0], "coarse-from");
                 return true;
               }});
  t.push_back({"set", "OPTION VALUE", 2, 2,
               "set a registration option by its dotted name, as register --set (e.g. coarse.min_matches 20)", false,
               [](const ScriptCommand& c) { OptionValue(c); },
               [](ScriptHost& h, const ScriptCommand& c) {
                 PipelineOptions o = h.controller().options();
                 SetOption(&o, c.args[0], OptionValue(c));
                 o.Check();  // an invalid value is refused, the options in force stay as they were
                 h.controller().options() = o;
                 return true;
               }});
  t.push_back({"undo", "", 0, 0, "undo the last registration step (a whole register-all at once)", true, none,
               [](ScriptHost& h, const ScriptCommand&) {
                 h.controller().Undo();
                 return true;
               }});
  t.push_back({"redo", "", 0, 0, "redo what undo undid", true, none, [](ScriptHost& h, const ScriptCommand&) {
                 h.controller().Redo();
                 return true;
               }});
  t.push_back({"wait", "", 0, 0, "wait for the running job", false, none,
               [](ScriptHost&, const ScriptCommand&) { return true; }});
  // Plane choices.
  t.push_back({"reject-plane-pair", "T S", 2, 2,
               "reject the plane pair (target plane id, source plane id) for the next fine run", false,
               [](const ScriptCommand& c) {
                 Ints(c, {0, 1}, "two plane ids");
               },
               [](ScriptHost& h, const ScriptCommand& c) {
                 h.controller().RejectPlanePair(std::stoi(c.args[0]), std::stoi(c.args[1]));
                 return true;
               }});
  t.push_back({"force-plane-pair", "T S", 2, 2, "force the plane pair into the next fine run", false,
               [](const ScriptCommand& c) {
                 Ints(c, {0, 1}, "two plane ids");
               },
               [](ScriptHost& h, const ScriptCommand& c) {
                 h.controller().ForcePlanePair(std::stoi(c.args[0]), std::stoi(c.args[1]));
                 return true;
               }});
  t.push_back({"select-plane-pair", "N", 1, 1, "select candidate pair N of the latest fine result (-1: none)", false,
               [](const ScriptCommand& c) { Ints(c, {0}, "an integer"); },
               [](ScriptHost& h, const ScriptCommand& c) {
                 Model& m = h.controller().model();
                 const int k = std::stoi(c.args[0]);
                 const PairResult* r = m.LatestFine();
                 if (!r || !r->fine || k < -1 || k >= int(r->fine->plane_pairs.size()))
                   throw InputError("select-plane-pair " + c.args[0] + ": no such pair in the latest fine result");
                 m.selected_plane_pair = k;
                 if (k >= 0) {
                   m.hand_target_plane = r->fine->plane_pairs[k].target_plane;
                   m.hand_source_plane = r->fine->plane_pairs[k].source_plane;
                 }
                 h.controller().MarkSync();
                 return true;
               }});
  t.push_back({"pair-picked-planes", "", 0, 0, "pair the picked target and source planes by hand", false, none,
               [](ScriptHost& h, const ScriptCommand&) {
                 h.controller().PairPickedPlanes();
                 return true;
               }});
  t.push_back({"click-mode", "navigate|select-plane|seed-plane|pick-points|move-source", 1, 1,
               "what a left click in the 3D view does", false,
               [](const ScriptCommand& c) { ParseClickMode(c.args[0]); },
               [](ScriptHost& h, const ScriptCommand& c) {
                 Model& m = h.controller().model();
                 m.click_mode = ParseClickMode(c.args[0]);
                 if (m.click_mode == ClickMode::kSelectPlane || m.click_mode == ClickMode::kSeedPlane)
                   m.show_planes = true;
                 h.controller().MarkSync();
                 return true;
               }});
  auto click = [](ScriptHost& h, const ScriptCommand& c) {
    Controller& ctl = h.controller();
    double x = 0, y = 0;
    if (c.name == "click") {
      x = std::stod(c.args[0]);
      y = std::stod(c.args[1]);
    } else {
      const int i = Station(ctl, c.args[0], true);
      const Vec3 local(std::stod(c.args[1]), std::stod(c.args[2]), std::stod(c.args[3]));
      if (!h.StationPointToView(i, local, &x, &y))
        throw InputError(c.name + ": the point is not in the view; set the camera first");
    }
    if (ctl.model().click_mode == ClickMode::kNavigate)
      throw InputError(c.name +
                       " picks nothing in navigate mode: set click-mode select-plane, seed-plane or pick-points first");
    h.ClickView(x, y);
    return !ctl.busy();
  };
  t.push_back({"click", "X Y", 2, 2, "a left click at view pixels", true,
               [](const ScriptCommand& c) { Numbers(c, 0, 2, "X Y (view pixels)"); }, click});
  t.push_back({"click-point", "STATION X Y Z", 4, 4, "a left click where that point of the station's frame is drawn",
               true, [](const ScriptCommand& c) { Numbers(c, 1, 4, "STATION X Y Z (metres, station frame)"); }, click});
  t.push_back({"seed-plane", "STATION X Y Z", 4, 4, "grow a plane from the station's point nearest X Y Z", true,
               [](const ScriptCommand& c) { Numbers(c, 1, 4, "STATION X Y Z (metres, station frame)"); },
               [](ScriptHost& h, const ScriptCommand& c) {
                 Controller& ctl = h.controller();
                 const int i = Station(ctl, c.args[0], true);
                 ctl.SeedPlane(
                     i, ctl.NearestPoint(i, Vec3(std::stod(c.args[1]), std::stod(c.args[2]), std::stod(c.args[3]))));
                 return false;
               }});
  // The site's changes (the free-space test's clusters of the selected pair's latest run).
  t.push_back(
      Toggle("show-changes", "draw the site's changes of the selected pair as their own layer", &Model::show_changes));
  t.push_back({"change-colour", "R G B", 3, 3, "the changes layer's colour (0-255 each)", false,
               [](const ScriptCommand& c) {
                 Ints(c, {0, 1, 2}, "R G B (0-255)");
                 for (size_t a = 0; a < 3; ++a)
                   if (std::stoi(c.args[a]) < 0 || std::stoi(c.args[a]) > 255)
                     throw InputError("change-colour expects R G B in 0-255, got '" + c.args[a] + "'");
               },
               [](ScriptHost& h, const ScriptCommand& c) {
                 for (size_t a = 0; a < 3; ++a)
                   h.controller().model().change_colour[a] = (unsigned char)std::stoi(c.args[a]);
                 h.controller().MarkSync();
                 return true;
               }});
  t.push_back({"frame-change", "N", 1, 1,
               "select change N (1-based, as the report numbers them; 0: none) and frame it in the 3D view", true,
               [](const ScriptCommand& c) { Ints(c, {0}, "an integer"); },
               [](ScriptHost& h, const ScriptCommand& c) {
                 h.controller().SelectChange(std::stoi(c.args[0]) - 1);
                 return true;
               }});
  t.push_back(
      {"print-changes", "", 0, 0,
       "print the selected pair's changes (one `change N station= points= cloud_points= centre= size= "
       "depth_m= box_world=` line each: centre is the cluster's in the target frame, box_world its box's centre in the view)",
       true, none, [](ScriptHost& h, const ScriptCommand&) {
         Controller& ctl = h.controller();
         const PairResult* r = ctl.ChangesResult();
         if (!r) throw InputError("print-changes: the selected pair has no run with a free-space test");
         const ChangeLayer layer = MakeChangeLayer(ctl.model(), ctl.session()->project(), *r, ctl.change_points(),
                                                   ctl.model().selected_change);
         std::cout << Fmt("changes %zu drawn_points=%zu shown=%d\n", layer.rows.size(), layer.points.size(),
                          int(ctl.model().show_changes));
         for (const ChangeRow& w : layer.rows)
           std::cout << Fmt(
               "change %d station=%s points=%d cloud_points=%zu centre=%.4f,%.4f,%.4f "
               "size=%.4f,%.4f,%.4f depth_m=%.4f box_world=%.4f,%.4f,%.4f\n",
               w.number, w.station.c_str(), w.points, w.cloud_points, w.centre.x(), w.centre.y(), w.centre.z(),
               w.size.x(), w.size.y(), w.size.z(), w.depth_m, w.world_centre.x(), w.world_centre.y(),
               w.world_centre.z());
         std::cout << std::flush;
         return true;
       }});
  // The explanation of the selected pair's latest run.
  t.push_back({"print-explain", "", 0, 0,
               "print the selected pair's latest run as `register --explain` does (each line after `explain: `)", true,
               none, [](ScriptHost& h, const ScriptCommand&) {
                 const Model& m = h.controller().model();
                 const RegistrationStep* st = m.LatestStep(m.target(), m.source());
                 if (!st) throw InputError("print-explain: no run yet for " + m.source() + " -> " + m.target());
                 for (const std::string& l : ExplainPair(st->result)) std::cout << "explain: " << l << "\n";
                 std::cout << std::flush;
                 return true;
               }});
  // Alignment by hand.
  t.push_back({"hand-point", "target|source X Y Z", 4, 4,
               "pick the selected pair's target or source point nearest X Y Z (its frame) for the alignment by hand, "
               "as a click in pick-points mode does",
               true,
               [](const ScriptCommand& c) {
                 OneOf(c, 0, {"target", "source"});
                 Numbers(c, 1, 4, "X Y Z (metres, station frame)");
               },
               [](ScriptHost& h, const ScriptCommand& c) {
                 Controller& ctl = h.controller();
                 const int i = Station(ctl, c.args[0] == "target" ? ctl.model().target() : ctl.model().source(), true);
                 ctl.AddHandPoint(
                     i, ctl.NearestPoint(i, Vec3(std::stod(c.args[1]), std::stod(c.args[2]), std::stod(c.args[3]))));
                 return true;
               }});
  t.push_back({"remove-hand-pair", "N", 1, 1, "remove point pair N (1-based) of the alignment by hand", true,
               [](const ScriptCommand& c) { Ints(c, {0}, "an integer"); },
               [](ScriptHost& h, const ScriptCommand& c) {
                 h.controller().RemoveHandPair(std::stoi(c.args[0]) - 1);
                 return true;
               }});
  t.push_back({"clear-hand-points", "", 0, 0, "forget the point pairs of the alignment by hand", true, none,
               [](ScriptHost& h, const ScriptCommand&) {
                 h.controller().ClearHandPoints();
                 return true;
               }});
  t.push_back({"photo-point", "target|source PHOTO U V", 4, 4,
               "a click at pixel (U, V) of the pair's target or source photo PHOTO (0-based) in the Align by hand tab: "
               "the point that photo sees there becomes one half of a point pair",
               true,
               [](const ScriptCommand& c) {
                 OneOf(c, 0, {"target", "source"});
                 Numbers(c, 1, 4, "PHOTO U V");
               },
               [](ScriptHost& h, const ScriptCommand& c) {
                 Controller& ctl = h.controller();
                 const int i = Station(ctl, c.args[0] == "target" ? ctl.model().target() : ctl.model().source(), true);
                 ctl.PickOnPhoto(i, std::stoi(c.args[1]), std::stod(c.args[2]), std::stod(c.args[3]));
                 return true;
               }});
  t.push_back({"print-photo-marks", "", 0, 0,
               "print where the pair's photos see each picked point (one `photo-mark T1|S1|T?|S? photo=K u= v=` line "
               "for each photo that sees it)",
               true, none, [](ScriptHost& h, const ScriptCommand&) {
                 const Controller& ctl = h.controller();
                 const Model& m = ctl.model();
                 const auto& hp = ctl.hand_points();
                 if (!ctl.session() || hp.target != m.target() || hp.source != m.source()) return true;
                 const Project& project = ctl.session()->project();
                 auto print = [&](bool target, const Vec3& local, const std::string& name) {
                   const int i = m.Find(target ? m.target() : m.source());
                   for (int k = 0; k < int(project.stations[size_t(i)].images.size()); ++k)
                     if (const auto px = ctl.PhotoPixel(i, k, local))
                       std::cout << Fmt("photo-mark %s photo=%d u=%.2f v=%.2f\n", name.c_str(), k, px->x(), px->y());
                 };
                 for (size_t q = 0; q < hp.pairs.size(); ++q) {
                   print(true, hp.pairs[q].first, Fmt("T%zu", q + 1));
                   print(false, hp.pairs[q].second, Fmt("S%zu", q + 1));
                 }
                 if (hp.target_point) print(true, *hp.target_point, "T?");
                 if (hp.source_point) print(false, *hp.source_point, "S?");
                 std::cout << std::flush;
                 return true;
               }});
  t.push_back({"align-by-hand", "", 0, 0,
               "align the selected pair from its picked point pairs (three or more), then the fine stage and the "
               "acceptance tests, as `stationreg align --points`",
               true, none, [](ScriptHost& h, const ScriptCommand&) {
                 h.controller().AlignByHand();
                 return false;
               }});
  t.push_back({"move-source", "DX DY DZ YAW_DEG", 4, 4,
               "move the selected pair's source by hand from where it is drawn: a turn of YAW_DEG (counter-clockwise "
               "seen from above) about the vertical through its set-up point, then DX DY DZ metres (world)",
               true, [](const ScriptCommand& c) { Numbers(c, 0, 4, "DX DY DZ YAW_DEG"); },
               [](ScriptHost& h, const ScriptCommand& c) {
                 h.controller().MoveSource(Vec3(std::stod(c.args[0]), std::stod(c.args[1]), std::stod(c.args[2])),
                                           std::stod(c.args[3]));
                 return true;
               }});
  t.push_back({"drag-source", "X0 Y0 X1 Y1 [turn]", 4, 5,
               "a left drag in the 3D view in click-mode move-source: the source moves over the ground (with `turn`, "
               "shift held: it turns about its set-up point)",
               true,
               [](const ScriptCommand& c) {
                 Numbers(c, 0, 4, "X0 Y0 X1 Y1 (view pixels)");
                 if (c.args.size() == 5) OneOf(c, 4, {"turn"});
               },
               [](ScriptHost& h, const ScriptCommand& c) {
                 if (h.controller().model().click_mode != ClickMode::kMoveSource)
                   throw InputError("drag-source moves nothing unless click-mode is move-source");
                 h.DragView(std::stod(c.args[0]), std::stod(c.args[1]), std::stod(c.args[2]), std::stod(c.args[3]),
                            c.args.size() == 5, 16);
                 return true;
               }});
  t.push_back({"align-moved", "", 0, 0,
               "align the selected pair from where its source was placed by hand, then the fine stage and the "
               "acceptance tests, as `stationreg align --transform` with the transform it logs",
               true, none, [](ScriptHost& h, const ScriptCommand&) {
                 h.controller().AlignFromMovedSource();
                 return false;
               }});
  t.push_back({"print-moved", "", 0, 0,
               "print where the selected pair's source was placed by hand (`moved-source target_from_source=` and "
               "16 numbers, row-major; `moved-source none` when it was not moved)",
               true, none, [](ScriptHost& h, const ScriptCommand&) {
                 const std::optional<Mat4> t = h.controller().MovedSource();
                 std::string line = "moved-source";
                 if (!t) line += " none";
                 else {
                   line += " target_from_source=";
                   for (int k = 0; k < 16; ++k) line += Fmt("%s%.17g", k ? "," : "", (*t)(k / 4, k % 4));
                 }
                 std::cout << line << std::endl;
                 return true;
               }});
  t.push_back({"reset-moved", "", 0, 0, "draw the selected pair's source at its pose again", true, none,
               [](ScriptHost& h, const ScriptCommand&) {
                 h.controller().ResetMovedSource();
                 return true;
               }});
  t.push_back({"save-hand-points", "FILE.csv", 1, 1,
               "write the picked point pairs as `stationreg align --points` reads them", true, none,
               [](ScriptHost& h, const ScriptCommand& c) {
                 h.controller().SaveHandPoints(c.args[0]);
                 return true;
               }});
  t.push_back({"print-hand-pairs", "", 0, 0,
               "print the picked point pairs (one `hand-pair N target= source= estimate_mm= result_mm=` line each; -1 "
               "where not aligned yet)",
               true, none, [](ScriptHost& h, const ScriptCommand&) {
                 const Controller& ctl = h.controller();
                 const auto& hp = ctl.hand_points();
                 const auto& hr = ctl.hand_result();
                 const bool same = hr && hr->target == hp.target && hr->source == hp.source && hr->pairs == hp.pairs;
                 for (size_t k = 0; k < hp.pairs.size(); ++k) {
                   const auto& [t, q] = hp.pairs[k];
                   const double e = same && k < hr->estimate_residuals.size() ? hr->estimate_residuals[k] * 1000 : -1;
                   const double f = same && k < hr->residuals.size() ? hr->residuals[k] * 1000 : -1;
                   std::cout << Fmt(
                       "hand-pair %zu target=%.4f,%.4f,%.4f source=%.4f,%.4f,%.4f estimate_mm=%.2f "
                       "result_mm=%.2f\n",
                       k + 1, t.x(), t.y(), t.z(), q.x(), q.y(), q.z(), e, f);
                 }
                 std::cout << std::flush;
                 return true;
               }});
  t.push_back({"expect-hand-pairs", "N", 1, 1, "the alignment by hand has N point pairs picked", true,
               [](const ScriptCommand& c) { Ints(c, {0}, "an integer"); },
               [](ScriptHost& h, const ScriptCommand& c) {
                 const auto& hp = h.controller().hand_points();
                 const Model& m = h.controller().model();
                 const size_t got = hp.target == m.target() && hp.source == m.source() ? hp.pairs.size() : 0;
                 if (got != size_t(std::stoi(c.args[0])))
                   h.Expectation(c.line, Fmt("%zu point pairs picked, expected %s", got, c.args[0].c_str()));
                 return true;
               }});
  // View.
  t.push_back(Toggle("show-planes", "draw the planes", &Model::show_planes));
  t.push_back(Toggle("show-normals", "draw the plane normals", &Model::show_normals));
  t.push_back(
      Toggle("show-correspondences", "draw the 3D lines between corresponding points", &Model::show_correspondences));
  t.push_back(Toggle("outlier-lines", "also draw the coarse outliers' 3D lines (inliers are always drawn)",
                     &Model::show_outlier_lines));
  t.push_back(Toggle("markers", "draw the station markers and the links between them", &Model::show_markers));
  t.push_back({"colour-by-distance", "on|off", 1, 1,
               "colour the selected pair by each point's distance to the other station (CloudCompare's C2C; blue 0, "
               "red at the overlap distance, grey beyond)",
               false, [](const ScriptCommand& c) { ParseOnOff(c, 0); },
               [](ScriptHost& h, const ScriptCommand& c) {
                 h.controller().SetColourByDistance(ParseOnOff(c, 0));
                 return false;  // the computation starts with the next frame; the next command waits for it
               }});
  t.push_back({"show-matches", "on|off", 1, 1, "bring the photo matches view to the front", false,
               [](const ScriptCommand& c) { ParseOnOff(c, 0); },
               [](ScriptHost& h, const ScriptCommand& c) {
                 h.controller().model().show_matches = ParseOnOff(c, 0);
                 h.ShowMatchesTab();
                 return true;
               }});
  t.push_back({"show-graph", "on|off", 1, 1, "bring the link graph to the front", false,
               [](const ScriptCommand& c) { ParseOnOff(c, 0); },
               [](ScriptHost& h, const ScriptCommand& c) {
                 h.controller().model().show_link_graph = ParseOnOff(c, 0);
                 h.ShowMatchesTab();
                 return true;
               }});
  std::string tab_names;
  for (const std::string& n : EnumNames<DetailsTab>()) tab_names += (tab_names.empty() ? "" : "|") + n;
  t.push_back({"tab", tab_names, 1, 1, "bring a tab of the panel under the view to the front", false,
               [](const ScriptCommand& c) { EnumFromString<DetailsTab>(c.args[0], "tab"); },
               [](ScriptHost& h, const ScriptCommand& c) {
                 h.ShowTab(EnumFromString<DetailsTab>(c.args[0], "tab"));
                 return true;
               }});
  t.push_back({"inliers-only", "on|off", 1, 1, "show only the inlier matches", false,
               [](const ScriptCommand& c) { ParseOnOff(c, 0); },
               [](ScriptHost& h, const ScriptCommand& c) {
                 h.controller().model().match_filter.inliers_only = ParseOnOff(c, 0);
                 h.controller().MarkSync();
                 return true;
               }});
  t.push_back({"highlight-match", "N", 1, 1, "highlight match N of the latest coarse result (photos and 3D)", false,
               [](const ScriptCommand& c) { Ints(c, {0}, "an integer"); },
               [](ScriptHost& h, const ScriptCommand& c) {
                 Model& m = h.controller().model();
                 const int k = std::stoi(c.args[0]);
                 const PairResult* r = m.LatestCoarse();
                 if (!r || !r->coarse || k < 0 || k >= int(r->coarse->image_matches.size()))
                   throw InputError("highlight-match " + c.args[0] + ": no such match in the latest coarse result");
                 m.highlighted_match = k;
                 const auto pairs = ImagePairs(*r->coarse);
                 const auto& mt = r->coarse->image_matches[k];
                 for (int q = 0; q < int(pairs.size()); ++q)
                   if (pairs[q] == std::make_pair(mt.target_image, mt.source_image)) m.match_filter.image_pair = q;
                 h.controller().MarkSync();
                 return true;
               }});
  t.push_back({"camera", "top|front|side|fit", 1, 1, "set the camera", false,
               [](const ScriptCommand& c) { ParseCameraPreset(c.args[0]); },
               [](ScriptHost& h, const ScriptCommand& c) {
                 h.ApplyCamera(ParseCameraPreset(c.args[0]));
                 return true;
               }});
  auto colour = [](ScriptHost& h, const ScriptCommand& c) {
    h.controller().model().colour_mode = ParseColourMode(c.args[0]);
    h.controller().MarkSync();
    return true;
  };
  auto colour_check = [](const ScriptCommand& c) { ParseColourMode(c.args[0]); };
  t.push_back({"colour-mode", "photo|station|intensity|plane", 1, 1, "how the points are coloured", false, colour_check,
               colour});
  t.push_back({"color-mode", "photo|station|intensity|plane", 1, 1, "as colour-mode", false, colour_check, colour});
  auto station_colour = [](ScriptHost& h, const ScriptCommand& c) {
    Controller& ctl = h.controller();
    const int i = Station(ctl, c.args[0]);
    ctl.model().stations()[i].colour_mode =
        c.args[1] == "view" ? std::nullopt : std::optional<ColourMode>(ParseColourMode(c.args[1]));
    ctl.MarkSync();
    return true;
  };
  auto station_colour_check = [](const ScriptCommand& c) {
    if (c.args[1] != "view") ParseColourMode(c.args[1]);
  };
  t.push_back({"station-colour", "STATION view|photo|station|intensity|plane", 2, 2, "one station's own colour mode",
               false, station_colour_check, station_colour});
  t.push_back({"station-color", "STATION view|photo|station|intensity|plane", 2, 2, "as station-colour", false,
               station_colour_check, station_colour});
  t.push_back({"point-size", "N", 1, 1, "point size in pixels", false,
               [](const ScriptCommand& c) {
                 if (!(IsNumber(c.args[0]) && std::stod(c.args[0]) > 0))
                   throw InputError("point-size expects a positive number, got '" + c.args[0] + "'");
               },
               [](ScriptHost& h, const ScriptCommand& c) {
                 h.controller().model().point_size = std::stof(c.args[0]);
                 return true;
               }});
  t.push_back({"lod", "on|off", 1, 1, "level of detail while the camera moves", false,
               [](const ScriptCommand& c) { ParseOnOff(c, 0); },
               [](ScriptHost& h, const ScriptCommand& c) {
                 h.controller().model().lod = ParseOnOff(c, 0);
                 return true;
               }});
  t.push_back({"lod-target", "MS", 1, 1,
               "moving frame target: fewer points while moving when the frames measured would take longer (0: off)",
               false,
               [](const ScriptCommand& c) {
                 if (!(IsNumber(c.args[0]) && std::stod(c.args[0]) >= 0 && std::stod(c.args[0]) <= 1000))
                   throw InputError("lod-target expects milliseconds from 0 to 1000, got '" + c.args[0] + "'");
               },
               [](ScriptHost& h, const ScriptCommand& c) {
                 h.controller().model().lod_target_ms = std::stof(c.args[0]);
                 return true;
               }});
  t.push_back({"edl", "on|off", 1, 1, "eye-dome lighting", false, [](const ScriptCommand& c) { ParseOnOff(c, 0); },
               [](ScriptHost& h, const ScriptCommand& c) {
                 h.controller().model().edl = ParseOnOff(c, 0);
                 return true;
               }});
  t.push_back({"mouse-style", "cloudcompare|vtk", 1, 1, "the 3D view's mouse buttons", false,
               [](const ScriptCommand& c) { ParseMouseStyle(c.args[0]); },
               [](ScriptHost& h, const ScriptCommand& c) {
                 h.controller().model().mouse_style = ParseMouseStyle(c.args[0]);
                 return true;
               }});
  t.push_back({"pose", "original|coarse|fine|current", 1, 1, "which pose the selected pair's source is drawn at", false,
               [](const ScriptCommand& c) {
                 OneOf(c, 0, {"original", "coarse", "fine", "current"});
               },
               [](ScriptHost& h, const ScriptCommand& c) {
                 const std::string& v = c.args[0];
                 h.controller().model().pose_view = v == "original" ? PoseView::kOriginal
                                                    : v == "coarse" ? PoseView::kCoarse
                                                    : v == "fine"   ? PoseView::kFine
                                                                    : PoseView::kCurrent;
                 h.controller().MarkSync();
                 return true;
               }});
  t.push_back({"visible", "STATION on|off", 2, 2, "show or hide a station", false,
               [](const ScriptCommand& c) { ParseOnOff(c, 1); },
               [](ScriptHost& h, const ScriptCommand& c) {
                 Controller& ctl = h.controller();
                 ctl.model().stations()[Station(ctl, c.args[0])].visible = ParseOnOff(c, 1);
                 ctl.MarkSync();
                 return true;
               }});
  t.push_back({"orbit", "DEGREES [FRAMES]", 1, 2, "turn the camera about the view's centre over FRAMES frames", false,
               [](const ScriptCommand& c) {
                 if (!IsNumber(c.args[0]) || (c.args.size() > 1 && !IsInt(c.args[1])))
                   throw InputError("orbit expects DEGREES [FRAMES]");
               },
               [](ScriptHost& h, const ScriptCommand& c) {
                 h.Orbit(std::stod(c.args[0]), c.args.size() > 1 ? std::max(1, std::stoi(c.args[1])) : 1);
                 return false;
               }});
  t.push_back({"frames", "N", 1, 1, "let N frames pass (does not wait for the running job)", false,
               [](const ScriptCommand& c) { Ints(c, {0}, "an integer"); },
               [](ScriptHost& h, const ScriptCommand& c) {
                 h.WaitFrames(std::max(1, std::stoi(c.args[0])));
                 return false;
               }});
  t.push_back({"screenshot", "FILE.png", 1, 1, "write the whole window as a PNG", false, none,
               [](ScriptHost& h, const ScriptCommand& c) {
                 h.Screenshot(c.args[0]);
                 return false;
               }});
  t.push_back(
      {"print-links", "", 0, 0,
       "print the links table (target, source, status, method, inliers, RMSE mm, overlap %, weakest axis, loop)", true,
       none, [](ScriptHost& h, const ScriptCommand&) {
         Controller& ctl = h.controller();
         for (const LinkRow& r : LinkRows(ctl.links(), ctl.derivation())) {
           std::string method = r.method.empty() ? "-" : r.method;
           method.erase(std::remove(method.begin(), method.end(), ' '), method.end());
           std::cout << Fmt("link %s %s %s method=%s inliers=%d rmse_mm=%.2f overlap_pct=%.1f weakest=%s:%.2f "
                            "loop_deg=%.4f loop_mm=%.2f\n",
                            r.target.c_str(), r.source.c_str(), r.status.c_str(), method.c_str(), r.inliers, r.rmse_mm,
                            r.overlap_pct, r.weakest_axis.empty() ? "-" : r.weakest_axis.c_str(), r.weakest_strength,
                            r.loop_rotation_deg, r.loop_translation_mm)
                     << std::flush;
         }
         return true;
       }});
  t.push_back({"print-graph", "", 0, 0,
               "print the link graph: a `graph stations= links= loops=` line, a `node ID STATUS x= y=` line per "
               "station (unit square), an `edge TARGET SOURCE STATUS loop=0|1` line per link (dropped ones too)",
               true, none, [](ScriptHost& h, const ScriptCommand&) {
                 Controller& ctl = h.controller();
                 const LinkGraph g = BuildLinkGraph(ctl.session()->project(), LinkRows(ctl.links(), ctl.derivation()),
                                                    ctl.derivation(), ctl.model().dropped_links);
                 std::cout << Fmt("graph stations=%zu links=%zu loops=%zu\n", g.nodes.size(), ctl.links().size(),
                                  g.loops);
                 for (const GraphNode& n : g.nodes) {
                   std::string status = n.status;
                   std::replace(status.begin(), status.end(), ' ', '_');
                   std::cout << Fmt("node %s %s x=%.3f y=%.3f\n", n.id.c_str(), status.c_str(), n.x, n.y);
                 }
                 for (const GraphEdge& e : g.edges) {
                   std::string status = e.status;
                   std::replace(status.begin(), status.end(), ' ', '_');
                   std::cout << Fmt("edge %s %s %s loop=%d\n", e.target.c_str(), e.source.c_str(), status.c_str(),
                                    e.in_loop ? 1 : 0);
                 }
                 std::cout << std::flush;
                 return true;
               }});
  t.push_back({"print-candidates", "", 0, 0,
               "print the candidates of the last find-pairs: `candidate TARGET SOURCE accepted|rejected cues=... "
               "reason=...` a line",
               true, none, [](ScriptHost& h, const ScriptCommand&) {
                 for (const CandidateResult& k : h.controller().candidates()) {
                   std::string cues;
                   for (const auto& cue : k.candidate.cues) cues += (cues.empty() ? "" : ",") + cue;
                   std::replace(cues.begin(), cues.end(), ' ', '_');
                   std::cout << "candidate " << k.candidate.target << " " << k.candidate.source << " "
                             << (k.accepted ? "accepted" : "rejected") << " cues=" << cues
                             << " reason=" << (k.reason.empty() ? "-" : k.reason) << "\n";
                 }
                 std::cout << std::flush;
                 return true;
               }});
  // Expectations (a different value ends the run with exit code 3).
  t.push_back({"expect-status", "STATION STATUS", 2, 3,
               "the station's status: reference, fine, coarse, stale, not registered, not loaded, failed", true, none,
               [](ScriptHost& h, const ScriptCommand& c) {
                 Controller& ctl = h.controller();
                 const auto& v = ctl.model().stations()[Station(ctl, c.args[0])];
                 const std::string want = c.args.size() > 2 ? c.args[1] + " " + c.args[2] : c.args[1];
                 if (v.status != want)
                   h.Expectation(c.line, "station " + v.id + " is '" + v.status + "', expected '" + want + "'" +
                                             (v.reason.empty() ? "" : " (" + v.reason + ")"));
                 return true;
               }});
  t.push_back({"expect-link", "TARGET SOURCE STATUS", 3, 4,
               "the link's status in the links table: ok, failed, stale, "
               "flagged, not run; or dropped (the operator dropped it)",
               true, none, [](ScriptHost& h, const ScriptCommand& c) {
                 Controller& ctl = h.controller();
                 const std::string want = c.args.size() > 3 ? c.args[2] + " " + c.args[3] : c.args[2];
                 if (ctl.model().dropped_links.count({c.args[0], c.args[1]})) {
                   if (want != "dropped")
                     h.Expectation(c.line,
                                   "link " + c.args[0] + "-" + c.args[1] + " is 'dropped', expected '" + want + "'");
                   return true;
                 }
                 for (const LinkRow& r : LinkRows(ctl.links(), ctl.derivation())) {
                   if (r.target != c.args[0] || r.source != c.args[1]) continue;
                   if (r.status != want)
                     h.Expectation(c.line, "link " + r.target + "-" + r.source + " is '" + r.status + "', expected '" +
                                               want + "'" + (r.reason.empty() ? "" : " (" + r.reason + ")"));
                   return true;
                 }
                 h.Expectation(c.line, "no link " + c.args[0] + "-" + c.args[1] + " in the links table");
                 return true;
               }});
  t.push_back({"expect-planes", "STATION N", 2, 2, "the station has N planes", true,
               [](const ScriptCommand& c) { Ints(c, {1}, "integers"); },
               [](ScriptHost& h, const ScriptCommand& c) {
                 Controller& ctl = h.controller();
                 const int i = Station(ctl, c.args[0]);
                 const int want = std::stoi(c.args[1]);
                 const int got = i < int(ctl.planes().size()) ? int(ctl.planes()[i].size()) : 0;
                 if (got != want)
                   h.Expectation(c.line, Fmt("station %s has %d planes, expected %d", c.args[0].c_str(), got, want));
                 return true;
               }});
  t.push_back({"expect-picked-planes", "T S", 2, 2, "the planes picked for pairing by hand (-1: none)", false,
               [](const ScriptCommand& c) {
                 Ints(c, {0, 1}, "integers");
               },
               [](ScriptHost& h, const ScriptCommand& c) {
                 const Model& m = h.controller().model();
                 const int t = std::stoi(c.args[0]), s = std::stoi(c.args[1]);
                 if (m.hand_target_plane != t || m.hand_source_plane != s)
                   h.Expectation(c.line, Fmt("picked planes are T%d/S%d, expected T%d/S%d", m.hand_target_plane,
                                             m.hand_source_plane, t, s));
                 return true;
               }});
  t.push_back({"expect-selected-plane-pair", "N", 1, 1, "the selected candidate plane pair", false,
               [](const ScriptCommand& c) { Ints(c, {0}, "an integer"); },
               [](ScriptHost& h, const ScriptCommand& c) {
                 const int k = std::stoi(c.args[0]);
                 const int got = h.controller().model().selected_plane_pair;
                 if (got != k) h.Expectation(c.line, Fmt("selected plane pair is %d, expected %d", got, k));
                 return true;
               }});
  t.push_back({"quit", "", 0, 0, "end the run (the running job is cancelled)", false, none,
               [](ScriptHost& h, const ScriptCommand&) {
                 h.Quit();
                 return true;
               }});
  return t;
}

}  // namespace

const std::vector<CommandSpec>& Commands() {
  static const std::vector<CommandSpec> table = MakeCommands();
  return table;
}

const CommandSpec* FindCommand(const std::string& name) {
  for (const auto& c : Commands())
    if (c.name == name) return &c;
  return nullptr;
}

std::string ScriptHelp() {
  std::ostringstream os;
  os << "Window scripts (stationreg gui [PROJECT] --script FILE): one command a line, # starts a comment;\n"
        "every command waits for the running job (but frames, cancel and quit). A failed command ends the run\n"
        "with exit code 2, a failed expectation with 3.\n\n";
  std::vector<const CommandSpec*> sorted;
  for (const auto& c : Commands()) sorted.push_back(&c);
  for (const CommandSpec* c : sorted) {
    std::string head = c->name + (c->arguments.empty() ? "" : " " + c->arguments);
    os << "  " << head;
    if (head.size() < 40) os << std::string(40 - head.size(), ' ');
    else os << "\n  " << std::string(40, ' ');
    os << c->help << (c->needs_project ? " [needs a project]" : "") << "\n";
  }
  return os.str();
}

}  // namespace stationreg::ui
