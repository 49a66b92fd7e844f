#include "ui/controller.h"

#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdarg>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <sstream>

#include "core/common/atomic_file.h"
#include "core/common/error.h"
#include "core/common/paths.h"
#include "core/io/octree.h"
#include "core/io/project_io.h"
#include "core/io/scan_files.h"
#include "core/io/scan_files_import.h"
#include "core/pipeline/export.h"
#include "core/pipeline/export_e57.h"
#include "core/pipeline/options_table.h"
#include "core/pipeline/report.h"
#include "core/pipeline/station_cache.h"
#include "ui/view_state.h"

namespace fs = std::filesystem;

namespace stationreg::ui {
namespace {

using Clock = std::chrono::steady_clock;

bool EndsWithI(const std::string& s, const std::string& suffix) {
  if (suffix.size() > s.size()) return false;
  for (size_t i = 0; i < suffix.size(); ++i)
    if (std::tolower((unsigned char)s[s.size() - suffix.size() + i]) != std::tolower((unsigned char)suffix[i]))
      return false;
  return true;
}

bool IsCloudFile(const std::string& p) { return EndsWithI(p, ".ply") || EndsWithI(p, ".pcd") || EndsWithI(p, ".xyz"); }

std::string Join(const std::vector<std::string>& v, const std::string& sep) {
  std::string out;
  for (size_t i = 0; i < v.size(); ++i) out += (i ? sep : "") + v[i];
  return out;
}

// The calling thread's nice value raised by kJobNiceness (at most to 19). Linux keeps a nice value per thread.
void LowerThisThreadsPriority() {
  const auto tid = static_cast<id_t>(::syscall(SYS_gettid));
  errno = 0;
  const int now = ::getpriority(PRIO_PROCESS, tid);
  if (errno == 0) ::setpriority(PRIO_PROCESS, tid, std::min(19, now + kJobNiceness));
}

}  // namespace

std::string WorkFileFor(const std::string& project_path) {
  std::string base = project_path;
  if (EndsWithI(base, ".json")) base.resize(base.size() - 5);
  return base + ".result.json";
}

Controller::Controller(SceneSink* sink, bool scripted) : sink_(sink), scripted_(scripted) {}

Controller::~Controller() { CancelAndJoin(); }

// ---------------------------------------------------------------------------------------------
// Problems and questions

void Controller::ReportError(const std::string& what, const std::string& todo) {
  model_.Error(what + (todo.empty() ? "" : " (" + todo + ")"));
  problem_ = what + (todo.empty() ? "" : "\n\nWhat to do: " + todo);
  if (on_error) on_error(what);
}

void Controller::Ask(Question q) {
  if (!scripted_) {
    question_ = std::move(q);
    return;
  }
  // A script answers with what it set beforehand, else with the first answer.
  int k = 0;
  if (!next_answer.empty()) {
    bool found = false;
    for (int i = 0; i < int(q.answers.size()) && !found; ++i) {
      std::string first = q.answers[i].substr(0, q.answers[i].find(' '));
      std::transform(first.begin(), first.end(), first.begin(), [](unsigned char c) { return std::tolower(c); });
      if (first == next_answer || std::to_string(i + 1) == next_answer) k = i, found = true;
    }
    if (!found) {
      ReportError("no answer '" + next_answer + "' to: " + q.text, "answer with one of: " + Join(q.answers, ", "));
      next_answer.clear();
      return;
    }
    next_answer.clear();
  }
  model_.Log(LogEntry::Level::kWarning, "question: " + q.text + " -> " + q.answers[k]);
  q.on_answer(k);
}

void Controller::Answer(int k) {
  if (!question_) return;
  Question q = std::move(*question_);
  question_.reset();
  if (k >= 0 && k < int(q.answers.size())) q.on_answer(k);
}

// ---------------------------------------------------------------------------------------------
// Jobs

void Controller::StartJob(JobKind kind, const std::string& name, std::function<std::function<void()>(JobControl&)> work,
                          JobControl::Callback callback) {
  if (job_.running()) {
    ReportError("'" + job_.name + "' is still running", "wait for it or press Cancel");
    return;
  }
  job_.kind = kind;
  job_.name = name;
  job_.control = callback ? std::make_unique<JobControl>(std::move(callback)) : std::make_unique<JobControl>();
  job_.finished = false;
  job_.apply = nullptr;
  job_.error.clear();
  job_.cancelled = false;
  job_.finally = nullptr;
  job_.start = Clock::now();
  model_.Info(name + " started");
  JobControl* control = job_.control.get();
  job_.thread = std::thread([this, control, work = std::move(work)]() {
    LowerThisThreadsPriority();
    try {
      job_.apply = work(*control);
    } catch (const Cancelled&) {
      job_.cancelled = true;
    } catch (const InputError& e) {
      job_.error = e.what();
    } catch (const std::exception& e) {
      job_.error = std::string("internal error: ") + e.what();
    }
    job_.finished = true;
    if (sink_) sink_->WakeUp();
  });
}

void Controller::OfferOctree(const Session* session, int station, std::shared_ptr<OctreeFile> octree) {
  {
    std::lock_guard<std::mutex> lock(octree_mutex_);
    octree_ready_.emplace_back(session, station, std::move(octree));
  }
  if (sink_) sink_->WakeUp();
}

void Controller::Poll() {
  {
    std::vector<std::tuple<const Session*, int, std::shared_ptr<OctreeFile>>> ready;
    {
      std::lock_guard<std::mutex> lock(octree_mutex_);
      ready.swap(octree_ready_);
    }
    bool first = false;
    for (auto& [session, i, octree] : ready) {
      if (session != session_.get() || !sink_ || i >= int(model_.stations().size())) continue;
      first = first || !octree_shown_any_;
      octree_shown_any_ = true;
      sink_->ShowStationOctree(i, octree);
    }
    if (first && sink_) sink_->FitCamera();
  }
  if (!job_.running()) StartDistances();
  if (!job_.running() || !job_.finished) return;
  job_.thread.join();
  const double s = std::chrono::duration<double>(Clock::now() - job_.start).count();
  const std::string name = job_.name;
  std::function<void()> apply = std::move(job_.apply);
  job_.apply = nullptr;
  job_.kind = JobKind::kNone;
  if (job_.cancelled) {
    model_.Log(LogEntry::Level::kWarning, name + " cancelled after " + Fmt("%.1f s", s));
  } else if (!job_.error.empty()) {
    ReportError(name + " failed: " + job_.error, "check the file named in the message, then try again");
  } else {
    model_.Info(name + Fmt(" finished in %.1f s", s));
    if (apply) apply();
  }
  if (job_.finally) {
    std::function<void()> f = std::move(job_.finally);
    job_.finally = nullptr;
    f();
  }
  MarkSync();
}

double Controller::job_fraction() const { return job_.running() && job_.control ? job_.control->Fraction() : 0.0; }

std::string Controller::job_stage() const {
  if (!job_.running() || !job_.control) return "";
  std::string stage = job_.control->Stage();
  if (job_.kind == JobKind::kLoad && job_stations_ > 0)
    stage = Fmt("station %d/%d: ", job_station_.load() + 1, job_stations_) + stage;
  return stage;
}

double Controller::job_seconds() const {
  return job_.running() ? std::chrono::duration<double>(Clock::now() - job_.start).count() : 0.0;
}

std::map<std::string, std::string> Controller::pair_progress() const {
  std::lock_guard<std::mutex> lock(pair_progress_mutex_);
  return pair_progress_;
}

void Controller::Cancel() {
  if (job_.running()) job_.control->Cancel();
}

void Controller::CancelAndJoin() {
  if (!job_.running()) return;
  job_.control->Cancel();
  job_.thread.join();
  job_.kind = JobKind::kNone;
}

// ---------------------------------------------------------------------------------------------
// Project

void Controller::OpenProject(const std::string& path, const std::vector<std::string>& clouds) {
  if (job_.running()) {
    ReportError("cannot open a project while '" + job_.name + "' runs", "wait for it or press Cancel");
    return;
  }
  if (!EndsWithI(path, ".json") && IsScanFile(path)) {
    std::vector<std::string> files = {path};
    files.insert(files.end(), clouds.begin(), clouds.end());
    ImportScans(files);
    return;
  }
  Project project;
  PipelineOptions options;  // the project's options over the defaults, as `stationreg register` takes them
  try {
    project = LoadProject(path);
    options.threads = options_.threads;
    SetOptions(&options, project.options, path + ": options");
  } catch (const std::exception& e) {
    ReportError(e.what(), "open a valid .stationreg.json project file");
    recent_.Remove(path);
    return;
  }
  options_ = options;
  for (const auto& problem : ValidateProject(project)) model_.Log(LogEntry::Level::kWarning, problem);
  recent_.Add(project.path.empty() ? path : project.path);
  try {
    recent_.Save();
  } catch (const std::exception& e) {
    model_.Log(LogEntry::Level::kWarning, std::string("recent projects not saved: ") + e.what());
  }
  std::string said = "opened " + path;
  Carry carry;
  if (ReadWorkFile(project.path.empty() ? path : project.path, &carry))
    said += "; registration read back from " + WorkFileFor(project.path.empty() ? path : project.path);
  if (!clouds.empty()) {
    std::string added;
    AppendCloudStations(&project, clouds, &added);
    said += "; " + added;
  }
  ReplaceSession(std::move(project), said, std::move(carry));
}

Controller::Carry Controller::CarryNow() const {
  Carry c;
  for (size_t i = 0; i < model_.history_position(); ++i) c.steps.push_back(model_.history()[i]);
  c.choices = model_.all_choices();
  c.grown = grown_;
  c.target = model_.target();
  c.source = model_.source();
  c.dropped = model_.dropped_links;
  c.candidates = candidates_;
  return c;
}

void Controller::ReplaceSession(Project project, const std::string& why, Carry carry) {
  if (sink_) sink_->ClearStations();
  octree_shown_any_ = false;
  planes_.assign(project.stations.size(), {});
  grown_.clear();
  model_.SetProject(project);
  // What is carried over names only stations still in the project.
  auto has = [&](const std::string& id) { return project.FindStation(id) >= 0; };
  for (const auto& st : carry.steps)
    if (has(st.target) && has(st.source)) model_.PushStep(st);
  for (const auto& [key, c] : carry.choices)
    if (has(key.first) && has(key.second)) model_.SetChoices(key.first, key.second, c);
  carry.grown.erase(
      std::remove_if(carry.grown.begin(), carry.grown.end(), [&](const auto& g) { return !has(g.first); }),
      carry.grown.end());
  if (has(carry.target) && has(carry.source) && carry.target != carry.source)
    model_.SelectPair(carry.target, carry.source);
  model_.dropped_links.clear();
  for (const auto& d : carry.dropped)
    if (has(d.first) && has(d.second)) model_.dropped_links.insert(d);
  candidates_.clear();
  for (const auto& c : carry.candidates)
    if (has(c.candidate.target) && has(c.candidate.source)) candidates_.push_back(c);
  session_ = std::make_unique<Session>(std::move(project));
  hand_ = HandPoints();
  hand_result_.reset();
  change_key_ = "-";  // recomputed for the new session
  change_points_.clear();
  model_.Info(why + Fmt(": %zu station(s)", session_->project().stations.size()));
  if (sink_) sink_->ProjectChanged(session_->project().name);
  Rederive();
  StartPrepare(std::move(carry));
}

void Controller::StartPrepare(Carry carry) {
  if (!session_) return;
  Session* session = session_.get();
  const int n = int(session->project().stations.size());
  job_stations_ = n;
  job_station_ = 0;
  const PipelineOptions options = options_;
  auto grown = std::make_shared<std::vector<std::pair<std::string, size_t>>>(carry.grown);
  StartJob(
      JobKind::kLoad, "loading stations", [this, session, n, options, grown](JobControl& job) -> std::function<void()> {
        auto failures = std::make_shared<std::map<int, std::string>>();
        auto regrown = std::make_shared<std::vector<std::pair<std::string, size_t>>>();
        const size_t octree_min = octree_min_points_;
        for (int i = 0; i < n; ++i) {
          job_station_ = i;
          job.Check();
          try {
            // The view's octree, when cached for the station's inputs as they are: drawn at once.
            std::string octree_inputs, octree_path;
            bool offered = false;
            if (octree_min > 0) {
              try {
                octree_inputs = StationCache::BaseKey(session->project(), i, options.texture);
                octree_path = StationCache(DefaultCacheDir(session->project()))
                                  .EntryPath(StationCache::Part::kBase, session->project().stations[i].id) +
                              ".view.octree";
                std::string why;
                if (auto t = OctreeFile::Open(octree_path, CloudOctreeKey(octree_inputs, OctreeOptions()), &why)) {
                  OfferOctree(session, i, t);
                  offered = true;
                }
              } catch (const InputError&) {
                octree_inputs.clear();  // the station's files: PrepareStation says what is wrong
              }
            }
            session->PrepareStation(i, options, &job);
            const Cloud& cloud = session->project().stations[i].cloud;
            if (!octree_inputs.empty() && cloud.size() >= octree_min) {
              try {
                OctreeBuildStats bs;
                auto t = OpenOrBuildOctree(cloud, octree_inputs, octree_path, OctreeOptions(), &job, &bs);
                if (!offered || !bs.reused) OfferOctree(session, i, t);
                if (!bs.reused) {
                  std::lock_guard<std::mutex> lock(notes_mutex_);
                  load_notes_.push_back(Fmt("station %s: the view's octree of %zu points built in %.1f s (%s)",
                                            session->project().stations[i].id.c_str(), bs.points, bs.build_seconds,
                                            octree_path.c_str()));
                }
              } catch (const Cancelled&) {
                throw;
              } catch (const InputError& e) {
                std::lock_guard<std::mutex> lock(notes_mutex_);
                load_notes_.push_back("station " + session->project().stations[i].id +
                                      ": drawn from memory (no octree: " + e.what() + ")");
              }
            }
            // Planes the operator grew, grown again from the same points (the same planes).
            for (const auto& [id, point] : *grown) {
              if (id != session->project().stations[i].id) continue;
              try {
                bool added = false;
                session->SeedPlane(i, point, options, &added, &job);
                if (added) regrown->push_back({id, point});
              } catch (const InputError& e) {
                // A saved seed that no longer fits the cloud (the file changed): that plane only.
                std::lock_guard<std::mutex> lock(notes_mutex_);
                load_notes_.push_back("station " + id + ": the saved plane grown from point " + std::to_string(point) +
                                      " is not grown again: " + e.what());
              }
            }
          } catch (const Cancelled&) {
            throw;
          } catch (const std::exception& e) {
            (*failures)[i] = e.what();
          }
        }
        return [this, session, n, failures, regrown]() {
          if (session != session_.get()) return;
          grown_ = *regrown;
          {
            std::lock_guard<std::mutex> lock(notes_mutex_);
            for (const auto& n : load_notes_) model_.Log(LogEntry::Level::kWarning, n);
            load_notes_.clear();
          }
          for (int i = 0; i < n; ++i) {
            StationView& v = model_.stations()[i];
            const Station& st = session->project().stations[i];
            if (failures->count(i)) {
              v.status = "failed";
              v.reason = failures->at(i);
              model_.Error("station " + st.id + ": " + v.reason);
              continue;
            }
            planes_[i] = session->Data(i).planes;
            v.loaded = true;
            v.points = st.cloud.size();
            v.status = "not registered";
            if (sink_) sink_->ShowStation(i, st.cloud, planes_[i]);
            model_.Info(Fmt("station %s: %zu points, %zu photo(s), %zu plane(s)", st.id.c_str(), st.cloud.size(),
                            st.images.size(), planes_[i].size()));
          }
          Rederive();
          MarkSync();
          if (sink_) sink_->FitCamera();
          if (!failures->empty() && !scripted_)
            problem_ = failures->begin()->second +
                       "\n\nWhat to do: fix or replace the station's files (see the log), then reopen the project.";
        };
      });
}

void Controller::SaveProject(const std::string& path) {
  if (!session_) {
    ReportError("no project to save", "open a project or drop cloud files on the window first");
    return;
  }
  try {
    Project p = ProjectForSaving(session_->project(), path);
    p.options = ChangedOptions(options_);
    p.options.erase("threads");  // the machine's, not the project's
    ::stationreg::SaveProject(p, p.path);
    session_->project().path = p.path;
    WriteWorkFile(p.path);
    recent_.Add(p.path);
    recent_.Save();
    model_.Info("project saved to " + p.path + ", its registration to " + WorkFileFor(p.path));
  } catch (const std::exception& e) {
    ReportError(e.what(), "choose a folder you can write to; the earlier file is unchanged");
  }
}

void Controller::WriteWorkFile(const std::string& project_path) {
  using nlohmann::json;
  const Project& project = session_->project();
  ProjectResult in_effect = ResultInEffect(project, links_, derivation_, false);
  in_effect.candidates = candidates_;  // the last Find pairs' candidates and verdicts
  json j = json::parse(ResultToJson(in_effect));
  json w;
  w["format"] = "stationreg-window";
  w["version"] = 1;
  // The earlier ok run of each link whose last run failed (stale poses rest on it).
  ProjectResult accepted;
  for (const auto& l : links_)
    if (l.stale()) accepted.pairs.push_back(*l.accepted);
  w["accepted"] = json::parse(ResultToJson(accepted));
  json choices = json::array();
  for (const auto& [key, c] : model_.all_choices()) {
    if (c.rejected.empty() && c.forced.empty()) continue;
    choices.push_back({{"target", key.first}, {"source", key.second}, {"rejected", c.rejected}, {"forced", c.forced}});
  }
  w["plane_choices"] = choices;
  json grown = json::array();
  for (const auto& [id, point] : grown_) grown.push_back({{"station", id}, {"point", point}});
  w["grown_planes"] = grown;
  if (!model_.target().empty()) w["selected_pair"] = {model_.target(), model_.source()};
  j["window"] = w;
  const std::string text = j.dump(2) + "\n";
  WriteFileAtomically(WorkFileFor(project_path), [&](std::ostream& os) { os << text; });
}

bool Controller::ReadWorkFile(const std::string& project_path, Carry* carry) {
  const std::string file = WorkFileFor(project_path);
  std::error_code ec;
  if (!fs::exists(file, ec)) return false;
  try {
    const ProjectResult saved = ReadResultJson(file);
    std::ifstream in(file);
    const nlohmann::json j = nlohmann::json::parse(in);
    ProjectResult accepted;
    std::vector<std::pair<std::string, size_t>> grown;
    std::map<std::pair<std::string, std::string>, PlaneChoices> choices;
    std::string target, source;
    if (j.contains("window")) {
      const auto& w = j.at("window");
      if (w.contains("accepted")) accepted = ParseResultJson(w.at("accepted").dump(), file + " (window.accepted)");
      for (const auto& c : w.value("plane_choices", nlohmann::json::array())) {
        PlaneChoices pc;
        pc.rejected = c.at("rejected").get<std::vector<std::pair<int, int>>>();
        pc.forced = c.at("forced").get<std::vector<std::pair<int, int>>>();
        choices[{c.at("target").get<std::string>(), c.at("source").get<std::string>()}] = pc;
      }
      for (const auto& g : w.value("grown_planes", nlohmann::json::array()))
        grown.push_back({g.at("station").get<std::string>(), g.at("point").get<size_t>()});
      if (w.contains("selected_pair")) {
        target = w.at("selected_pair").at(0).get<std::string>();
        source = w.at("selected_pair").at(1).get<std::string>();
      }
    }
    Carry c;
    const int batch = model_.NewBatch();
    for (const auto& p : accepted.pairs) c.steps.push_back({p.target, p.source, Stage::kAll, p, batch});
    for (const auto& p : saved.pairs) c.steps.push_back({p.target, p.source, Stage::kAll, p, batch});
    c.choices = std::move(choices);
    c.grown = std::move(grown);
    c.candidates = saved.candidates;
    c.target = target;
    c.source = source;
    *carry = std::move(c);
    return true;
  } catch (const std::exception& e) {
    model_.Log(LogEntry::Level::kWarning,
               "the saved registration " + file + " is not read (" + e.what() + "): the project opens unregistered");
    return false;
  }
}

void Controller::AddStations(const std::vector<std::string>& paths) {
  if (paths.empty()) return;
  if (job_.running()) {
    ReportError("cannot add a station while '" + job_.name + "' runs", "wait for it or press Cancel");
    return;
  }
  Project p;
  Carry carry;
  if (session_) {
    p = ProjectForSaving(session_->project(), session_->project().path.empty()
                                                  ? (fs::current_path() / "untitled.stationreg.json").string()
                                                  : session_->project().path);
    p.path = session_->project().path;
    carry = CarryNow();
  } else {
    p.name = "Untitled";
  }
  std::string said;
  AppendCloudStations(&p, paths, &said);
  ReplaceSession(std::move(p), said, std::move(carry));
}

void Controller::AppendCloudStations(Project* p, const std::vector<std::string>& clouds, std::string* said) {
  for (const auto& path : clouds) {
    std::string id;
    for (int k = int(p->stations.size()) + 1;; ++k) {
      id = "S" + std::to_string(k);
      if (p->FindStation(id) < 0) break;
    }
    Station s;
    s.id = id;
    s.source.kind = CloudSource::Kind::kFile;
    s.source.path = fs::absolute(path).lexically_normal().string();
    p->stations.push_back(std::move(s));
    *said += (said->empty() ? "added station " : ", station ") + id + " from " + path;
  }
}

void Controller::RemoveStation(int index) {
  if (!session_ || index < 0 || index >= int(session_->project().stations.size())) return;
  if (job_.running()) {
    ReportError("cannot remove a station while '" + job_.name + "' runs", "wait for it or press Cancel");
    return;
  }
  const std::string path = session_->project().path;
  Project p = ProjectForSaving(session_->project(), path.empty() ? "untitled.stationreg.json" : path);
  p.path = path;
  const std::string id = p.stations[index].id;
  p.stations.erase(p.stations.begin() + index);
  p.pairs.erase(
      std::remove_if(p.pairs.begin(), p.pairs.end(), [&](const auto& pr) { return pr.first == id || pr.second == id; }),
      p.pairs.end());
  for (auto it = p.pair_starts.begin(); it != p.pair_starts.end();)
    it = it->first.first == id || it->first.second == id ? p.pair_starts.erase(it) : std::next(it);
  if (p.reference == id) p.reference.clear();
  ReplaceSession(std::move(p), "removed station " + id, CarryNow());
}

void Controller::ImportScans(const std::vector<std::string>& files) {
  if (files.empty()) return;
  if (job_.running()) {
    ReportError("cannot import while '" + job_.name + "' runs", "wait for it or press Cancel");
    return;
  }
  Project base;
  if (session_) {
    base = ProjectForSaving(session_->project(), session_->project().path.empty()
                                                     ? (fs::current_path() / "untitled.stationreg.json").string()
                                                     : session_->project().path);
    base.path = session_->project().path;
  }
  // The imported stations' paths are relative to the project they join: the open one's file, else a
  // new one beside the first file (the E57 photos are written beside it).
  const fs::path first = fs::absolute(files[0]).lexically_normal();
  const std::string target =
      !base.path.empty() ? base.path : (first.parent_path() / (first.stem().string() + ".stationreg.json")).string();
  StartJob(JobKind::kLoad, "importing " + first.filename().string(),
           [this, files, target, base](JobControl& job) -> std::function<void()> {
             ImportReport report;
             Project imported = ImportScanFiles(files, target, &report, &job);
             const size_t n_files = files.size();
             return [this, base, imported, report, n_files]() mutable {
               Project p = base;
               if (p.stations.empty() && p.path.empty()) {
                 p = imported;
               } else {
                 for (auto& [id, cam] : imported.cameras) {
                   std::string key = id;
                   for (int k = 2; p.cameras.count(key); ++k) key = id + "_" + std::to_string(k);
                   for (Station& s : imported.stations)
                     for (StationImage& im : s.images)
                       if (!im.scan_grid && im.camera == id) im.camera = key;
                   cam.id = key;
                   p.cameras[key] = cam;
                 }
                 for (Station& s : imported.stations) {
                   const std::string base_id = s.id;
                   for (int k = 2; p.FindStation(s.id) >= 0; ++k) s.id = base_id + "_" + std::to_string(k);
                   p.stations.push_back(std::move(s));
                 }
               }
               for (const std::string& n : report.notes) model_.Log(LogEntry::Level::kWarning, n);
               ReplaceSession(std::move(p),
                              "imported " + std::to_string(report.stations.size()) + " station(s) from " +
                                  std::to_string(n_files) + " file(s)",
                              Carry());
             };
           });
}

void Controller::Drop(const std::vector<std::string>& drops) {
  // A project first (the clouds dropped with it are added to it), then all clouds in one step.
  // Scanner files (E57, PTX, PTS, LAS) are imported, with any clouds dropped beside them.
  std::vector<std::string> projects, clouds, scans;
  for (const auto& d : drops) {
    if (EndsWithI(d, ".json")) {
      projects.push_back(d);
    } else if (IsCloudFile(d)) {
      clouds.push_back(d);
    } else if (IsScanFile(d)) {
      scans.push_back(d);
    } else {
      ReportError("cannot open '" + d + "'",
                  "drop a project file (.stationreg.json), a cloud (.ply, .pcd, .xyz) or a scanner file (.e57, .ptx, "
                  ".pts, .las)");
    }
  }
  if (projects.size() > 1) {
    ReportError("several project files dropped at once",
                "drop one project file (with cloud files to add to it, if any)");
    return;
  }
  if (!scans.empty()) {
    if (!projects.empty()) {
      ReportError("a project file dropped with scanner files",
                  "open the project first, then drop the scanner files on it");
      return;
    }
    scans.insert(scans.end(), clouds.begin(), clouds.end());
    ImportScans(scans);
    return;
  }
  if (!projects.empty()) {
    OpenProject(projects[0], clouds);
  } else {
    AddStations(clouds);
  }
}

// ---------------------------------------------------------------------------------------------
// Registration

Mat4 Controller::CurrentPose(int i) const {
  if (!session_ || i < 0 || i >= int(session_->project().stations.size())) return Mat4::Identity();
  return session_->project().stations[i].world_from_station.value_or(Mat4::Identity());
}

void Controller::Rederive() {
  if (!session_) return;
  Project& project = session_->project();
  std::vector<std::optional<Mat4>> original;
  for (const auto& v : model_.stations())
    original.push_back(v.had_pose ? std::optional<Mat4>(v.original_world_from_station) : std::nullopt);
  links_ = Links(model_, project);
  derivation_ = DerivePoses(project, links_, options_, original);
  for (size_t i = 0; i < project.stations.size() && i < model_.stations().size(); ++i) {
    StationView& v = model_.stations()[i];
    const DerivedStation& d = derivation_.stations[i];
    project.stations[i].world_from_station = d.world_from_station ? d.world_from_station : original[i];
    if (v.status == "not loaded" || v.status == "failed") continue;
    v.status = d.status;
    v.reason = d.reason;
  }
  UpdateChanges();
  MarkSync();
}

void Controller::SelectPair(const std::string& target, const std::string& source) {
  model_.SelectPair(target, source);
  UpdateChanges();
  MarkSync();
}

void Controller::Register(Stage stage) {
  if (!session_) {
    ReportError("no project is open", "open a project first");
    return;
  }
  const int ti = model_.Find(model_.target()), si = model_.Find(model_.source());
  if (ti < 0 || si < 0 || ti == si) {
    ReportError("choose a target and a different source station", "pick them in the Registration panel");
    return;
  }
  if (!model_.stations()[ti].loaded || !model_.stations()[si].loaded) {
    ReportError("station " + model_.stations()[model_.stations()[ti].loaded ? si : ti].id + " is not loaded",
                "see its reason in the Stations panel and fix its files");
    return;
  }
  // The fine step refines the poses the stations have: a source with none (never aligned, no pose in
  // the project file) has nothing to refine.
  const StationView& sv = model_.stations()[si];
  if (stage == Stage::kFine && sv.status == "not registered" && !sv.had_pose) {
    ReportError("no coarse alignment yet for " + sv.id + " -> " + model_.target() +
                    ": the fine step refines a pose, and " + sv.id + " has none",
                "run coarse first (or Run both)");
    return;
  }
  PipelineOptions options = options_;
  options.stage = stage;
  try {
    options.Check();
  } catch (const std::exception& e) {
    ReportError(std::string("invalid option: ") + e.what(), "correct it in the Registration panel");
    return;
  }
  // The fine step starts from the poses the stations have now (after a coarse step: its result).
  if (!session_->project().stations[ti].world_from_station)
    session_->project().stations[ti].world_from_station = Mat4::Identity();
  if (!session_->project().stations[si].world_from_station)
    session_->project().stations[si].world_from_station = Mat4::Identity();
  model_.pose_view = PoseView::kCurrent;
  const std::string target = model_.target(), source = model_.source();
  const PlaneChoices choices = model_.choices();
  Session* session = session_.get();
  const char* stage_name = stage == Stage::kCoarse ? "coarse" : stage == Stage::kFine ? "fine" : "coarse + fine";
  StartJob(JobKind::kRegisterPair, std::string("registration ") + stage_name + " " + source + " -> " + target,
           [this, session, target, source, options, choices, stage](JobControl& job) -> std::function<void()> {
             auto result = std::make_shared<PairResult>(session->RegisterPair(target, source, options, choices, &job));
             return [this, session, result, stage, target, source]() {
               if (session != session_.get()) return;
               RegistrationStep step;
               step.target = target;
               step.source = source;
               step.stage = stage;
               step.result = *result;
               model_.PushStep(std::move(step));
               Rederive();
               const PairResult& r = *result;
               if (r.ok) {
                 const int si = model_.Find(source);
                 std::string msg = Fmt("%s -> %s: ok (%s", source.c_str(), target.c_str(),
                                       si >= 0 ? model_.stations()[si].status.c_str() : "?");
                 if (r.coarse) msg += Fmt(", %d matches, %d inliers", r.coarse->matches, r.coarse->inliers);
                 if (r.fine)
                   msg += Fmt(", %d plane pairs used, RMSE %.1f mm", r.fine->used_plane_pairs, r.fine->rmse_m * 1000);
                 if (r.evaluation) msg += Fmt(", rotation error %.3f deg", r.evaluation->rotation_error_deg);
                 model_.Info(msg + ")");
               } else {
                 model_.Log(LogEntry::Level::kWarning, source + " -> " + target + " failed: " + r.reason);
                 if (!scripted_)
                   problem_ = "Registration of " + source + " to " + target + " failed: " + r.reason +
                              "\n\nWhat to do: " + FailureAdvice(r);
               }
               for (const auto& v : model_.stations())
                 if (v.status == "stale")
                   model_.Log(LogEntry::Level::kWarning, "station " + v.id + " is stale: " + v.reason);
               if (r.coarse && !r.coarse->image_matches.empty()) show_matches_tab = model_.show_matches;
             };
           });
}

std::optional<PipelineOptions> Controller::WholeProjectOptions(const std::string& what) {
  if (!session_) {
    ReportError("no project is open", "open a project first");
    return std::nullopt;
  }
  if (job_.running()) {
    ReportError("cannot " + what + " while '" + job_.name + "' runs", "wait for it or press Cancel");
    return std::nullopt;
  }
  for (const auto& v : model_.stations())
    if (!v.loaded) {
      ReportError("station " + v.id + " is not loaded", "fix its files or remove it, then " + what);
      return std::nullopt;
    }
  PipelineOptions options = options_;
  options.stage = Stage::kAll;
  try {
    options.Check();
  } catch (const std::exception& e) {
    ReportError(std::string("invalid option: ") + e.what(), "correct it in the Registration panel");
    return std::nullopt;
  }
  return options;
}

void Controller::RegisterAll() {
  const std::optional<PipelineOptions> checked = WholeProjectOptions("register all");
  if (!checked) return;
  const PipelineOptions options = *checked;
  model_.pose_view = PoseView::kCurrent;
  {
    std::lock_guard<std::mutex> lock(pair_progress_mutex_);
    pair_progress_.clear();
    if (!session_->project().auto_pairs)
      for (const auto& [t, s] : session_->project().EffectivePairs()) pair_progress_[t + "-" + s] = "waiting";
  }
  JobControl::Callback callback = PairProgressCallback();
  Session* session = session_.get();
  StartJob(
      JobKind::kRegisterAll, "register all pairs",
      [this, session, options](JobControl& job) -> std::function<void()> {
        auto result = std::make_shared<ProjectResult>(session->RegisterProject(options, &job));
        return [this, session, result]() {
          if (session != session_.get()) return;
          const int batch = model_.NewBatch();
          for (const auto& p : result->pairs) model_.PushStep({p.target, p.source, Stage::kAll, p, batch});
          Rederive();
          int ok = 0;
          for (const auto& p : result->pairs) {
            ok += p.ok;
            if (p.ok) {
              model_.Info(p.source + " -> " + p.target + ": ok" +
                          (p.FineOk() && p.fine ? Fmt(", RMSE %.1f mm", p.fine->rmse_m * 1000) : std::string()));
            } else {
              model_.Log(LogEntry::Level::kWarning, p.source + " -> " + p.target + " failed: " + p.reason);
            }
          }
          for (const auto& l : derivation_.result.loops)
            model_.Info(Fmt("loop %s: closure %.3f deg, %.1f mm before adjustment%s", Join(l.stations, "-").c_str(),
                            l.rotation_error_before_deg, l.translation_error_before_m * 1000,
                            l.consistent ? "" : " (inconsistent)"));
          model_.Info(Fmt("register all: %d of %zu pairs ok", ok, result->pairs.size()));
        };
      },
      callback);
}

JobControl::Callback Controller::PairProgressCallback() {
  return [this](double, const std::string& stage) {
    if (stage.rfind("pair ", 0) != 0) return;
    const size_t colon = stage.find(": ");
    if (colon == std::string::npos) return;
    std::lock_guard<std::mutex> lock(pair_progress_mutex_);
    pair_progress_[stage.substr(5, colon - 5)] = stage.substr(colon + 2);
  };
}

void Controller::FindPairs() {
  const std::optional<PipelineOptions> checked = WholeProjectOptions("find pairs");
  if (!checked) return;
  const PipelineOptions options = *checked;
  Project& project = session_->project();
  // The candidates from the starting poses see the poses of the project file, as `stationreg register
  // --pairs auto` does, not the ones derived in this session.
  for (size_t i = 0; i < project.stations.size() && i < model_.stations().size(); ++i) {
    const StationView& v = model_.stations()[i];
    project.stations[i].world_from_station =
        v.had_pose ? std::optional<Mat4>(v.original_world_from_station) : std::nullopt;
  }
  const bool was_auto = project.auto_pairs;
  project.auto_pairs = true;
  model_.pose_view = PoseView::kCurrent;
  {
    std::lock_guard<std::mutex> lock(pair_progress_mutex_);
    pair_progress_.clear();
  }
  Session* session = session_.get();
  StartJob(
      JobKind::kFindPairs, "find pairs",
      [this, session, options](JobControl& job) -> std::function<void()> {
        auto result = std::make_shared<ProjectResult>(session->RegisterProject(options, &job));
        return [this, session, result]() {
          if (session != session_.get()) return;
          Project& p = session->project();
          // The reference the run took (the best-linked station of the largest linked group when the project
          // names none) is named, so that the explicit pairs compose as they did, here and in the saved file.
          if (p.reference.empty()) p.reference = result->reference;
          p.auto_pairs = false;
          p.pairs.clear();
          p.pair_starts.clear();
          for (const auto& pr : result->pairs) {
            p.pairs.emplace_back(pr.target, pr.source);
            model_.dropped_links.erase({pr.target, pr.source});
          }
          candidates_ = result->candidates;
          // A link of the second round started from the poses the first round composed: it keeps that start,
          // so that the saved project registers it as this run did.
          for (const auto& c : candidates_)
            if (c.accepted && c.candidate.start)
              p.pair_starts[{c.candidate.target, c.candidate.source}] = *c.candidate.start;
          const int batch = model_.NewBatch();
          for (const auto& pr : result->pairs) model_.PushStep({pr.target, pr.source, Stage::kAll, pr, batch});
          Rederive();
          for (const auto& c : candidates_) {
            if (c.accepted) continue;
            model_.Log(LogEntry::Level::kWarning, "candidate " + c.candidate.source + " -> " + c.candidate.target +
                                                      " (" + Join(c.candidate.cues, ", ") + ") rejected: " + c.reason);
          }
          for (size_t i = 0; i < model_.stations().size(); ++i) {
            const StationView& v = model_.stations()[i];
            if (v.status == "not registered")
              model_.Log(LogEntry::Level::kWarning, "station " + v.id + " joins nothing: " + v.reason);
          }
          for (const auto& l : derivation_.result.loops)
            model_.Info(Fmt("loop %s: closure %.3f deg, %.1f mm before adjustment%s", Join(l.stations, "-").c_str(),
                            l.rotation_error_before_deg, l.translation_error_before_m * 1000,
                            l.consistent ? "" : " (inconsistent)"));
          model_.Info(Fmt("find pairs: %zu candidates, %zu accepted; the project's pairs are now these %zu links",
                          candidates_.size(), result->pairs.size(), result->pairs.size()));
        };
      },
      PairProgressCallback());
  if (job_.running() && job_.kind == JobKind::kFindPairs) {
    // Cancelled or failed: the project's pairs stay as they were, the poses as the links give them.
    job_.finally = [this, session, was_auto]() {
      if (session != session_.get()) return;
      if (session->project().auto_pairs && !was_auto) session->project().auto_pairs = false;
      Rederive();
    };
  } else {
    project.auto_pairs = was_auto;
    Rederive();
  }
}

void Controller::MakePairsExplicit() {
  Project& p = session_->project();
  if (p.auto_pairs) {
    p.auto_pairs = false;
    p.pairs.clear();
    p.pair_starts.clear();
    for (const auto& l : links_) p.pairs.emplace_back(l.target, l.source);
    // The links the last Find pairs' second round made keep the composed start they were registered from.
    for (const auto& c : candidates_)
      if (c.accepted && c.candidate.start) p.pair_starts[{c.candidate.target, c.candidate.source}] = *c.candidate.start;
  } else if (p.pairs.empty()) {
    p.pairs = p.EffectivePairs();
  }
}

void Controller::DropLink(const std::string& target, const std::string& source) {
  if (!session_) {
    ReportError("no project is open", "open a project first");
    return;
  }
  if (job_.running()) {
    ReportError("cannot drop a link while '" + job_.name + "' runs", "wait for it or press Cancel");
    return;
  }
  bool found = false;
  for (const auto& l : links_) found |= l.target == target && l.source == source;
  if (!found) {
    ReportError("no link " + source + " -> " + target + " to drop", "pick one of the links table's rows");
    return;
  }
  Project& p = session_->project();
  const bool was_auto = p.auto_pairs;
  const auto was_pairs = p.pairs;
  MakePairsExplicit();
  p.pairs.erase(std::remove(p.pairs.begin(), p.pairs.end(), std::make_pair(target, source)), p.pairs.end());
  if (p.pairs.empty()) {
    p.auto_pairs = was_auto;
    p.pairs = was_pairs;
    ReportError("the link " + source + " -> " + target + " is the project's last pair",
                "add another link before dropping this one");
    return;
  }
  model_.dropped_links.insert({target, source});
  Rederive();
  model_.Info("dropped link " + source + " -> " + target + ": the poses follow from the " +
              std::to_string(links_.size()) + " link(s) left");
}

void Controller::AddLink(const std::string& target, const std::string& source) {
  if (!session_) {
    ReportError("no project is open", "open a project first");
    return;
  }
  if (job_.running()) {
    ReportError("cannot add a link while '" + job_.name + "' runs", "wait for it or press Cancel");
    return;
  }
  Project& p = session_->project();
  for (const std::string& id : {target, source})
    if (p.FindStation(id) < 0) {
      ReportError("no station '" + id + "' in the project", "name two of the project's stations");
      return;
    }
  if (target == source) {
    ReportError("a link joins two different stations", "choose another source");
    return;
  }
  for (const auto& l : links_)
    if ((l.target == target && l.source == source) || (l.target == source && l.source == target)) {
      ReportError("the link " + l.source + " -> " + l.target + " is already in the project", "");
      return;
    }
  MakePairsExplicit();
  model_.dropped_links.erase({target, source});
  p.pairs.emplace_back(target, source);
  Rederive();
  model_.Info("added link " + source + " -> " + target +
              (model_.LatestStep(target, source) ? ": its last run is in effect again"
                                                 : ": not run yet (Register all, or Run both on the pair)"));
}

void Controller::Undo() {
  if (job_.running()) {
    ReportError("cannot undo while '" + job_.name + "' runs", "wait for it or press Cancel");
    return;
  }
  if (!model_.Undo()) throw InputError("nothing to undo");
  Rederive();
}

void Controller::Redo() {
  if (job_.running()) {
    ReportError("cannot redo while '" + job_.name + "' runs", "wait for it or press Cancel");
    return;
  }
  if (!model_.Redo()) throw InputError("nothing to redo");
  Rederive();
}

// ---------------------------------------------------------------------------------------------
// Planes

void Controller::Pick(const PointPick& pk) {
  if (!session_) return;
  if (pk.station < 0 || pk.station >= int(model_.stations().size())) {
    model_.Log(LogEntry::Level::kWarning,
               "no point of " + model_.target() + " or " + model_.source() + " under the cursor");
    return;
  }
  const std::string& id = model_.stations()[pk.station].id;
  const bool is_target = id == model_.target(), is_source = id == model_.source();
  if (!is_target && !is_source) {
    model_.Log(LogEntry::Level::kWarning, "the point picked belongs to " + id + ", which is not in the selected pair " +
                                              model_.source() + " -> " + model_.target() +
                                              ": select the pair in the Registration panel first");
    return;
  }
  if (model_.click_mode == ClickMode::kSeedPlane) {
    SeedPlane(pk.station, pk.point);
    return;
  }
  if (model_.click_mode == ClickMode::kPickPoints) {
    AddHandPoint(pk.station, pk.point);
    return;
  }
  if (pk.plane < 0 || pk.station >= int(planes_.size()) || pk.plane >= int(planes_[pk.station].size())) {
    model_.Log(LogEntry::Level::kWarning,
               Fmt("point %zu of %s lies on none of its planes: grow one there (seed-plane mode, key G)", pk.point,
                   id.c_str()));
    return;
  }
  const int plane_id = planes_[pk.station][pk.plane].id;
  const int k = model_.PickPlane(is_target, plane_id);
  std::string msg = Fmt("picked plane %d of the %s %s", plane_id, is_target ? "target" : "source", id.c_str());
  const PairResult* r = model_.LatestFine();
  if (k >= 0 && r && r->fine) {
    const PlanePair& pp = r->fine->plane_pairs[k];
    msg += Fmt(": candidate pair #%d (T%d/S%d, %.2f deg, %.0f mm, %s)", k, pp.target_plane, pp.source_plane,
               pp.angle_deg, pp.offset_m * 1000,
               pp.used       ? "used"
               : pp.rejected ? "rejected"
                             : "not used");
  } else {
    msg += ": in no candidate pair";
  }
  if (model_.hand_target_plane >= 0 && model_.hand_source_plane >= 0)
    msg += Fmt("; T%d and S%d can be paired by hand", model_.hand_target_plane, model_.hand_source_plane);
  model_.Info(msg);
  MarkSync();
}

void Controller::SeedPlane(int station, size_t point) {
  if (!session_ || station < 0 || station >= int(session_->project().stations.size())) return;
  Session* session = session_.get();
  const std::string id = session->project().stations[station].id;
  const PipelineOptions options = options_;
  StartJob(JobKind::kSeedPlane, "growing a plane on " + id + " from point " + std::to_string(point),
           [this, session, station, point, options, id](JobControl& job) -> std::function<void()> {
             auto added = std::make_shared<bool>(false);
             auto plane = std::make_shared<Plane>(session->SeedPlane(station, point, options, added.get(), &job));
             return [this, session, station, added, plane, id, point]() {
               if (session != session_.get()) return;
               if (station >= int(planes_.size())) return;
               if (*added) {
                 planes_[station].push_back(*plane);
                 grown_.push_back({id, point});
                 if (sink_) sink_->ShowPlanes(station, planes_[station]);
                 model_.Info(Fmt("plane %d grown on %s: %zu points, %.2f m2, rms %.1f mm, %s", plane->id, id.c_str(),
                                 plane->inliers.size(), plane->area_m2, plane->rms_m * 1000,
                                 plane->horizontal ? "horizontal"
                                 : plane->vertical ? "vertical"
                                                   : "oblique"));
               } else {
                 model_.Info(Fmt("the point lies on plane %d of %s already", plane->id, id.c_str()));
               }
               model_.show_planes = true;
               if (id == model_.target() || id == model_.source()) model_.PickPlane(id == model_.target(), plane->id);
               MarkSync();
             };
           });
}

size_t Controller::NearestPoint(int station, const Vec3& local) const {
  const Cloud& c = session_->project().stations.at(station).cloud;
  if (c.empty()) throw InputError("station " + session_->project().stations[station].id + " has no points");
  size_t best = 0;
  double bd = std::numeric_limits<double>::infinity();
  for (size_t i = 0; i < c.size(); ++i) {
    const double d = (c.positions[i].cast<double>() - local).squaredNorm();
    if (d < bd) {
      bd = d;
      best = i;
    }
  }
  return best;
}

void Controller::RejectPlanePair(int t, int s) {
  model_.RejectPlanePair(t, s);
  MarkSync();
}

void Controller::RestorePlanePair(int t, int s) {
  model_.RestorePlanePair(t, s);
  MarkSync();
}

void Controller::ForcePlanePair(int t, int s) {
  model_.ForcePlanePair(t, s);
  MarkSync();
}

void Controller::PairPickedPlanes() {
  model_.PairPickedPlanes();
  model_.Info(Fmt("planes T%d and S%d paired by hand for the next fine run", model_.hand_target_plane,
                  model_.hand_source_plane));
  MarkSync();
}

void Controller::ClearPlaneChoices() {
  model_.ClearPlaneChoices();
  MarkSync();
}

// ---------------------------------------------------------------------------------------------
// Colour by distance

void Controller::SetColourByDistance(bool on) {
  model_.colour_by_distance = on;
  if (!on) {
    distance_colours_.clear();
    distance_target_ = distance_source_ = -1;
    ++distance_version_;
  }
  MarkSync();
}

const std::vector<std::array<unsigned char, 3>>* Controller::DistanceColours(int station) const {
  auto it = distance_colours_.find(station);
  return it == distance_colours_.end() ? nullptr : &it->second;
}

void Controller::StartDistances() {
  if (!model_.colour_by_distance || !session_) return;
  const Project& project = session_->project();
  const int ti = model_.Find(model_.target()), si = model_.Find(model_.source());
  if (ti < 0 || si < 0 || ti == si || !model_.stations()[ti].loaded || !model_.stations()[si].loaded) return;
  const Mat4 wt = DisplayPose(model_, project, ti), ws = DisplayPose(model_, project, si);
  if (ti == distance_target_ && si == distance_source_ && wt == distance_target_pose_ && ws == distance_source_pose_)
    return;
  distance_target_ = ti;
  distance_source_ = si;
  distance_target_pose_ = wt;
  distance_source_pose_ = ws;
  Session* session = session_.get();
  const double max_m = distance_max_m();
  StartJob(JobKind::kDistance, "distance to the other station " + model_.source() + " <-> " + model_.target(),
           [this, session, ti, si, wt, ws, max_m](JobControl& job) -> std::function<void()> {
             const Cloud& t = session->project().stations[ti].cloud;
             const Cloud& s = session->project().stations[si].cloud;
             job.Report(0.0, "source to target");
             auto ds = std::make_shared<std::vector<float>>(CloudToCloudDistances(s, ws, t, wt, max_m));
             job.Report(0.5, "target to source");
             auto dt = std::make_shared<std::vector<float>>(CloudToCloudDistances(t, wt, s, ws, max_m));
             return [this, session, ti, si, ds, dt, max_m]() {
               if (session != session_.get() || !model_.colour_by_distance) return;
               distance_colours_.clear();
               for (const auto& [i, d] : {std::pair{si, ds}, std::pair{ti, dt}}) {
                 auto& c = distance_colours_[i];
                 c.reserve(d->size());
                 for (float x : *d) c.push_back(DistanceColour(x, max_m));
                 size_t n = 0;
                 const double med = MedianFinite(*d, &n);
                 const int other = i == si ? ti : si;
                 model_.Info(Fmt("distance of %s to %s: median %.1f mm over the %.0f %% of its points within %.0f mm",
                                 model_.stations()[i].id.c_str(), model_.stations()[other].id.c_str(), med * 1000,
                                 d->empty() ? 0.0 : 100.0 * double(n) / double(d->size()), max_m * 1000));
               }
               ++distance_version_;
               MarkSync();
             };
           });
}

// ---------------------------------------------------------------------------------------------
// The site's changes

const PairResult* Controller::ChangesResult() const {
  const RegistrationStep* st = model_.LatestStep(model_.target(), model_.source());
  if (!st || !st->result.free_space) return nullptr;
  return &st->result;
}

void Controller::UpdateChanges() {
  const PairResult* r = session_ ? ChangesResult() : nullptr;
  auto loaded = [&](const std::string& id) {
    const int i = model_.Find(id);
    return i >= 0 && model_.stations()[i].loaded;
  };
  const std::string key = r ? Fmt("%s|%s|%zu|%zu|%d%d", r->target.c_str(), r->source.c_str(), model_.history_position(),
                                  model_.history_size(), int(loaded(r->target)), int(loaded(r->source)))
                            : std::string();
  if (key == change_key_) return;
  change_key_ = key;
  change_points_.clear();
  model_.selected_change = -1;
  if (!r) return;
  change_points_.resize(r->free_space->changes.size());
  for (const std::string& id : {r->target, r->source}) {
    const int i = session_->project().FindStation(id);
    if (!loaded(id)) continue;
    const auto idx = ChangePointIndices(*r, session_->project().stations[i].cloud, id);
    for (size_t k = 0; k < idx.size() && k < change_points_.size(); ++k)
      if (!idx[k].empty()) change_points_[k] = idx[k];
  }
}

void Controller::SelectChange(int k) {
  const PairResult* r = ChangesResult();
  if (k < 0) {
    model_.selected_change = -1;
    MarkSync();
    return;
  }
  if (!r || k >= int(r->free_space->changes.size()))
    throw InputError(Fmt("no change %d: the selected pair's latest run found %zu", k + 1,
                         r ? r->free_space->changes.size() : size_t(0)));
  model_.selected_change = k;
  const ChangeLayer layer = MakeChangeLayer(model_, session_->project(), *r, change_points_, k);
  const ChangeRow& row = layer.rows[k];
  model_.show_changes = true;
  if (sink_) sink_->FrameBox(row.world_min, row.world_max);
  model_.Info(
      Fmt("change %d: %d points of %s (%zu in the cloud), %.2f x %.2f x %.2f m, centre (%.3f, %.3f, %.3f) in "
          "%s's frame, (%.3f, %.3f, %.3f) in the view",
          row.number, row.points, row.station.c_str(), row.cloud_points, row.size.x(), row.size.y(), row.size.z(),
          row.centre.x(), row.centre.y(), row.centre.z(), r->target.c_str(), row.world_centre.x(), row.world_centre.y(),
          row.world_centre.z()));
  MarkSync();
}

// ---------------------------------------------------------------------------------------------
// Alignment by hand

void Controller::AddHandPoint(int station, size_t point) {
  if (!session_ || station < 0 || station >= int(session_->project().stations.size())) return;
  const std::string& id = session_->project().stations[station].id;
  const bool is_target = id == model_.target(), is_source = id == model_.source();
  if (!is_target && !is_source)
    throw InputError("station " + id + " is not in the selected pair " + model_.source() + " -> " + model_.target());
  const Cloud& cloud = session_->project().stations[station].cloud;
  if (point >= cloud.size()) throw InputError(Fmt("station %s has no point %zu", id.c_str(), point));
  if (hand_.target != model_.target() || hand_.source != model_.source()) {
    hand_ = HandPoints();
    hand_.target = model_.target();
    hand_.source = model_.source();
  }
  const Vec3 p = cloud.positions[point].cast<double>();
  (is_target ? hand_.target_point : hand_.source_point) = p;
  if (hand_.target_point && hand_.source_point) {
    hand_.pairs.emplace_back(*hand_.target_point, *hand_.source_point);
    const auto& [t, q] = hand_.pairs.back();
    model_.Info(Fmt("point pair %zu: %s (%.3f, %.3f, %.3f) with %s (%.3f, %.3f, %.3f)", hand_.pairs.size(),
                    hand_.target.c_str(), t.x(), t.y(), t.z(), hand_.source.c_str(), q.x(), q.y(), q.z()));
    hand_.target_point.reset();
    hand_.source_point.reset();
  } else {
    model_.Info(Fmt("point of %s picked at (%.3f, %.3f, %.3f): now pick its counterpart on %s", id.c_str(), p.x(),
                    p.y(), p.z(), (is_target ? hand_.source : hand_.target).c_str()));
  }
  MarkSync();
}

void Controller::PickOnPhoto(int station, int image, double u, double v) {
  if (!session_ || station < 0 || station >= int(session_->project().stations.size()))
    throw InputError("no such station");
  const Station& st = session_->project().stations[size_t(station)];
  const StationData& d = session_->Data(station);
  if (image < 0 || image >= int(d.maps.image_maps.size()))
    throw InputError(Fmt("station %s has no photo %d with a pixel -> point map (%zu mapped)", st.id.c_str(), image,
                         d.maps.image_maps.size()));
  const PixelPointMap& map = d.maps.image_maps[size_t(image)];
  const int32_t point = map.PointAt(u, v, options_.texture.lookup_radius_px);
  if (point < 0) {
    model_.Log(LogEntry::Level::kWarning,
               Fmt("photo %d of %s sees no point of the station at pixel (%.1f, %.1f)", image, st.id.c_str(), u, v));
    return;
  }
  model_.Info(Fmt("photo %d of %s: pixel (%.1f, %.1f) sees point %d", image, st.id.c_str(), u, v, point));
  AddHandPoint(station, size_t(point));
}

std::optional<Eigen::Vector2d> Controller::PhotoPixel(int station, int image, const Vec3& local) const {
  if (!session_ || station < 0 || station >= int(session_->project().stations.size())) return std::nullopt;
  const Station& st = session_->project().stations[size_t(station)];
  const StationData& d = session_->Data(station);
  if (image < 0 || image >= int(st.images.size()) || image >= int(d.maps.image_maps.size())) return std::nullopt;
  const StationImage& im = st.images[size_t(image)];
  const PixelPointMap& map = d.maps.image_maps[size_t(image)];
  if (im.scan_grid) return std::nullopt;  // the scan's own panorama: its pixels are its points, not a projection
  // The photo's pose is in the file's frame; the points are held minus the cloud's shift.
  const Camera& cam = session_->project().Camera(im.camera);
  const Vec3 c = (InverseRigid(im.station_from_camera) * (local + st.cloud.shift).homogeneous()).head<3>();
  Eigen::Vector2d px;
  double depth = 0;
  if (!cam.Project(c, &px, &depth) || !cam.InImage(px)) return std::nullopt;
  const int x = int(px.x() + 0.5), y = int(px.y() + 0.5);  // the map's pixel, as the colour mapping takes it
  if (x < 0 || y < 0 || x >= map.width() || y >= map.height()) return std::nullopt;
  const float nearest = map.depth()[size_t(y) * map.width() + x];
  const TextureOptions& t = options_.texture;
  if (std::isfinite(nearest) && depth > nearest + t.occlusion_abs_m + t.occlusion_rel * nearest) return std::nullopt;
  return px;
}

void Controller::RemoveHandPair(int k) {
  if (k < 0 || k >= int(hand_.pairs.size())) throw InputError(Fmt("no point pair %d", k + 1));
  hand_.pairs.erase(hand_.pairs.begin() + k);
  MarkSync();
}

void Controller::ClearHandPoints() {
  hand_ = HandPoints();
  hand_.target = model_.target();
  hand_.source = model_.source();
  MarkSync();
}

bool Controller::HandPairReady() {
  if (!session_) {
    ReportError("no project is open", "open a project first");
    return false;
  }
  const int ti = model_.Find(model_.target()), si = model_.Find(model_.source());
  if (ti < 0 || si < 0 || ti == si) {
    ReportError("choose a target and a different source station", "pick them in the Registration panel");
    return false;
  }
  if (!model_.stations()[ti].loaded || !model_.stations()[si].loaded) {
    ReportError("station " + model_.stations()[model_.stations()[ti].loaded ? si : ti].id + " is not loaded",
                "see its reason in the Stations panel and fix its files");
    return false;
  }
  return true;
}

void Controller::AlignByHand() {
  if (!HandPairReady()) return;
  if (hand_.target != model_.target() || hand_.source != model_.source() || hand_.pairs.size() < 3) {
    const size_t n = hand_.target == model_.target() && hand_.source == model_.source() ? hand_.pairs.size() : 0;
    ReportError(Fmt("an alignment by hand needs at least three point pairs (%zu picked on %s -> %s)", n,
                    model_.source().c_str(), model_.target().c_str()),
                "set the click mode to pick points, then click a point of the target and its counterpart on the "
                "source, three times or more");
    return;
  }
  PipelineOptions options = options_;
  options.stage = Stage::kFine;
  ManualCoarse manual;
  manual.point_pairs = hand_.pairs;
  auto hr = std::make_shared<HandResult>();
  hr->target = model_.target();
  hr->source = model_.source();
  hr->pairs = hand_.pairs;
  try {
    options.Check();
    hr->estimate = ManualCoarseEstimate(manual, options.fine, &hr->estimate_rmse_m);
  } catch (const std::exception& e) {
    ReportError(e.what(), "move or replace the point pairs in the Align by hand panel");
    return;
  }
  hr->estimate_residuals = PairResiduals(hr->pairs, hr->estimate);
  StartHandAlignment(manual, options, hr);
}

void Controller::MoveSource(const Vec3& d_world, double yaw_deg) {
  if (!HandPairReady()) return;
  const Project& project = session_->project();
  const int ti = model_.Find(model_.target()), si = model_.Find(model_.source());
  const Mat4 world_from_target = DisplayPose(model_, project, ti);
  const Mat4 world_from_source = DisplayPose(model_, project, si);  // where it is drawn, moved or not
  Model::MovedSource moved{model_.target(), model_.source(), Mat4::Identity()};
  moved.target_from_source = InverseRigid(world_from_target) * MoveStation(world_from_source, d_world, yaw_deg);
  model_.moved_source = moved;
  MarkSync();
}

void Controller::ResetMovedSource() {
  if (model_.moved_source) model_.Info(model_.moved_source->source + " is drawn at its pose again");
  model_.moved_source.reset();
  MarkSync();
}

std::optional<Mat4> Controller::MovedSource() const {
  const auto& m = model_.moved_source;
  if (m && m->target == model_.target() && m->source == model_.source()) return m->target_from_source;
  return std::nullopt;
}

void Controller::AlignFromMovedSource() {
  if (!HandPairReady()) return;
  const std::optional<Mat4> moved = MovedSource();
  if (!moved) {
    ReportError(Fmt("%s has not been moved by hand", model_.source().c_str()),
                "set the click mode to move the source, drag it over its place in the top view (shift+drag turns "
                "it), then align from there");
    return;
  }
  PipelineOptions options = options_;
  options.stage = Stage::kFine;
  ManualCoarse manual;
  manual.target_from_source = *moved;
  auto hr = std::make_shared<HandResult>();
  hr->target = model_.target();
  hr->source = model_.source();
  hr->estimate = *moved;
  try {
    options.Check();
  } catch (const std::exception& e) {
    ReportError(e.what(), "correct the options");
    return;
  }
  // The transform the fine stage starts from, as `stationreg align --transform` takes it.
  std::string numbers;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) numbers += Fmt("%s%.17g", r || c ? " " : "", (*moved)(r, c));
  model_.Info(hr->source + " -> " + hr->target + " placed by hand: target_from_source " + numbers);
  StartHandAlignment(manual, options, hr);
}

