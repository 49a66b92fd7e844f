#include "core/station/station.h"

#include <filesystem>

#include "core/common/error.h"

namespace stationreg {

std::string Project::BaseDir() const {
  if (path.empty()) return std::filesystem::current_path().string();
  return std::filesystem::absolute(path).parent_path().string();
}

std::string Project::Resolve(const std::string& p) const {
  std::filesystem::path fp(p);
  if (fp.is_absolute()) return fp.string();
  return (std::filesystem::path(BaseDir()) / fp).lexically_normal().string();
}

int Project::FindStation(const std::string& id) const {
  for (size_t i = 0; i < stations.size(); ++i)
    if (stations[i].id == id) return static_cast<int>(i);
  return -1;
}

const stationreg::Camera& Project::Camera(const std::string& id) const {
  auto it = cameras.find(id);
  if (it == cameras.end()) {
    throw InputError((path.empty() ? std::string("project") : path) + ": unknown camera '" + id + "'");
  }
  return it->second;
}

std::vector<std::pair<std::string, std::string>> Project::EffectivePairs() const {
  if (!pairs.empty()) return pairs;
  std::vector<std::pair<std::string, std::string>> chain;
  for (size_t i = 1; i < stations.size(); ++i) chain.emplace_back(stations[i - 1].id, stations[i].id);
  return chain;
}

std::optional<Mat4> Project::PairStart(const std::string& target, const std::string& source) const {
  if (auto_pairs) return std::nullopt;
  const auto it = pair_starts.find({target, source});
  if (it == pair_starts.end()) return std::nullopt;
  return it->second;
}

std::string Project::ReferenceId() const {
  if (!reference.empty()) return reference;
  return stations.empty() ? std::string() : stations.front().id;
}

}  // namespace stationreg
