#include "ui/model.h"

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "core/common/atomic_file.h"
#include "core/common/error.h"

namespace stationreg::ui {

ColourMode ParseColourMode(const std::string& s) {
  if (s == "photo") return ColourMode::kPhoto;
  if (s == "station") return ColourMode::kStation;
  if (s == "intensity") return ColourMode::kIntensity;
  if (s == "plane") return ColourMode::kPlane;
  throw InputError("colour mode must be photo, station, intensity or plane, got '" + s + "'");
}

const char* ColourModeName(ColourMode m) {
  switch (m) {
    case ColourMode::kPhoto: return "photo";
    case ColourMode::kStation: return "station";
    case ColourMode::kIntensity: return "intensity";
    case ColourMode::kPlane: return "plane";
  }
  return "photo";
}

CameraPreset ParseCameraPreset(const std::string& s) {
  if (s == "fit") return CameraPreset::kFit;
  if (s == "top") return CameraPreset::kTop;
  if (s == "front") return CameraPreset::kFront;
  if (s == "side") return CameraPreset::kSide;
  throw InputError("camera must be fit, top, front or side, got '" + s + "'");
}

ClickMode ParseClickMode(const std::string& s) {
  if (s == "navigate") return ClickMode::kNavigate;
  if (s == "select-plane") return ClickMode::kSelectPlane;
  if (s == "seed-plane") return ClickMode::kSeedPlane;
  if (s == "pick-points") return ClickMode::kPickPoints;
  if (s == "move-source") return ClickMode::kMoveSource;
  throw InputError("click mode must be navigate, select-plane, seed-plane, pick-points or move-source, got '" + s +
                   "'");
}

const char* ClickModeName(ClickMode m) {
  switch (m) {
    case ClickMode::kNavigate: return "navigate";
    case ClickMode::kSelectPlane: return "select-plane";
    case ClickMode::kSeedPlane: return "seed-plane";
    case ClickMode::kPickPoints: return "pick-points";
    case ClickMode::kMoveSource: return "move-source";
  }
  return "navigate";
}

MouseStyle ParseMouseStyle(const std::string& s) {
  if (s == "cloudcompare") return MouseStyle::kCloudCompare;
  if (s == "vtk") return MouseStyle::kVtk;
  throw InputError("mouse style must be cloudcompare or vtk, got '" + s + "'");
}

std::vector<std::pair<int, int>> ImagePairs(const CoarseResult& coarse) {
  std::vector<std::pair<int, int>> pairs;
  for (const auto& m : coarse.image_matches) {
    std::pair<int, int> p{m.target_image, m.source_image};
    if (std::find(pairs.begin(), pairs.end(), p) == pairs.end()) pairs.push_back(p);
  }
  return pairs;
}

std::vector<int> FilterMatches(const CoarseResult& coarse, const MatchFilter& filter) {
  std::vector<int> out;
  std::pair<int, int> want{-1, -1};
  if (filter.image_pair >= 0) {
    const auto pairs = ImagePairs(coarse);
    if (filter.image_pair >= int(pairs.size())) return out;
    want = pairs[filter.image_pair];
  }
  for (int i = 0; i < int(coarse.image_matches.size()); ++i) {
    const auto& m = coarse.image_matches[i];
    if (filter.inliers_only && !m.inlier) continue;
    if (filter.image_pair >= 0 && (m.target_image != want.first || m.source_image != want.second)) continue;
    out.push_back(i);
  }
  return out;
}

std::array<unsigned char, 3> StationColour(int i) {
  static const unsigned char k[][3] = {{230, 97, 1},   {31, 120, 180}, {51, 160, 44}, {227, 26, 28},
                                       {106, 61, 154}, {177, 89, 40},  {0, 170, 170}, {200, 180, 0}};
  const auto& c = k[((i % 8) + 8) % 8];
  return {c[0], c[1], c[2]};
}

std::array<unsigned char, 3> PaletteColour(int i) {
  static const unsigned char k[][3] = {{228, 26, 28}, {55, 126, 184}, {77, 175, 74},   {152, 78, 163},
                                       {255, 127, 0}, {255, 255, 51}, {166, 86, 40},   {247, 129, 191},
                                       {0, 200, 200}, {140, 200, 60}, {120, 120, 255}, {200, 60, 120}};
  const auto& c = k[((i % 12) + 12) % 12];
  return {c[0], c[1], c[2]};
}

void Model::SetProject(const Project& project) {
  stations_.clear();
  for (const auto& s : project.stations) {
    StationView v;
    v.id = s.id;
    v.had_pose = s.world_from_station.has_value();
    if (s.world_from_station) v.original_world_from_station = *s.world_from_station;
    v.loaded = s.loaded;
    v.points = s.cloud.size();
    v.status = s.loaded ? "not registered" : "not loaded";
    if (s.id == project.ReferenceId()) v.status = s.loaded ? "reference" : "not loaded";
    stations_.push_back(std::move(v));
  }
  history_.clear();
  position_ = 0;
  choices_.clear();
  highlighted_match = -1;
  match_filter.image_pair = -1;
  selected_plane_pair = -1;
  target_.clear();
  source_.clear();
  const auto pairs = project.EffectivePairs();
  if (!pairs.empty()) {
    target_ = pairs.front().first;
    source_ = pairs.front().second;
  } else if (stations_.size() >= 2) {
    target_ = stations_[0].id;
    source_ = stations_[1].id;
  }
}

int Model::Find(const std::string& id) const {
  for (int i = 0; i < int(stations_.size()); ++i)
    if (stations_[i].id == id) return i;
  return -1;
}

void Model::SelectPair(const std::string& target, const std::string& source) {
  if (Find(target) < 0) throw InputError("no station '" + target + "' in the project");
  if (Find(source) < 0) throw InputError("no station '" + source + "' in the project");
  if (target == source) throw InputError("target and source are both '" + target + "': choose two stations");
  if (target != target_ || source != source_) {
    highlighted_match = -1;
    match_filter.image_pair = -1;
    selected_plane_pair = -1;
    hand_target_plane = hand_source_plane = -1;
  }
  target_ = target;
  source_ = source;
}

const RegistrationStep& Model::PushStep(RegistrationStep step) {
  history_.resize(position_);
  history_.push_back(std::move(step));
  position_ = history_.size();
  highlighted_match = -1;
  match_filter.image_pair = -1;
  selected_plane_pair = -1;
  return history_.back();
}

const RegistrationStep* Model::Undo() {
  if (!CanUndo()) return nullptr;
  const int batch = history_[position_ - 1].batch;
  --position_;
  while (batch != 0 && position_ > 0 && history_[position_ - 1].batch == batch) --position_;
  return &history_[position_];
}

const RegistrationStep* Model::Redo() {
  if (!CanRedo()) return nullptr;
  const size_t first = position_;
  const int batch = history_[position_].batch;
  ++position_;
  while (batch != 0 && position_ < history_.size() && history_[position_].batch == batch) ++position_;
  return &history_[first];
}

const RegistrationStep* Model::LatestAccepted(const std::string& target, const std::string& source) const {
  for (size_t i = position_; i-- > 0;)
    if (history_[i].target == target && history_[i].source == source && history_[i].result.ok) return &history_[i];
  return nullptr;
}

const PlaneChoices& Model::choices() const {
  static const PlaneChoices kNone;
  auto it = choices_.find({target_, source_});
  return it == choices_.end() ? kNone : it->second;
}

const RegistrationStep* Model::LatestStep(const std::string& target, const std::string& source) const {
  for (size_t i = position_; i-- > 0;)
    if (history_[i].target == target && history_[i].source == source) return &history_[i];
  return nullptr;
}

const PairResult* Model::LatestCoarse() const {
  for (size_t i = position_; i-- > 0;) {
    const auto& h = history_[i];
    if (h.target == target_ && h.source == source_ &&
        (h.result.coarse || h.result.plane_coarse || h.result.geometry_coarse))
      return &h.result;
  }
  return nullptr;
}

const PairResult* Model::LatestFine() const {
  for (size_t i = position_; i-- > 0;) {
    const auto& h = history_[i];
    if (h.target == target_ && h.source == source_ && h.result.fine) return &h.result;
  }
  return nullptr;
}

void Model::RejectPlanePair(int t, int s) {
  auto& f = choices().forced;
  f.erase(std::remove(f.begin(), f.end(), std::make_pair(t, s)), f.end());
  if (!IsRejected(t, s)) choices().rejected.emplace_back(t, s);
}

void Model::RestorePlanePair(int t, int s) {
  auto& v = choices().rejected;
  v.erase(std::remove(v.begin(), v.end(), std::make_pair(t, s)), v.end());
}

void Model::ForcePlanePair(int t, int s) {
  PlaneChoices& c = choices();
  c.rejected.erase(std::remove(c.rejected.begin(), c.rejected.end(), std::make_pair(t, s)), c.rejected.end());
  if (std::find(c.forced.begin(), c.forced.end(), std::make_pair(t, s)) == c.forced.end()) c.forced.emplace_back(t, s);
}

int Model::PickPlane(bool is_target, int plane_id) {
  (is_target ? hand_target_plane : hand_source_plane) = plane_id;
  selected_plane_pair = -1;
  const PairResult* r = LatestFine();
  if (!r || !r->fine) return -1;
  const auto& pairs = r->fine->plane_pairs;
  // Prefer the pair that also holds the other side's pick, then a used pair, then any.
  const int other = is_target ? hand_source_plane : hand_target_plane;
  int best = -1, best_rank = -1;
  for (int k = 0; k < int(pairs.size()); ++k) {
    const PlanePair& p = pairs[k];
    if ((is_target ? p.target_plane : p.source_plane) != plane_id) continue;
    const int rank = ((is_target ? p.source_plane : p.target_plane) == other ? 2 : 0) + (p.used ? 1 : 0);
    if (rank > best_rank) {
      best = k;
      best_rank = rank;
    }
  }
  selected_plane_pair = best;
  return best;
}

void Model::PairPickedPlanes() {
  if (hand_target_plane < 0 && hand_source_plane < 0)
    throw InputError("no planes picked: pick a plane of " + target_ + " and one of " + source_);
  if (hand_target_plane < 0) throw InputError("no plane of the target " + target_ + " picked");
  if (hand_source_plane < 0) throw InputError("no plane of the source " + source_ + " picked");
  ForcePlanePair(hand_target_plane, hand_source_plane);
}

bool Model::IsRejected(int t, int s) const {
  const PlaneChoices& c = choices();
  return std::find(c.rejected.begin(), c.rejected.end(), std::make_pair(t, s)) != c.rejected.end();
}

void Model::Log(LogEntry::Level level, const std::string& text) {
  log_.push_back({level, text});
  if (on_log) on_log(log_.back());
  while (log_.size() > 2000) log_.pop_front();
}

RecentProjects::RecentProjects(std::string file, size_t limit) : file_(std::move(file)), limit_(limit) {}

std::string RecentProjects::DefaultFile() {
  std::string base;
  if (const char* x = std::getenv("XDG_CONFIG_HOME"); x && *x) {
    base = x;
  } else if (const char* h = std::getenv("HOME"); h && *h) {
    base = std::string(h) + "/.config";
  } else {
    base = ".";
  }
  return base + "/stationreg/recent.json";
}

void RecentProjects::Load() {
  paths_.clear();
  std::ifstream f(file_);
  if (!f) return;
  try {
    nlohmann::json j = nlohmann::json::parse(f);
    for (const auto& p : j.at("recent")) {
      if (p.is_string() && paths_.size() < limit_) paths_.push_back(p.get<std::string>());
    }
  } catch (const std::exception&) {
    paths_.clear();  // an unreadable list is not worth an error: it is rebuilt as projects are opened
  }
}

void RecentProjects::Save() const {
  std::error_code ec;
  std::filesystem::create_directories(std::filesystem::path(file_).parent_path(), ec);
  nlohmann::json j;
  j["recent"] = paths_;
  WriteFileAtomically(file_, [&](std::ostream& os) { os << j.dump(2) << "\n"; });
}

void RecentProjects::Add(const std::string& path) {
  std::string p = path;
  std::error_code ec;
  auto abs = std::filesystem::absolute(path, ec);
  if (!ec) p = abs.lexically_normal().string();
  Remove(p);
  paths_.insert(paths_.begin(), p);
  if (paths_.size() > limit_) paths_.resize(limit_);
}

void RecentProjects::Remove(const std::string& path) {
  paths_.erase(std::remove(paths_.begin(), paths_.end(), path), paths_.end());
}

}  // namespace stationreg::ui

