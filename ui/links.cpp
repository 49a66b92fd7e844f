#include "ui/links.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <set>

#include "core/common/error.h"

namespace stationreg::ui {
namespace {

// A result the pose graph may use: ok, or ok until an earlier loop check flagged it (the check is run
// again on every derivation, so it flags it again when it still disagrees).
bool Usable(const PairResult& r) { return r.ok || r.flagged; }

PairResult Restored(const PairResult& r) {
  PairResult p = r;
  if (p.flagged) {
    p.ok = true;
    p.flagged = false;
    p.reason.clear();
  }
  return p;
}

bool HasFine(const PairResult& r) { return r.FineOk(); }

// The pose graph's input: only ids and the reference's pose (no clouds are copied), the reference named.
Project Skeleton(const Project& project, const std::string& ref_id, const std::vector<std::optional<Mat4>>& original) {
  Project p;
  p.path = project.path;
  p.name = project.name;
  p.auto_pairs = project.auto_pairs;
  p.reference = ref_id;
  const int ref = project.FindStation(ref_id);
  for (size_t i = 0; i < project.stations.size(); ++i) {
    Station s;
    s.id = project.stations[i].id;
    if (int(i) == ref && i < original.size()) s.world_from_station = original[i];
    p.stations.push_back(std::move(s));
  }
  return p;
}

std::string Join(const std::vector<std::string>& v, const char* sep) {
  std::string out;
  for (size_t i = 0; i < v.size(); ++i) out += (i ? sep : "") + v[i];
  return out;
}

}  // namespace

std::vector<Link> Links(const Model& model, const Project& project) {
  std::vector<Link> links;
  auto find = [&](const std::string& t, const std::string& s) -> Link* {
    for (auto& l : links)
      if (l.target == t && l.source == s) return &l;
    return nullptr;
  };
  // Automatic pairs ("pairs": "auto"): the pairs are what Register all finds, none before.
  const auto listed =
      project.auto_pairs ? std::vector<std::pair<std::string, std::string>>{} : project.EffectivePairs();
  auto dropped = [&](const std::string& t, const std::string& s) { return model.dropped_links.count({t, s}) > 0; };
  for (const auto& [t, s] : listed) {
    if (find(t, s) || dropped(t, s) || project.FindStation(t) < 0 || project.FindStation(s) < 0 || t == s) continue;
    Link l;
    l.target = t;
    l.source = s;
    l.in_project = true;
    links.push_back(l);
  }
  for (size_t i = 0; i < model.history_position(); ++i) {
    const RegistrationStep& h = model.history()[i];
    if (find(h.target, h.source) || dropped(h.target, h.source) || project.FindStation(h.target) < 0 ||
        project.FindStation(h.source) < 0)
      continue;
    Link l;
    l.target = h.target;
    l.source = h.source;
    links.push_back(l);
  }
  for (auto& l : links) {
    if (const RegistrationStep* st = model.LatestStep(l.target, l.source)) l.latest = &st->result;
    for (size_t i = model.history_position(); i-- > 0;) {
      const RegistrationStep& h = model.history()[i];
      if (h.target == l.target && h.source == l.source && Usable(h.result)) {
        l.accepted = &h.result;
        break;
      }
    }
  }
  return links;
}

Derivation DerivePoses(const Project& project, const std::vector<Link>& links, const PipelineOptions& options,
                       const std::vector<std::optional<Mat4>>& original) {
  const int n = int(project.stations.size());
  Derivation d;
  d.stations.assign(n, DerivedStation{"not registered", "", std::nullopt});
  // The fresh links: their latest run is ok.
  bool coarse_only = false;
  for (const auto& l : links) {
    if (!l.latest || !Usable(*l.latest)) continue;
    d.result.pairs.push_back(Restored(*l.latest));
    coarse_only |= !HasFine(*l.latest);
  }
  // The reference as `stationreg register` takes it for these links (named, else with automatic pairs the
  // best-linked station of the largest linked group, else the first station); the stale links below keep it.
  const std::string ref_id = ReferenceOf(project, d.result.pairs);
  const int ref = project.FindStation(ref_id);
  if (ref < 0) {
    for (auto& s : d.stations) s.reason = "the reference station '" + ref_id + "' is not in the project";
    return d;
  }
  auto orig = [&](int i) { return i < int(original.size()) && original[i] ? *original[i] : Mat4::Identity(); };
  const Project skeleton = Skeleton(project, ref_id, original);
  d.result.reference = ref_id;
  PipelineOptions o = options;
  o.stage = coarse_only ? Stage::kCoarse : Stage::kAll;
  try {
    ComposeStations(skeleton, o, &d.result);
  } catch (const std::exception& e) {
    for (auto& s : d.stations) s.reason = e.what();
    d.stations[ref] = {"reference", "", orig(ref)};
    return d;
  }

  // Fine: joined to the reference by links that all have a fine step.
  std::vector<char> fine(n, 0);
  fine[ref] = 1;
  for (bool grew = true; grew;) {
    grew = false;
    for (const auto& p : d.result.pairs) {
      if (!p.ok || !HasFine(p)) continue;
      const int t = project.FindStation(p.target), s = project.FindStation(p.source);
      if (t < 0 || s < 0 || fine[t] == fine[s]) continue;
      fine[t] = fine[s] = 1;
      grew = true;
    }
  }
  for (int i = 0; i < n; ++i) {
    const StationResult& sr = d.result.stations.at(project.stations[i].id);
    DerivedStation& ds = d.stations[i];
    if (sr.status == StationStatus::kReference) {
      ds = {"reference", "", sr.world_from_station};
    } else if (sr.status == StationStatus::kRegistered) {
      ds = {fine[i] ? "fine" : "coarse", "", sr.world_from_station};
    } else {
      ds.reason = sr.reason;
    }
  }

  // Stale: joined only through links whose last run failed, at their earlier ok result.
  std::vector<std::string> stale_links;
  ProjectResult with_stale;
  for (const auto& p : d.result.pairs)
    if (p.ok) with_stale.pairs.push_back(p);
  for (const auto& l : links) {
    if (!l.stale()) continue;
    with_stale.pairs.push_back(Restored(*l.accepted));
    stale_links.push_back(l.target + "-" + l.source + " (last run failed: " + l.latest->reason + ")");
  }
  if (!stale_links.empty()) {
    try {
      ComposeStations(skeleton, o, &with_stale);
      for (int i = 0; i < n; ++i) {
        const StationResult& sr = with_stale.stations.at(project.stations[i].id);
        if (d.stations[i].status != "not registered" || sr.status != StationStatus::kRegistered) continue;
        d.stations[i] = {"stale", "its pose rests on " + Join(stale_links, ", ") + ": re-run that link or undo",
                         sr.world_from_station};
      }
    } catch (const std::exception&) {
      // The stale links do not compose (e.g. a loop they break): those stations stay unregistered.
    }
  }

  // Stations registered to each other but not joined to the reference: drawn relative to the
  // first of them, and stale.
  std::vector<const PairResult*> island_links;
  for (const auto& l : links) {
    const PairResult* r = l.latest && Usable(*l.latest) ? l.latest : l.accepted;
    if (r) island_links.push_back(r);
  }
  std::vector<char> done(n, 0);
  for (int i = 0; i < n; ++i) done[i] = d.stations[i].status != "not registered";
  for (int root = 0; root < n; ++root) {
    if (done[root]) continue;
    // A root is a station no link of the island registers to another (a target only), else the first.
    std::vector<int> island{root};
    std::vector<char> in(n, 0);
    in[root] = 1;
    for (size_t k = 0; k < island.size(); ++k)
      for (const PairResult* p : island_links) {
        const int t = project.FindStation(p->target), s = project.FindStation(p->source);
        if (t < 0 || s < 0 || done[t] || done[s]) continue;
        if (t == island[k] && !in[s]) in[s] = 1, island.push_back(s);
        if (s == island[k] && !in[t]) in[t] = 1, island.push_back(t);
      }
    if (island.size() < 2) continue;
    int base = *std::min_element(island.begin(), island.end());
    for (int c : island) {
      bool is_source = false;
      for (const PairResult* p : island_links) is_source |= project.FindStation(p->source) == c;
      if (!is_source) {
        base = c;
        break;
      }
    }
    std::vector<std::optional<Mat4>> pose(n);
    pose[base] = orig(base);
    for (bool grew = true; grew;) {
      grew = false;
      for (const PairResult* p : island_links) {
        const int t = project.FindStation(p->target), s = project.FindStation(p->source);
        if (t < 0 || s < 0 || !in[t] || !in[s]) continue;
        const Mat4 T = Restored(*p).target_from_source;
        if (pose[t] && !pose[s]) pose[s] = *pose[t] * T, grew = true;
        if (pose[s] && !pose[t]) pose[t] = *pose[s] * InverseRigid(T), grew = true;
      }
    }
    const std::string& base_id = project.stations[base].id;
    for (int c : island) {
      done[c] = 1;
      if (c == base) continue;
      d.stations[c] = {"stale",
                       "registered to " + base_id + "'s group, which is not joined to the reference " + ref_id +
                           " yet: register " + base_id + " (or Register all)",
                       pose[c]};
    }
  }
  return d;
}

std::vector<LinkRow> LinkRows(const std::vector<Link>& links, const Derivation& derivation) {
  std::map<std::pair<std::string, std::string>, const PairResult*> composed;
  for (const auto& p : derivation.result.pairs) composed[{p.target, p.source}] = &p;
  std::vector<LinkRow> rows;
  for (const auto& l : links) {
    LinkRow row;
    row.target = l.target;
    row.source = l.source;
    const PairResult* r = l.latest;
    auto it = composed.find({l.target, l.source});
    if (r && Usable(*r) && it != composed.end()) r = it->second;
    if (!r) {
      row.status = "not run";
    } else if (r->flagged) {
      row.status = "flagged";
      row.reason = r->reason;
    } else if (r->ok) {
      row.status = "ok";
    } else {
      row.status = l.stale() ? "stale" : "failed";
      row.reason = r->reason;
    }
    if (r) {
      row.method = r->coarse_method == CoarseMethod::kNone ? "" : ToString(r->coarse_method);
      if (r->fine_decision)
        row.method += (row.method.empty() ? "" : " + ") + std::string(ToString(r->fine_decision->method));
      if (r->coarse_method == CoarseMethod::kPhotos && r->coarse) row.inliers = r->coarse->inliers;
      else if (r->coarse_method == CoarseMethod::kGeometry && r->geometry_coarse)
        row.inliers = r->geometry_coarse->inliers;
      // Coarse from planes (or the given poses) has no inlier count: left empty.
      if (r->FineOk() && r->fine_decision->method != FineMethod::kPlanes && r->icp) row.rmse_mm = r->icp->rmse_m * 1000;
      else if (r->FineOk() && r->fine) row.rmse_mm = r->fine->rmse_m * 1000;
      else if (r->coarse && r->coarse->success) row.rmse_mm = r->coarse->rmse_m * 1000;
      if (r->overlap >= 0) row.overlap_pct = r->overlap * 100;
      if (r->fine) {
        const auto& a = r->fine->axis_strength;
        const int k = int(std::min_element(a.begin(), a.end()) - a.begin());
        row.weakest_axis = std::string(1, char('x' + k));
        row.weakest_strength = a[k];
      }
    }
    for (const LoopResult& lp : derivation.result.loops) {
      const auto& st = lp.stations;
      bool through = false;
      for (size_t k = 0; k < st.size(); ++k) {
        const std::string& a = st[k];
        const std::string& b = st[(k + 1) % st.size()];
        through |= (a == l.target && b == l.source) || (a == l.source && b == l.target);
      }
      if (!through) continue;
      row.loop_rotation_deg = std::max(row.loop_rotation_deg, lp.rotation_error_before_deg);
      row.loop_translation_mm = std::max(row.loop_translation_mm, lp.translation_error_before_m * 1000);
    }
    rows.push_back(row);
  }
  return rows;
}

LinkGraph BuildLinkGraph(const Project& project, const std::vector<LinkRow>& rows, const Derivation& derivation,
                         const std::set<std::pair<std::string, std::string>>& dropped) {
  LinkGraph g;
  const size_t n = project.stations.size();
  size_t with_pose = 0;
  for (size_t i = 0; i < n; ++i) {
    GraphNode node;
    node.id = project.stations[i].id;
    node.status = i < derivation.stations.size() ? derivation.stations[i].status : "not registered";
    if (i < derivation.stations.size() && derivation.stations[i].world_from_station &&
        node.status != "not registered") {
      const Mat4& w = *derivation.stations[i].world_from_station;
      node.x = w(0, 3);
      node.y = w(1, 3);
      node.placed_by_pose = true;
      ++with_pose;
    }
    g.nodes.push_back(node);
  }
  const double kPi = 3.14159265358979323846;
  if (with_pose < 2) {
    for (size_t i = 0; i < n; ++i) {
      const double a = kPi / 2 - 2 * kPi * double(i) / double(std::max<size_t>(n, 1));
      g.nodes[i].x = std::cos(a);
      g.nodes[i].y = std::sin(a);
      g.nodes[i].placed_by_pose = false;
    }
  } else {
    double x0 = 1e300, x1 = -1e300, y0 = 1e300, y1 = -1e300;
    for (const auto& node : g.nodes) {
      if (!node.placed_by_pose) continue;
      x0 = std::min(x0, node.x), x1 = std::max(x1, node.x), y0 = std::min(y0, node.y), y1 = std::max(y1, node.y);
    }
    const double extent = std::max({x1 - x0, y1 - y0, 1e-6});
    const size_t unplaced = n - with_pose;
    size_t k = 0;
    for (auto& node : g.nodes) {
      if (node.placed_by_pose) continue;
      node.x = unplaced < 2 ? (x0 + x1) / 2 : x0 + (x1 - x0) * double(k) / double(unplaced - 1);
      node.y = y0 - 0.3 * extent;
      ++k;
    }
  }
  // Into [0.05, 0.95] on both axes, the aspect kept.
  double x0 = 1e300, x1 = -1e300, y0 = 1e300, y1 = -1e300;
  for (const auto& node : g.nodes)
    x0 = std::min(x0, node.x), x1 = std::max(x1, node.x), y0 = std::min(y0, node.y), y1 = std::max(y1, node.y);
  const double extent = std::max({x1 - x0, y1 - y0, 1e-9});
  for (auto& node : g.nodes) {
    node.x = 0.5 + 0.9 * (node.x - (x0 + x1) / 2) / extent;
    node.y = 0.5 + 0.9 * (node.y - (y0 + y1) / 2) / extent;
  }
  for (const LinkRow& r : rows) {
    GraphEdge e;
    e.target = r.target;
    e.source = r.source;
    e.status = r.status;
    e.in_loop = r.loop_rotation_deg >= 0;
    e.loop_rotation_deg = r.loop_rotation_deg;
    e.loop_translation_mm = r.loop_translation_mm;
    g.edges.push_back(e);
  }
  for (const auto& [t, s] : dropped) {
    if (project.FindStation(t) < 0 || project.FindStation(s) < 0) continue;
    GraphEdge e;
    e.target = t;
    e.source = s;
    e.status = "dropped";
    g.edges.push_back(e);
  }
  g.loops = derivation.result.loops.size();
  return g;
}

std::vector<std::string> LeftOut(const Project& project, const Derivation& derivation, bool include_stale) {
  std::vector<std::string> out;
  for (size_t i = 0; i < project.stations.size() && i < derivation.stations.size(); ++i) {
    const DerivedStation& s = derivation.stations[i];
    if (s.status == "reference" || s.status == "fine" || s.status == "coarse") continue;
    if (s.status == "stale" && include_stale) continue;
    out.push_back(project.stations[i].id + " (" + s.status + (s.reason.empty() ? "" : ": " + s.reason) + ")");
  }
  return out;
}

ProjectResult ResultInEffect(const Project& project, const std::vector<Link>& links, const Derivation& derivation,
                             bool include_stale) {
  ProjectResult r;
  r.reference = derivation.result.reference.empty() ? project.ReferenceId() : derivation.result.reference;
  for (size_t i = 0; i < project.stations.size() && i < derivation.stations.size(); ++i) {
    const DerivedStation& s = derivation.stations[i];
    StationResult sr;
    if (s.status == "reference") {
      sr.status = StationStatus::kReference;
      sr.world_from_station = s.world_from_station.value_or(Mat4::Identity());
    } else if ((s.status == "fine" || s.status == "coarse" || (s.status == "stale" && include_stale)) &&
               s.world_from_station) {
      sr.status = StationStatus::kRegistered;
      sr.world_from_station = s.world_from_station;
      if (s.status == "stale") sr.reason = "stale: " + s.reason;
    } else {
      sr.status = StationStatus::kUnregistered;
      sr.reason =
          s.status == "stale" ? "stale: " + s.reason : (s.reason.empty() ? "not registered in this session" : s.reason);
    }
    r.stations[project.stations[i].id] = sr;
  }
  std::map<std::pair<std::string, std::string>, const PairResult*> composed;
  for (const auto& p : derivation.result.pairs) composed[{p.target, p.source}] = &p;
  for (const auto& l : links) {
    if (!l.latest) continue;
    auto it = composed.find({l.target, l.source});
    r.pairs.push_back(Usable(*l.latest) && it != composed.end() ? *it->second : *l.latest);
  }
  r.loops = derivation.result.loops;
  return r;
}

}  // namespace stationreg::ui
