// Plan, prepare, assemble and the job folder's files (jobs.h).
#include "core/pipeline/jobs.h"

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "core/common/atomic_file.h"
#include "core/common/error.h"
#include "core/common/parallel_for.h"
#include "core/pipeline/options_table.h"
#include "core/pipeline/station_cache.h"

namespace stationreg {
namespace {

using nlohmann::json;
namespace fs = std::filesystem;

std::string Slurp(const std::string& path, const std::string& what) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path + ": cannot open the " + what);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::string SafeName(const std::string& id) {
  std::string safe;
  for (char c : id) safe += (std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_') ? c : '_';
  if (safe.size() > 48) safe.resize(48);
  return safe;
}

uint32_t Hash32(const std::string& s) {
  uint64_t h = 1469598103934665603ull;
  for (unsigned char c : s) {
    h ^= c;
    h *= 1099511628211ull;
  }
  return static_cast<uint32_t>(h ^ (h >> 32));
}

// What decides a station's part of a pair: its cache keys (inputs and preparation options).
std::string StationInputs(const Project& project, int index, const PipelineOptions& options) {
  const std::string base = StationCache::BaseKey(project, index, options.texture);
  return StationCache::PlanesKey(StationCache::FeaturesKey(base, options.coarse.surf), options.planes);
}

}  // namespace

PipelineOptions InnerThreadOptions(const PipelineOptions& options, int tasks) {
  PipelineOptions o = options;
  const int per = std::max(1, ResolveThreads(options.threads) / std::max(1, tasks));
  o.texture.threads = per;
  o.planes.threads = per;
  o.coarse.surf.threads = per;
  o.coarse.match.threads = per;
  o.geometry_coarse.threads = per;
  o.threads = per;
  return o;
}

StationSummary PlanSummary(Session& session, int index, const PipelineOptions& options, JobControl* job) {
  const Project& project = session.project();
  const Station& st = project.stations.at(index);
  StationCache* cache = session.cache();
  // A station already prepared in the session is summarised as it is there (it may not be its files).
  const bool from_files = cache && !session.Data(index).prepared && !st.loaded;
  std::string key;
  if (from_files) {
    key = StationCache::SummaryKey(StationInputs(project, index, options));
    StationSummary s;
    if (cache->LoadSummary(key, st.id, &s)) return s;
  }
  PrepareForProject(session, index, options, job);
  StationSummary s = SummariseStation(st, session.Data(index));
  if (from_files && !session.Data(index).cache_key.empty()) {
    cache->StoreSummary(key, st.id, s);
    session.ReleaseStation(index);
  }
  return s;
}

void PrepareForProject(Session& session, int index, const PipelineOptions& options, JobControl* job) {
  const Project& project = session.project();
  const Station& st = project.stations.at(index);
  // Automatic pairs compare every station's photos and planes, whatever the coarse mode.
  const bool all = project.auto_pairs;
  const bool photos =
      !st.images.empty() && (all || (options.stage != Stage::kFine && (options.coarse_mode == CoarseMode::kAuto ||
                                                                       options.coarse_mode == CoarseMode::kPhotos)));
  const bool planes = all || options.stage != Stage::kCoarse || options.coarse_mode == CoarseMode::kPlanes ||
                      (options.coarse_mode == CoarseMode::kAuto && st.images.empty());
  session.PrepareStationFor(index, options, photos, planes, job);
}

bool PrepareStationJob(Session& session, int index, const PipelineOptions& options, JobControl* job) {
  PrepareForProject(session, index, options, job);
  const Project& project = session.project();
  StationCache* cache = session.cache();
  // The summary is keyed by the station's files: a station edited in the session has none to key it by.
  if (!project.auto_pairs || !cache || session.Data(index).cache_key.empty()) return false;
  const Station& st = project.stations.at(index);
  const std::string key = StationCache::SummaryKey(StationInputs(project, index, options));
  StationSummary existing;
  if (cache->LoadSummary(key, st.id, &existing)) return true;
  return cache->StoreSummary(key, st.id, SummariseStation(st, session.Data(index)));
}

JobPlan PlanProject(Session& session, const PipelineOptions& options, JobControl* job) {
  options.Check();
  const Project& project = session.project();
  if (project.stations.empty()) throw InputError(project.path + ": the project has no stations");
  const std::string ref = project.ReferenceId();
  if (project.FindStation(ref) < 0)
    throw InputError(project.path + ": the reference station '" + ref + "' is not in the project");
  JobPlan plan;
  plan.project = project.path;
  plan.auto_pairs = project.auto_pairs;
  if (!project.auto_pairs) {
    std::vector<int> involved;
    for (const auto& [t, s] : project.EffectivePairs()) {
      for (const std::string& id : {t, s}) {
        const int i = project.FindStation(id);
        if (i < 0)
          throw InputError(project.path + ": pair " + t + "-" + s + " names station '" + id +
                           "', which is not in the project");
        if (std::find(involved.begin(), involved.end(), i) == involved.end()) involved.push_back(i);
      }
      if (t == s) throw InputError(project.path + ": pair " + t + "-" + s + " registers a station to itself");
      PairCandidate c;
      c.target = t;
      c.source = s;
      plan.pairs.push_back(c);
    }
    std::sort(involved.begin(), involved.end());
    for (int i : involved) plan.stations.push_back(project.stations[i].id);
    return plan;
  }
  const int n = static_cast<int>(project.stations.size());
  for (int i = 0; i < n; ++i) plan.stations.push_back(project.stations[i].id);
  std::vector<StationSummary> summaries(n);
  const PipelineOptions inner = InnerThreadOptions(options, n);
  std::mutex progress;
  int done = 0;
  ParallelTasks(n, ResolveThreads(options.threads), [&](int i) {
    summaries[i] = PlanSummary(session, i, inner, nullptr);
    std::lock_guard<std::mutex> lock(progress);
    ++done;
    ReportProgress(job, 0.9 * done / n, "station " + project.stations[i].id + " summarised for the pair search");
  });
  ReportProgress(job, 0.9, "finding candidate pairs");
  plan.pairs = FindCandidatePairs(project, summaries, options.auto_pairs);
  for (const StationSummary& su : summaries) {
    plan.origins.push_back(su.origin);
    plan.ranges_m.push_back(su.prepared ? su.range_m : 0.0);
  }
  ReportProgress(job, 1.0, std::to_string(plan.pairs.size()) + " candidate pairs");
  return plan;
}

ProjectResult AssembleProject(const Project& project, const PipelineOptions& options, const JobPlan& plan,
                              std::vector<PairResult> results) {
  if (results.size() != plan.pairs.size()) throw InputError(project.path + ": one result per planned pair is needed");
  ProjectResult result;
  result.options = options;
  if (!plan.auto_pairs) {
    result.pairs = std::move(results);
    ComposeStations(project, options, &result);
    return result;
  }
  for (size_t k = 0; k < results.size(); ++k) {
    CandidateResult c;
    c.candidate = plan.pairs[k];
    c.accepted = results[k].ok;
    c.reason = results[k].ok ? std::string() : results[k].reason;
    result.candidates.push_back(c);
    if (results[k].ok) result.pairs.push_back(std::move(results[k]));
  }
  ComposeStations(project, options, &result);
  // Accepted links that the loop check left out.
  for (CandidateResult& c : result.candidates) {
    if (!c.accepted) continue;
    for (const PairResult& p : result.pairs)
      if (p.target == c.candidate.target && p.source == c.candidate.source && !p.ok) {
        c.accepted = false;
        c.reason = p.reason;
      }
  }
  // Stations that join nothing: the best candidate each had and why it failed.
  for (auto& [id, s] : result.stations) {
    if (s.status != StationStatus::kUnregistered) continue;
    bool linked = false;
    for (const PairResult& p : result.pairs) linked |= p.ok && (p.target == id || p.source == id);
    const CandidateResult* best = nullptr;
    for (const CandidateResult& c : result.candidates) {
      if (c.candidate.target != id && c.candidate.source != id) continue;
      if (!best || c.candidate.score > best->candidate.score) best = &c;
    }
    std::string why;
    if (linked) {
      why = "its links join it to other stations, but no chain of accepted links reaches the reference " +
            result.reference;
    } else if (!best) {
      why =
          "joins no other station: no candidate pair proposed it (no photos to compare, no starting pose, "
          "no plane layout)";
    } else {
      const std::string other = best->candidate.target == id ? best->candidate.source : best->candidate.target;
      std::string cues;
      for (const std::string& q : best->candidate.cues) cues += (cues.empty() ? "" : ", ") + q;
      int tried = 0;
      for (const CandidateResult& c : result.candidates) tried += c.candidate.target == id || c.candidate.source == id;
      why = "joins no other station: " + std::to_string(tried) + " candidate pair" + (tried == 1 ? "" : "s") +
            " tried; the best, with " + other + " (" + cues + "), failed: " + best->reason;
    }
    s.reason = why;
  }
  return result;
}

std::vector<PairCandidate> ComposedRoundPairs(const Project& project, const PipelineOptions& options,
                                              const JobPlan& plan, const ProjectResult& first) {
  const size_t n = project.stations.size();
  if (!plan.auto_pairs || options.auto_pairs.composed_candidates <= 0 || plan.origins.size() != n ||
      plan.ranges_m.size() != n || plan.stations.size() != n)
    return {};
  for (size_t i = 0; i < n; ++i)
    if (plan.stations[i] != project.stations[i].id) return {};  // a plan of the stations in another order
  // The reference's group as `first` composed it (group 0); every other group of stations the ok links join,
  // in the frame of its earliest station in the project (group: that station's index + 1), so that a group the
  // first round left apart from the reference proposes its own near pairs too.
  std::vector<std::optional<Mat4>> poses(n);
  std::vector<int> groups(n, -1);
  for (size_t i = 0; i < n; ++i) {
    const auto it = first.stations.find(project.stations[i].id);
    if (it != first.stations.end() && it->second.status != StationStatus::kUnregistered) {
      poses[i] = it->second.world_from_station;
      groups[i] = 0;
    }
  }
  ProjectResult links;
  for (const PairResult& p : first.pairs)
    if (p.ok) links.pairs.push_back(p);
  std::vector<bool> linked(n, false);
  for (const PairResult& p : links.pairs)
    for (const std::string& id : {p.target, p.source}) {
      const int i = project.FindStation(id);
      if (i >= 0) linked[i] = true;
    }
  for (size_t i = 0; i < n; ++i) {
    if (groups[i] >= 0 || !linked[i]) continue;
    ProjectResult group = links;
    ComposeStationsFrom(project, options, project.stations[i].id, &group);
    for (size_t j = 0; j < n; ++j) {
      const auto it = group.stations.find(project.stations[j].id);
      if (groups[j] >= 0 || it == group.stations.end() || it->second.status == StationStatus::kUnregistered) continue;
      poses[j] = it->second.world_from_station;
      groups[j] = static_cast<int>(i) + 1;
    }
  }
  std::set<std::pair<std::string, std::string>> tried;
  for (const PairCandidate& c : plan.pairs) tried.insert({c.target, c.source});
  return FindComposedCandidates(project, poses, plan.origins, plan.ranges_m, tried, options.auto_pairs, groups);
}

StationCues PlanCues(Session& session, const PipelineOptions& options, JobControl* job) {
  const Project& project = session.project();
  const int n = static_cast<int>(project.stations.size());
  std::vector<StationSummary> summaries(n);
  const PipelineOptions inner = InnerThreadOptions(options, n);
  ParallelTasks(n, ResolveThreads(options.threads),
                [&](int i) { summaries[i] = PlanSummary(session, i, inner, nullptr); });
  ReportProgress(job, 1.0, "station cues for the pairs between groups");
  return ComputeStationCues(summaries, options.auto_pairs);
}

namespace {

// Each station's group of the stations the ok links of `r` join, named by its earliest station in the project.
std::vector<int> GroupOfStations(const Project& project, const ProjectResult& r) {
  const int n = static_cast<int>(project.stations.size());
  std::vector<int> up(n);
  for (int i = 0; i < n; ++i) up[i] = i;
  auto root = [&](int i) {
    while (up[i] != i) i = up[i] = up[up[i]];
    return i;
  };
  for (const PairResult& p : r.pairs) {
    if (!p.ok) continue;
    const int a = project.FindStation(p.target), b = project.FindStation(p.source);
    if (a < 0 || b < 0) continue;
    const int ra = root(a), rb = root(b);
    if (ra != rb) up[std::max(ra, rb)] = std::min(ra, rb);
  }
  for (int i = 0; i < n; ++i) up[i] = root(i);
  return up;
}

// The number of groups of stations the ok links of `r` join (a station without one counts as a group).
int LinkedGroups(const Project& project, const ProjectResult& r) {
  const std::vector<int> group = GroupOfStations(project, r);
  return static_cast<int>(std::set<int>(group.begin(), group.end()).size());
}

}  // namespace

std::vector<PairCandidate> GroupRoundPairs(const Project& project, const PipelineOptions& options, const JobPlan& plan,
                                           const ProjectResult& current, const StationCues& cues) {
  if (!plan.auto_pairs || options.auto_pairs.group_candidates <= 0) return {};
  const std::vector<int> group = GroupOfStations(project, current);
  if (std::set<int>(group.begin(), group.end()).size() < 2) return {};
  std::set<std::pair<std::string, std::string>> tried;
  for (const PairCandidate& c : plan.pairs) tried.insert({c.target, c.source});
  return FindGroupCandidates(project, cues, group, tried, options.auto_pairs);
}

namespace {

// The links the loop check leaves out when every group of stations the ok links of `r` join is checked (each
// from its earliest station; ComposeStationsFrom), with those `r` flagged already: (target, source) ids.
std::set<std::pair<std::string, std::string>> FlaggedInEveryGroup(const Project& project,
                                                                  const PipelineOptions& options,
                                                                  const ProjectResult& r) {
  std::set<std::pair<std::string, std::string>> out;
  for (const PairResult& p : r.pairs)
    if (p.flagged) out.insert({p.target, p.source});
  const std::vector<int> group = GroupOfStations(project, r);
  std::set<int> checked;
  for (const PairResult& p : r.pairs) {
    if (!p.ok) continue;
    const int g = group[project.FindStation(p.target)];
    if (!checked.insert(g).second) continue;
    ProjectResult copy;
    copy.pairs = r.pairs;
    ComposeStationsFrom(project, options, project.stations[g].id, &copy);
    for (const PairResult& q : copy.pairs)
      if (q.flagged) out.insert({q.target, q.source});
  }
  return out;
}

}  // namespace

ProjectResult AssembleRounds(const Project& project, const PipelineOptions& options, const JobPlan& plan,
                             std::vector<PairResult> results, const RegisterPairs& register_pairs,
                             const CuesOfStations& cues) {
  if (!plan.auto_pairs || !register_pairs) return AssembleProject(project, options, plan, std::move(results));
  JobPlan all = plan;
  ProjectResult current = AssembleProject(project, options, all, results);
  // One round: its candidates (each with `round`) registered and appended; false when it had none.
  auto run = [&](std::vector<PairCandidate> candidates, int round, const char* what) {
    if (candidates.empty()) return false;
    JobPlan next = plan;
    next.pairs = std::move(candidates);
    for (PairCandidate& c : next.pairs) c.round = round;
    std::vector<PairResult> more = register_pairs(next);
    if (more.size() != next.pairs.size())
      throw InputError(project.path + ": one result per pair of the " + what + " round is needed");
    for (size_t k = 0; k < next.pairs.size(); ++k) {
      all.pairs.push_back(next.pairs[k]);
      results.push_back(std::move(more[k]));
    }
    current = AssembleProject(project, options, all, results);
    return true;
  };
  run(ComposedRoundPairs(project, options, all, current), 2, "second");
  if (!cues || options.auto_pairs.group_candidates <= 0 || LinkedGroups(project, current) < 2) return current;
  const int before = LinkedGroups(project, current);
  const std::vector<int> old_group = GroupOfStations(project, current);
  const std::set<std::pair<std::string, std::string>> flagged_before = FlaggedInEveryGroup(project, options, current);
  const size_t first_third = all.pairs.size();
  if (!run(GroupRoundPairs(project, options, all, current, cues()), 3, "third")) return current;
  // A link between two groups is checked by a loop only when another link joins the same groups. When the
  // loop check (every group checked) leaves out a link it did not leave out before the third round, the links
  // between those groups disagree and nothing tells which one is right: none of the third round's links
  // between them is taken (a link between two groups is left out with every other between the same two; one
  // within a group, with every third-round link of the group it now belongs to).
  {
    const std::set<std::pair<std::string, std::string>> flagged = FlaggedInEveryGroup(project, options, current);
    const std::vector<int> merged = GroupOfStations(project, current);
    std::set<std::pair<int, int>> bad_joins;
    std::set<int> bad_groups;
    std::string why;
    for (const auto& [t, s] : flagged) {
      if (flagged_before.count({t, s})) continue;
      const int a = old_group[project.FindStation(t)], b = old_group[project.FindStation(s)];
      if (a != b) bad_joins.insert({std::min(a, b), std::max(a, b)});
      else bad_groups.insert(merged[project.FindStation(t)]);
      why += (why.empty() ? "" : ", ") + t + "-" + s;
    }
    bool dropped = false;
    for (size_t k = first_third; k < all.pairs.size(); ++k) {
      if (!results[k].ok) continue;
      const int t = project.FindStation(all.pairs[k].target), s = project.FindStation(all.pairs[k].source);
      const int a = old_group[t], b = old_group[s];
      if (!bad_joins.count({std::min(a, b), std::max(a, b)}) && !bad_groups.count(merged[t])) continue;
      results[k].ok = false;
      results[k].reason = "the links between groups disagree: the loop check leaves out " + why +
                          " once they join; nothing tells which is right, so none of the links between " +
                          project.stations[a].id + "'s group and " + project.stations[b].id + "'s is taken";
      dropped = true;
    }
    if (dropped) current = AssembleProject(project, options, all, results);
  }
  if (LinkedGroups(project, current) < before) run(ComposedRoundPairs(project, options, all, current), 4, "fourth");
  return current;
}

namespace {
void MakeJobFolder(const std::string& dir) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec || !fs::is_directory(dir)) throw InputError(dir + ": cannot create the job folder (" + ec.message() + ")");
}
}  // namespace