namespace stationreg::ui {

Project ProjectForSaving(const Project& project, const std::string& new_path) {
  namespace fs = std::filesystem;
  Project out;
  out.name = project.name;
  out.cameras = project.cameras;
  out.scanners = project.scanners;
  out.reference = project.reference;
  out.pairs = project.pairs;
  std::error_code ec;
  fs::path abs = fs::absolute(new_path, ec);
  out.path = (ec ? fs::path(new_path) : abs).lexically_normal().string();
  const std::string new_dir = fs::path(out.path).parent_path().string();
  const bool moved = project.BaseDir().empty() ||
                     fs::path(project.BaseDir()).lexically_normal() != fs::path(new_dir).lexically_normal();
  auto rebase = [&](const std::string& p) {
    if (p.empty() || !moved || fs::path(p).is_absolute()) return p;
    return fs::path(project.Resolve(p)).lexically_normal().string();
  };
  for (const auto& s : project.stations) {
    Station t;
    t.id = s.id;
    t.source = s.source;
    t.source.path = rebase(s.source.path);
    for (const auto& im : s.images) {
      StationImage i;
      i.path = rebase(im.path);
      i.camera = im.camera;
      i.station_from_camera = im.station_from_camera;
      t.images.push_back(std::move(i));
    }
    t.world_from_station = s.world_from_station;
    t.ground_truth_world_from_station = s.ground_truth_world_from_station;
    out.stations.push_back(std::move(t));
  }
  return out;
}

}  // namespace stationreg::ui
