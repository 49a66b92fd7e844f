#include "core/io/settings.h"

#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "core/common/error.h"
#include "core/common/resources.h"

namespace stationreg {
namespace {

using nlohmann::json;

// A whole number within [lo, hi] at obj[key], when present.
void ReadInt(const json& obj, const std::string& section, const char* key, int lo, int hi, const std::string& where,
             int* out) {
  if (!obj.contains(key)) return;
  const json& v = obj[key];
  const std::string name = section + "." + key;
  if (!v.is_number_integer()) throw InputError(where + ": " + name + ": expected a whole number");
  const long long x = v.get<long long>();
  if (x < lo || x > hi)
    throw InputError(where + ": " + name + ": " + std::to_string(x) + " is outside " + std::to_string(lo) + ".." +
                     std::to_string(hi));
  *out = static_cast<int>(x);
}

void ReadDouble(const json& obj, const std::string& section, const char* key, double lo, double hi,
                const std::string& where, double* out) {
  if (!obj.contains(key)) return;
  const json& v = obj[key];
  const std::string name = section + "." + key;
  if (!v.is_number()) throw InputError(where + ": " + name + ": expected a number");
  const double x = v.get<double>();
  if (!std::isfinite(x) || x < lo || x > hi)
    throw InputError(where + ": " + name + ": " + v.dump() + " is outside the range it may take");
  *out = x;
}

const json* Section(const json& root, const char* name, const std::string& where) {
  if (!root.contains(name)) return nullptr;
  if (!root[name].is_object()) throw InputError(where + ": " + name + ": expected an object");
  return &root[name];
}

}  // namespace

WindowSettings ParseWindowSettings(const std::string& json_text, const std::string& where,
                                   std::vector<std::string>* unused) {
  json root;
  try {
    root = json::parse(json_text);
  } catch (const json::parse_error& e) {
    throw InputError(where + ": not valid JSON (" + std::string(e.what()) + ")");
  }
  if (!root.is_object() || root.value("format", std::string()) != "stationreg-settings")
    throw InputError(where + ": not a settings file (expected \"format\": \"stationreg-settings\")");
  WindowSettings s;
  if (const json* w = Section(root, "window", where)) {
    ReadInt(*w, "window", "width", 320, 16384, where, &s.width);
    ReadInt(*w, "window", "height", 240, 16384, where, &s.height);
  }
  if (const json* i = Section(root, "interface", where))
    ReadInt(*i, "interface", "recent_projects_max", 0, 1000, where, &s.recent_projects_max);
  if (const json* v = Section(root, "view", where)) {
    ReadDouble(*v, "view", "point_size_px", 1.0, 8.0, where, &s.point_size_px);
    ReadInt(*v, "view", "point_budget_moving", 50000, 2000000, where, &s.point_budget_moving);
    ReadDouble(*v, "view", "frame_target_ms", 0.0, 1000.0, where, &s.frame_target_ms);
    ReadInt(*v, "view", "point_budget_rest", 50000, 50000000, where, &s.point_budget_rest);
    ReadInt(*v, "view", "octree_min_points", 0, 2000000000, where, &s.octree_min_points);
    ReadInt(*v, "view", "octree_memory_mb", 16, 1 << 20, where, &s.octree_memory_mb);
  }
  if (unused) {
    static const std::set<std::string> known = {"format",
                                                "version",
                                                "window.width",
                                                "window.height",
                                                "interface.recent_projects_max",
                                                "view.point_size_px",
                                                "view.point_budget_moving",
                                                "view.frame_target_ms",
                                                "view.point_budget_rest",
                                                "view.octree_min_points",
                                                "view.octree_memory_mb"};
    for (auto it = root.begin(); it != root.end(); ++it) {
      if (it.value().is_object()) {
        for (auto jt = it.value().begin(); jt != it.value().end(); ++jt)
          if (!known.count(it.key() + "." + jt.key())) unused->push_back(it.key() + "." + jt.key());
      } else if (!known.count(it.key())) {
        unused->push_back(it.key());
      }
    }
  }
  return s;
}

WindowSettings ReadWindowSettings(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path + ": cannot read the settings file");
  std::stringstream ss;
  ss << in.rdbuf();
  return ParseWindowSettings(ss.str(), path);
}

WindowSettings LoadWindowSettings() {
  if (ResourceDir().empty()) return WindowSettings{};
  return ReadWindowSettings(ResourceFile("settings.json"));
}

}  // namespace stationreg