void Controller::StartHandAlignment(const ManualCoarse& manual, const PipelineOptions& options,
                                    std::shared_ptr<HandResult> hr) {
  model_.pose_view = PoseView::kCurrent;
  const PlaneChoices choices = model_.choices();
  Session* session = session_.get();
  const bool by_points = !hr->pairs.empty();
  StartJob(
      JobKind::kRegisterPair, "alignment by hand " + hr->source + " -> " + hr->target,
      [this, session, manual, options, choices, hr, by_points](JobControl& job) -> std::function<void()> {
        hr->result = session->RegisterPairFrom(hr->target, hr->source, manual, options, choices, &job);
        if (hr->result.ok) hr->residuals = PairResiduals(hr->pairs, hr->result.target_from_source);
        return [this, session, hr, by_points]() {
          if (session != session_.get()) return;
          RegistrationStep step;
          step.target = hr->target;
          step.source = hr->source;
          step.stage = Stage::kFine;
          step.result = hr->result;
          model_.PushStep(std::move(step));
          hand_result_ = *hr;
          const PairResult& r = hr->result;
          // An accepted result is where the source is drawn from now on.
          if (r.ok && model_.moved_source && model_.moved_source->target == hr->target &&
              model_.moved_source->source == hr->source)
            model_.moved_source.reset();
          Rederive();
          if (by_points) {
            model_.Info(Fmt("%s -> %s by hand: %zu point pairs, estimate residual %.1f mm", hr->source.c_str(),
                            hr->target.c_str(), hr->pairs.size(), hr->estimate_rmse_m * 1000));
          } else {
            model_.Info(hr->source + " -> " + hr->target + " by hand: from where the operator placed the source");
          }
          for (size_t k = 0; k < hr->pairs.size(); ++k)
            model_.Info(Fmt("  point pair %zu: %.1f mm under the estimate", k + 1, hr->estimate_residuals[k] * 1000) +
                        (k < hr->residuals.size() ? Fmt(", %.1f mm under the result", hr->residuals[k] * 1000)
                                                  : std::string()));
          if (r.ok) {
            model_.Info(
                hr->source + " -> " + hr->target + " aligned by hand: ok" +
                (r.fine_decision ? std::string(" (fine: ") + ToString(r.fine_decision->method) + ")" : std::string()));
          } else {
            model_.Log(LogEntry::Level::kWarning,
                       hr->source + " -> " + hr->target + " aligned by hand failed: " + r.reason);
            if (!scripted_)
              problem_ = "The alignment by hand of " + hr->source + " to " + hr->target + " failed: " + r.reason +
                         "\n\nWhat to do: " + FailureAdvice(r);
          }
        };
      });
}