void WriteStationList(const std::string& dir, const std::vector<std::string>& stations) {
  MakeJobFolder(dir);
  WriteFileAtomically((fs::path(dir) / "stations.txt").string(), [&](std::ostream& out) {
    for (const std::string& s : stations) out << s << "\n";
  });
}

void WritePlan(const std::string& dir, const JobPlan& plan) {
  MakeJobFolder(dir);
  json j;
  j["format"] = "stationreg-plan";
  j["version"] = 1;
  j["project"] = plan.project;
  j["pairs_auto"] = plan.auto_pairs;
  j["stations"] = plan.stations;
  json pairs = json::array();
  for (const PairCandidate& c : plan.pairs) {
    json pj = {{"target", c.target}, {"source", c.source}};
    if (plan.auto_pairs) {
      pj["score"] = c.score;
      pj["cues"] = c.cues;
    }
    pairs.push_back(pj);
  }
  j["pairs"] = pairs;
  if (plan.auto_pairs && !plan.origins.empty()) {
    json origins = json::array();
    for (const Eigen::Vector3d& o : plan.origins) origins.push_back({o.x(), o.y(), o.z()});
    j["station_origins"] = origins;
    j["station_ranges_m"] = plan.ranges_m;
  }
  const std::string text = j.dump(1) + "\n";
  WriteFileAtomically((fs::path(dir) / "plan.json").string(), [&](std::ostream& out) { out << text; });
  WriteStationList(dir, plan.stations);
  WriteFileAtomically((fs::path(dir) / "pairs.txt").string(), [&](std::ostream& out) {
    for (const PairCandidate& c : plan.pairs) out << c.target << "\t" << c.source << "\n";
  });
}

