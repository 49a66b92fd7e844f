// stationreg register: headless registration of all pairs of a project (formats.md).
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <memory>
#include <mutex>
#include <set>
#include <sstream>
#include <vector>

#include "app/command.h"
#include "app/job_args.h"
#include "core/common/error.h"
#include "core/io/project_io.h"
#include "core/pipeline/export.h"
#include "core/pipeline/options_table.h"
#include "core/pipeline/outputs.h"
#include "core/pipeline/pipeline.h"
#include "core/pipeline/report.h"
#include "core/pipeline/station_cache.h"

namespace stationreg::app {
namespace {

struct RegisterArgs {
  std::string project, json, matches_csv, out, report;
  JobArgs job;  // the options, pairs and cache (job_args.h)
  double voxel = 0.0;
  bool has_voxel = false, quiet = false, explain = false;
};

// Progress on stderr: a bar redrawn in place on a terminal, plain lines (one per step) otherwise.
class ProgressPrinter {
 public:
  explicit ProgressPrinter(bool quiet) : quiet_(quiet), tty_(::isatty(2) == 1) {}
  void operator()(double fraction, const std::string& stage) {
    if (quiet_) return;
    std::lock_guard<std::mutex> lock(mutex_);
    const int pct = static_cast<int>(std::floor(100 * std::clamp(fraction, 0.0, 1.0)));
    if (tty_) {
      const auto now = std::chrono::steady_clock::now();
      if (pct == last_pct_ && stage == last_stage_) return;
      if (now - last_draw_ < std::chrono::milliseconds(80) && pct < 100 && stage == last_stage_) return;
      last_draw_ = now;
      constexpr int kWidth = 30;
      const int filled = pct * kWidth / 100;
      std::string label = stage.size() > 45 ? stage.substr(0, 44) + "~" : stage;
      std::fprintf(stderr, "\r[%s%s] %3d%% %-45s", std::string(filled, '#').c_str(),
                   std::string(kWidth - filled, '.').c_str(), pct, label.c_str());
      std::fflush(stderr);
      drawn_ = true;
    } else {
      // One line per named step: the fractions within a step are not repeated.
      if (!seen_.insert(stage).second) return;
      std::fprintf(stderr, "[%3d%%] %s\n", pct, stage.c_str());
    }
    last_pct_ = pct;
    last_stage_ = stage;
  }
  void Finish() {
    std::lock_guard<std::mutex> lock(mutex_);
    if (tty_ && drawn_ && !quiet_) std::fprintf(stderr, "\n");
    drawn_ = false;
  }