void Controller::SaveHandPoints(const std::string& path) {
  try {
    if (!session_) throw InputError("no project is open");
    if (hand_.pairs.empty()) throw InputError("no point pairs picked to save");
    CheckOutputs(ProjectInputFiles(session_->project()), {{path, "point pairs"}});
    std::string text = "# point pairs of " + hand_.source + " -> " + hand_.target + " (stationreg align PROJECT " +
                       hand_.target + " " + hand_.source + " --points FILE): target x,y,z then source x,y,z\n";
    text += "target_x,target_y,target_z,source_x,source_y,source_z\n";
    for (const auto& [t, q] : hand_.pairs)
      text += Fmt("%.17g,%.17g,%.17g,%.17g,%.17g,%.17g\n", t.x(), t.y(), t.z(), q.x(), q.y(), q.z());
    WriteFileAtomically(path, [&](std::ostream& os) { os << text; });
    model_.Info(Fmt("%zu point pairs written to %s", hand_.pairs.size(), path.c_str()));
  } catch (const std::exception& e) {
    ReportError(e.what(), "choose a folder you can write to, not one of the project's files");
  }
}

// ---------------------------------------------------------------------------------------------
// Export

void Controller::Export(const std::string& path, bool e57_merged) {
  if (!session_) {
    ReportError("nothing to export", "open a project and register it first");
    return;
  }
  const Project& project = session_->project();
  const bool cloud =
      !(EndsWithI(path, ".json") || EndsWithI(path, ".csv") || EndsWithI(path, ".html") || EndsWithI(path, ".htm"));
  if (EndsWithI(path, ".csv")) {
    DoExport(path, false, e57_merged);
    return;
  }
  std::vector<std::string> stale;
  for (size_t i = 0; i < project.stations.size() && i < derivation_.stations.size(); ++i)
    if (derivation_.stations[i].status == "stale")
      stale.push_back(project.stations[i].id + " (" + derivation_.stations[i].reason + ")");
  const std::vector<std::string> left = LeftOut(project, derivation_, false);
  std::vector<std::string> unregistered;
  for (const auto& l : left)
    if (l.find(" (stale") == std::string::npos) unregistered.push_back(l);
  if (stale.empty() && unregistered.empty()) {
    DoExport(path, false, e57_merged);
    return;
  }
  const std::string what = cloud ? "the merged cloud " + path : path;
  std::string text;
  if (!unregistered.empty()) text += "Writing " + what + " leaves out " + Join(unregistered, "; ") + ".";
  if (!stale.empty()) {
    text += std::string(text.empty() ? "" : "\n") +
            "Stale (their poses rest on a link that no longer holds): " + Join(stale, "; ") + ".";
    Ask({text, {"Leave stale stations out", "Include stale stations", "Cancel"}, [this, path, e57_merged](int k) {
           if (k == 2) {
             model_.Info("export of " + path + " cancelled");
             return;
           }
           DoExport(path, k == 1, e57_merged);
         }});
  } else {
    Ask({text, {"Export the others", "Cancel"}, [this, path, e57_merged](int k) {
           if (k == 1) {
             model_.Info("export of " + path + " cancelled");
             return;
           }
           DoExport(path, false, e57_merged);
         }});
  }
}