JobPlan ReadPlan(const std::string& dir) {
  const std::string path = (fs::path(dir) / "plan.json").string();
  json j;
  try {
    j = json::parse(Slurp(path, "plan (run stationreg plan PROJECT --out " + dir + " first)"));
    if (j.value("format", "") != "stationreg-plan") throw InputError(path + ": not a stationreg plan (format)");
    if (j.value("version", 0) != 1) throw InputError(path + ": only version 1 of the plan is known");
    JobPlan plan;
    plan.project = j.at("project").get<std::string>();
    plan.auto_pairs = j.at("pairs_auto").get<bool>();
    plan.stations = j.at("stations").get<std::vector<std::string>>();
    for (const json& pj : j.at("pairs")) {
      PairCandidate c;
      c.target = pj.at("target").get<std::string>();
      c.source = pj.at("source").get<std::string>();
      if (pj.contains("score")) c.score = pj["score"].get<double>();
      if (pj.contains("cues")) c.cues = pj["cues"].get<std::vector<std::string>>();
      plan.pairs.push_back(c);
    }
    if (j.contains("station_origins") && j.contains("station_ranges_m")) {
      for (const json& o : j.at("station_origins"))
        plan.origins.emplace_back(o.at(0).get<double>(), o.at(1).get<double>(), o.at(2).get<double>());
      plan.ranges_m = j.at("station_ranges_m").get<std::vector<double>>();
      if (plan.origins.size() != plan.stations.size() || plan.ranges_m.size() != plan.stations.size())
        throw InputError(path + ": station_origins and station_ranges_m need one entry per station");
    }
    return plan;
  } catch (const json::exception& e) {
    throw InputError(path + ": malformed plan (" + std::string(e.what()) + ")");
  }
}