 private:
  bool quiet_, tty_;
  bool drawn_ = false;
  std::mutex mutex_;
  int last_pct_ = -1;
  std::string last_stage_;
  std::set<std::string> seen_;
  std::chrono::steady_clock::time_point last_draw_{};
};

std::string Fixed(double v, int prec) {
  std::ostringstream os;
  os.setf(std::ios::fixed);
  os.precision(prec);
  os << v;
  return os.str();
}

int Run(const RegisterArgs& args) {
  const bool quiet = args.quiet;
  if (args.has_voxel && args.out.empty()) throw InputError("--voxel applies to --out, which is not given");
  if (!args.out.empty()) MergedFormatFor(args.out);  // a bad extension fails before the work

  const std::string project_path = args.project;
  Project project = LoadJobProject(args.job, project_path);
  const PipelineOptions options = JobPipelineOptions(args.job, project);
  ExportOptions export_options;
  export_options.voxel_m = args.voxel;
  export_options.texture = options.texture;
  export_options.Check();
  std::vector<FileRole> outputs = {{args.json, "--json"}, {args.matches_csv, "--matches-csv"}};
  if (!args.out.empty()) outputs = Join(outputs, MergedCloudOutputFiles(args.out, project, true));
  if (!args.report.empty()) outputs = Join(outputs, ReportOutputFiles(args.report));
  CheckOutputs(ProjectInputFiles(project), outputs);  // before the work, not after it

  ProgressPrinter printer(quiet);
  JobControl job([&](double f, const std::string& s) { printer(f, s); });
  Session session(std::move(project));
  UseJobCache(args.job, session);
  // A pair file keeps neither the photo matches nor the point-to-plane distances; the report reads the
  // stations' planes after the run.
  if (!args.report.empty() || !args.matches_csv.empty()) session.ReusePairResults(false);
  if (!args.report.empty()) session.ReleaseStations(false);
  const ProjectResult result = session.RegisterProject(options, &job);
  printer.Finish();

  if (!args.json.empty()) WriteResultJson(args.json, result);
  if (!args.matches_csv.empty()) WriteMatchesCsv(args.matches_csv, result);
  if (!args.report.empty()) WriteReport(args.report, session, result, options);
  if (!args.out.empty()) {
    const Project& p = session.project();
    std::vector<ExportStation> stations;
    for (size_t i = 0; i < p.stations.size(); ++i) {
      auto it = result.stations.find(p.stations[i].id);
      if (it == result.stations.end() || !it->second.world_from_station ||
          it->second.status == StationStatus::kUnregistered)
        continue;
      ExportStation e;
      e.index = static_cast<int>(i);
      e.id = p.stations[i].id;
      e.world_from_station = *it->second.world_from_station;
      // A station the run released (or never needed: its pairs came from the cache) is prepared again.
      const bool held = session.Data(e.index).prepared;
      if (!held) session.PrepareStationFor(e.index, options, false, false);
      e.origin = session.Data(e.index).origin;
      if (!held) session.ReleaseStation(e.index);
      stations.push_back(e);
    }
    if (stations.empty()) {
      std::cerr << "stationreg register: no station registered; " << args.out << " not written\n";
    } else {
      // Stations held by the session are handed over as they are; the others are prepared (from the cache)
      // for the moment they are written.
      StationCloudLoader loader = [&](int index, bool) {
        if (session.Data(index).prepared) return p.stations[index].cloud;
        session.PrepareStationFor(index, options, false, false);
        Cloud cloud = p.stations[index].cloud;
        session.ReleaseStation(index);
        return cloud;
      };
      JobControl export_job([&](double f, const std::string& s) { printer(f, s); });
      const ExportStats st = ExportStations(stations, loader, args.out, export_options, &export_job);
      printer.Finish();
      if (!quiet) {
        std::cerr << "merged cloud: " << args.out << " (" << st.points_written << " points from " << stations.size()
                  << " stations)\n";
      }
    }
  }

  if (quiet) {
    // Quiet drops progress and the summary, never the reason a pair failed.
    for (const PairResult& pr : result.pairs) {
      if (!pr.ok)
        std::cerr << "stationreg register: " << pr.target << " <- " << pr.source << " failed: " << pr.reason << "\n";
    }
    for (const auto& [id, s] : result.stations)
      if (s.status == StationStatus::kUnregistered)
        std::cerr << "stationreg register: " << id << " unregistered: " << s.reason << "\n";
  } else {
    if (!result.candidates.empty()) {
      int accepted = 0, second = 0, second_accepted = 0, third = 0, third_accepted = 0;
      for (const CandidateResult& c : result.candidates) {
        accepted += c.accepted;
        // Rounds 2 and 4 both come from composed poses.
        second += c.candidate.round == 2 || c.candidate.round == 4;
        second_accepted += (c.candidate.round == 2 || c.candidate.round == 4) && c.accepted;
        third += c.candidate.round == 3;
        third_accepted += c.candidate.round == 3 && c.accepted;
      }
      std::cout << "automatic pairs: " << result.candidates.size() << " candidates, " << accepted
                << " links accepted (from the composed poses: " << second << " candidates, " << second_accepted
                << " accepted; between groups of linked stations: " << third << " candidates, " << third_accepted
                << " accepted)\n";
      for (const CandidateResult& c : result.candidates) {
        if (c.accepted) continue;
        std::string cues;
        for (const std::string& q : c.candidate.cues) cues += (cues.empty() ? "" : ", ") + q;
        std::cout << "  candidate " << c.candidate.target << " <- " << c.candidate.source << " (" << cues
                  << ") rejected: " << c.reason << "\n";
      }
    }
    for (const PairResult& pr : result.pairs) {
      std::cout << pr.target << " <- " << pr.source << ": " << (pr.ok ? "ok" : "FAILED");
      if (pr.ok) {
        std::cout << " (" << ToString(pr.coarse_method);
        if (pr.FineOk() && pr.fine_decision->method == FineMethod::kPlanes)
          std::cout << " + planes, rmse " << Fixed(pr.fine->rmse_m * 1000, 1) << " mm";
        else if (pr.FineOk() && pr.icp)
          std::cout << " + " << ToString(pr.fine_decision->method) << ", rmse " << Fixed(pr.icp->rmse_m * 1000, 1)
                    << " mm";
        if (pr.free_space && !pr.free_space->changes.empty())
          std::cout << ", " << pr.free_space->changes.size() << " change(s) of the site";
        std::cout << ")";
        if (pr.evaluation) {
          std::cout << "; vs ground truth " << Fixed(pr.evaluation->rotation_error_deg, 3) << " deg, "
                    << Fixed(pr.evaluation->translation_error_m * 1000, 1) << " mm";
        }
        if (pr.adjustment) {
          std::cout << "; adjusted residual " << Fixed(pr.adjustment->rotation_deg, 3) << " deg, "
                    << Fixed(pr.adjustment->translation_m * 1000, 1) << " mm";
          if (pr.adjustment->sigmas >= 0) std::cout << " (" << Fixed(pr.adjustment->sigmas, 1) << " sigma)";
        }
      } else {
        std::cout << ": " << pr.reason;
      }
      std::cout << "\n";
      for (const std::string& n : pr.notes) std::cout << "    note: " << n << "\n";
    }
    for (const LoopResult& l : result.loops) {
      std::cout << "loop";
      for (const auto& s : l.stations) std::cout << " " << s;
      std::cout << ": closure " << Fixed(l.rotation_error_before_deg, 3) << " deg / "
                << Fixed(l.translation_error_before_m * 1000, 1) << " mm before, largest pair residual "
                << Fixed(l.rotation_error_after_deg, 3) << " deg / " << Fixed(l.translation_error_after_m * 1000, 1)
                << " mm after";
      if (!l.consistent)
        std::cout << " (INCONSISTENT: beyond " << Fixed(l.rotation_tolerance_deg, 3) << " deg / "
                  << Fixed(l.translation_tolerance_m * 1000, 1) << " mm, what its pairs predict)";
      std::cout << "\n";
    }
    if (StationCache* cache = session.cache()) {
      const int reused = cache->stats().pairs_reused, registered = cache->stats().pairs_registered;
      std::cout << "cache " << cache->dir() << ": " << reused << " of " << reused + registered
                << " pairs from earlier runs, " << cache->stats().hits << " station parts read, "
                << cache->stats().written << " written\n";
    }
    // The global adjustment in one line: links, loops, the largest closure before and residual after.
    {
      int links = 0, flagged = 0, inconsistent = 0;
      for (const PairResult& pr : result.pairs) {
        links += pr.ok || pr.flagged;
        flagged += pr.flagged;
      }
      double before_deg = 0, before_m = 0, after_deg = 0, after_m = 0;
      for (const LoopResult& l : result.loops) {
        inconsistent += !l.consistent;
        before_deg = std::max(before_deg, l.rotation_error_before_deg);
        before_m = std::max(before_m, l.translation_error_before_m);
        after_deg = std::max(after_deg, l.rotation_error_after_deg);
        after_m = std::max(after_m, l.translation_error_after_m);
      }
      int registered = 0;
      for (const auto& [id, s] : result.stations) registered += s.status != StationStatus::kUnregistered;
      std::cout << "pose graph: " << registered << " of " << result.stations.size() << " stations joined by " << links
                << " links, " << result.loops.size() << " loops";
      if (!result.loops.empty()) {
        std::cout << " (" << inconsistent << " inconsistent); largest loop closure " << Fixed(before_deg, 3)
                  << " deg / " << Fixed(before_m * 1000, 1) << " mm before, largest pair residual "
                  << Fixed(after_deg, 3) << " deg / " << Fixed(after_m * 1000, 1) << " mm after";
      }
      if (flagged) std::cout << "; " << flagged << " link" << (flagged == 1 ? "" : "s") << " flagged and left out";
      std::cout << "\n";
    }
    for (const auto& [id, s] : result.stations) {
      if (s.status == StationStatus::kUnregistered) std::cout << id << ": unregistered: " << s.reason << "\n";
    }
  }
  if (args.explain) {
    for (const PairResult& pr : result.pairs)
      for (const std::string& line : ExplainPair(pr)) std::cout << line << "\n";
  }
  return result.AllOk() ? kExitOk : kExitPairFailed;
}

Action Define(CLI::App& cmd) {
  auto a = std::make_shared<RegisterArgs>();
  cmd.add_option("PROJECT", a->project, "project file (*.stationreg.json)")->required();
  cmd.add_option("--json", a->json, "write the registration result (JSON) to FILE")->type_name("FILE");
  cmd.add_option("--matches-csv", a->matches_csv, "write the photo matches with their inlier flags to FILE")
      ->type_name("FILE");
  DeclareJobOptions(cmd, &a->job);
  cmd.add_option("--out", a->out, "write the merged colour cloud (.ply, .pcd, .xyz or .las)")->type_name("MERGED");
  cmd.add_option_function<double>(
         "--voxel",
         [a](double v) {
           a->voxel = v;
           a->has_voxel = true;
         },
         "merged cloud: one point per voxel of this size in metres (0: every point)")
      ->type_name("M")
      ->check(Finite());
  cmd.add_option("--report", a->report, "write the HTML registration report (and a CSV beside it)")->type_name("FILE");
  cmd.add_flag("--explain", a->explain,
               "print each pair's steps: every candidate considered, whether it was kept, and why");
  cmd.add_flag("--quiet", a->quiet, "no progress or summary (a failed pair's reason is still printed)");
  return [a] { return Run(*a); };
}

CommandRegistrar reg({"register",
                      "register all pairs of a project (coarse by photos, planes or geometry, fine by planes), "
                      "adjust loops, write the result JSON, matches, merged cloud and report",
                      &Define});

}  // namespace
}  // namespace stationreg::app