void Controller::DoExport(const std::string& path, bool include_stale, bool e57_merged) {
  try {
    ProjectResult result = ResultInEffect(session_->project(), links_, derivation_, include_stale);
    // As `stationreg register --json` writes it: the options in force (every one, by its dotted name) and,
    // after Find pairs, every candidate with its verdict.
    result.options = options_;
    result.candidates = candidates_;
    if (EndsWithI(path, ".json")) {
      WriteResultJson(path, result);
    } else if (EndsWithI(path, ".csv")) {
      WriteMatchesCsv(path, result);
    } else if (EndsWithI(path, ".html") || EndsWithI(path, ".htm")) {
      if (job_.running()) throw InputError("wait for '" + job_.name + "' before writing the report");
      WriteReport(path, *session_, result, options_);
    } else if (EndsWithI(path, ".e57")) {
      // The registered job as E57: one scan per station with its pose, and the photos (formats.md).
      const Project project =
          ProjectForSaving(session_->project(), session_->project().path.empty()
                                                    ? (fs::current_path() / "untitled.stationreg.json").string()
                                                    : session_->project().path);
      E57ExportOptions eo;
      eo.merged = e57_merged;
      StartJob(JobKind::kExport, "export " + path,
               [this, project, result, path, eo](JobControl& job) -> std::function<void()> {
                 auto stats = std::make_shared<E57ExportStats>(ExportE57(project, result, path, eo, &job));
                 return [this, stats, path]() {
                   model_.Info(Fmt("exported %zu scans, %zu points and %zu images to %s", stats->scans_written,
                                   stats->points_written, stats->images_written, path.c_str()));
                   for (const auto& s : stats->skipped) model_.Log(LogEntry::Level::kWarning, "  left out: " + s);
                   for (const auto& n : stats->notes) model_.Info("  " + n);
                 };
               });
      return;
    } else {
      MergedFormatFor(path);  // an unknown extension is an InputError before any work starts
      const Project project =
          ProjectForSaving(session_->project(), session_->project().path.empty()
                                                    ? (fs::current_path() / "untitled.stationreg.json").string()
                                                    : session_->project().path);
      StartJob(JobKind::kExport, "export " + path,
               [this, project, result, path](JobControl& job) -> std::function<void()> {
                 auto stats = std::make_shared<ExportStats>(ExportMergedCloud(project, result, path, {}, &job));
                 return [this, stats, path]() {
                   model_.Info(Fmt("exported %zu points to %s", stats->points_written, path.c_str()));
                   for (const auto& m : stats->matrix_files) model_.Info("  transform " + m);
                   for (const auto& s : stats->skipped) model_.Log(LogEntry::Level::kWarning, "  left out: " + s);
                 };
               });
      return;
    }
    model_.Info("exported " + path);
  } catch (const std::exception& e) {
    ReportError(e.what(), "choose a folder you can write to");
  }
}

}  // namespace stationreg::ui