std::string PairFilePath(const std::string& dir, const std::string& target, const std::string& source) {
  char h[16];
  std::snprintf(h, sizeof h, "%08x", Hash32(target + '\n' + source));
  return (fs::path(dir) / "pairs" / (SafeName(target) + "~" + SafeName(source) + "-" + h + ".json")).string();
}

namespace {

// Every option that decides a pair, as "name=value" lines (options_table.h).
std::string PairOptionsText(const PipelineOptions& options) {
  std::string text;
  for (const OptionInfo& o : PipelineOptionTable()) {
    if (o.name == "threads" || o.name.rfind("pose_graph.", 0) == 0 || o.name.rfind("auto_pairs.", 0) == 0) continue;
    text += o.name + "=" + GetOption(options, o.name) + "\n";
  }
  return text;
}

std::string MatrixText(const std::optional<Mat4>& m) {
  if (!m) return "none";
  std::string text;
  char buf[32];
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) {
      std::snprintf(buf, sizeof buf, "%a ", (*m)(r, c));
      text += buf;
    }
  return text;
}

// A station's part of a pair's inputs: its cache keys, its ground truth (the evaluation) and, for stage fine,
// its starting pose.
std::string PairStationText(const Project& project, int index, const PipelineOptions& options) {
  const Station& st = project.stations[index];
  std::string text = StationInputs(project, index, options);
  text += "ground truth " + MatrixText(st.ground_truth_world_from_station) + "\n";
  if (options.stage == Stage::kFine) text += "start " + MatrixText(st.world_from_station) + "\n";
  return text;
}

// A pair's start as part of its inputs.
std::string StartText(const Mat4& target_from_source) {
  return "composed start " + MatrixText(target_from_source) + "\n";
}

std::string Digest(const std::string& target_inputs, const std::string& source_inputs, const PipelineOptions& options) {
  const std::string text = "stationreg pair inputs 2\n" + target_inputs + source_inputs + PairOptionsText(options);
  uint64_t h = 1469598103934665603ull;
  for (unsigned char c : text) {
    h ^= c;
    h *= 1099511628211ull;
  }
  char buf[20];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(h));
  return buf;
}

int StationIndex(const Project& project, const std::string& id) {
  const int i = project.FindStation(id);
  if (i < 0) throw InputError(project.path + ": no station '" + id + "'");
  return i;
}

}  // namespace

std::string PairInputsDigest(const Project& project, const std::string& target, const std::string& source,
                             const PipelineOptions& options) {
  std::string t = PairStationText(project, StationIndex(project, target), options);
  if (const std::optional<Mat4> start = project.PairStart(target, source)) t += StartText(*start);
  return Digest(t, PairStationText(project, StationIndex(project, source), options), options);
}

std::vector<std::string> PlanInputsDigests(const Project& project, const JobPlan& plan,
                                           const PipelineOptions& options) {
  std::map<int, std::string> inputs;  // per station, computed once
  auto station = [&](const std::string& id) -> const std::string& {
    const int i = StationIndex(project, id);
    auto it = inputs.find(i);
    if (it == inputs.end()) it = inputs.emplace(i, PairStationText(project, i, options)).first;
    return it->second;
  };
  std::vector<std::string> out;
  for (const PairCandidate& c : plan.pairs) {
    // The second round's composed start, or a listed pair's own (the plan file keeps neither: they follow from
    // the pair files and the project).
    const std::optional<Mat4> start = c.start ? c.start : project.PairStart(c.target, c.source);
    if (start) out.push_back(Digest(station(c.target) + StartText(*start), station(c.source), options));
    else out.push_back(Digest(station(c.target), station(c.source), options));
  }
  return out;
}

void WritePairFile(const std::string& path, const PairResult& result, const std::string& inputs_digest) {
  std::error_code ec;
  fs::create_directories(fs::path(path).parent_path(), ec);
  ProjectResult one;
  one.pairs.push_back(result);
  json j = json::parse(ResultToJson(one));
  if (!inputs_digest.empty()) j["inputs"] = inputs_digest;
  const std::string text = j.dump(2) + "\n";
  WriteFileAtomically(path, [&](std::ostream& out) { out << text; });
}

PairResult ReadPairFile(const std::string& path, const std::string& target, const std::string& source,
                        std::string* inputs_digest) {
  const ProjectResult r = ReadResultJson(path);
  if (r.pairs.size() != 1)
    throw InputError(path + ": expected the result of one pair, found " + std::to_string(r.pairs.size()));
  if (r.pairs[0].target != target || r.pairs[0].source != source)
    throw InputError(path + ": holds pair " + r.pairs[0].target + "-" + r.pairs[0].source + ", expected " + target +
                     "-" + source);
  if (inputs_digest) {
    inputs_digest->clear();
    try {
      const json j = json::parse(Slurp(path, "pair result"));
      if (j.contains("inputs") && j["inputs"].is_string()) *inputs_digest = j["inputs"].get<std::string>();
    } catch (const json::exception& e) {
      throw InputError(path + ": malformed pair result (" + std::string(e.what()) + ")");
    }
  }
  return r.pairs[0];
}

ProjectResult AdjustFromFolder(const Project& project, const std::string& dir, const PipelineOptions& options,
                               const std::string& fallback_dir, Session* session) {
  options.Check();
  const JobPlan plan = ReadPlan(dir);
  // The plan must be this project's.
  std::vector<std::string> ids;
  for (const Station& s : project.stations) ids.push_back(s.id);
  for (const std::string& id : plan.stations)
    if (std::find(ids.begin(), ids.end(), id) == ids.end())
      throw InputError(dir + "/plan.json: plans station '" + id + "', which is not in " + project.path +
                       " (a plan of another project?)");
  if (plan.auto_pairs != project.auto_pairs)
    throw InputError(dir + "/plan.json: planned with " + std::string(plan.auto_pairs ? "automatic" : "listed") +
                     " pairs, but " + project.path + " has " + (project.auto_pairs ? "automatic" : "listed") +
                     " pairs: plan again");
  std::vector<PairResult> results;
  const std::vector<std::string> digests = PlanInputsDigests(project, plan, options);
  for (size_t k = 0; k < plan.pairs.size(); ++k) {
    const PairCandidate& c = plan.pairs[k];
    std::vector<std::string> where{PairFilePath(dir, c.target, c.source)};
    if (!fallback_dir.empty()) where.push_back(PairFilePath(fallback_dir, c.target, c.source));
    const std::string& expected = digests[k];
    PairResult r;
    r.target = c.target;
    r.source = c.source;
    r.reason = "no result: " + where[0] + (where.size() > 1 ? " (or " + where[1] + ")" : std::string()) +
               " is missing (stationreg register-pair " + project.path + " " + c.target + " " + c.source + " --out " +
               dir + " did not run or failed)";
    for (const std::string& path : where) {
      std::error_code ec;
      if (!fs::exists(path, ec)) continue;
      std::string digest;
      PairResult read = ReadPairFile(path, c.target, c.source, &digest);
      if (digest != expected) {
        r.reason = "no result: " + path + " was registered from other station files or options than " + project.path +
                   " has now (register the pair again)";
        continue;
      }
      r = std::move(read);
      break;
    }
    results.push_back(std::move(r));
  }
  if (!session) return AssembleProject(project, options, plan, std::move(results));
  return AssembleRounds(
      project, options, plan, std::move(results),
      [&](const JobPlan& round) { return session->RegisterPlanPairs(round, options); },
      [&]() { return PlanCues(*session, options); });
}

}  // namespace stationreg
