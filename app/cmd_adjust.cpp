// stationreg adjust: the project result from a job folder's pair results (loop check, global adjustment).
#include <iostream>

#include "app/command.h"
#include "app/job_args.h"
#include "core/common/paths.h"
#include "core/io/project_io.h"
#include "core/pipeline/jobs.h"

namespace stationreg::app {
namespace {

std::string Usage() { return "adjust PROJECT DIR --json RESULT" + JobOptionsUsage() + " [--quiet]"; }

int Run(const std::vector<std::string>& a) {
  std::vector<std::string> options = JobOptionNames();
  options.push_back("json");
  std::vector<std::string> flags = JobFlagNames();
  flags.push_back("quiet");
  Args args(a, flags, options);
  args.ExpectPositional(2, 2, Usage());
  if (!args.Has("json")) throw InputError("adjust needs --json RESULT (usage: stationreg " + Usage() + ")");
  const Project project = LoadJobProject(args, args.positional()[0]);
  const PipelineOptions o = JobPipelineOptions(args, project);
  CheckOutputs(ProjectInputFiles(project), {{args.Get("json"), "--json"}});  // before the work
  // With automatic pairs, the later rounds' pairs (from the poses the links composed, and between the groups they
  // leave apart, scored from the cached station summaries) are registered here, with the preparation cache (their
  // pair files go to its pairs/ and are taken from there next time).
  Session session(project);
  UseJobCache(args, session);
  const ProjectResult result = AdjustFromFolder(project, args.positional()[1], o, JobCacheDir(args, project), &session);
  WriteResultJson(args.Get("json"), result);
  if (!args.Flag("quiet")) {
    int ok = 0;
    for (const PairResult& p : result.pairs) ok += p.ok;
    std::cout << args.Get("json") << ": " << ok << " of " << result.pairs.size() << " pairs ok, " << result.loops.size()
              << " loops\n";
    for (const auto& [id, s] : result.stations)
      if (s.status == StationStatus::kUnregistered) std::cout << id << ": unregistered: " << s.reason << "\n";
  }
  return result.AllOk() ? kExitOk : kExitPairFailed;
}

CommandRegistrar reg(
    {"adjust", Usage(),
     "read a job folder's pair results (DIR/pairs/, then the preparation cache's pairs/), register the later "
     "rounds of automatic pairs (from the composed poses, between groups of linked stations), check the loops, adjust the poses and write the result JSON "
     "(the same result as register)",
     &Run});

}  // namespace
}  // namespace stationreg::app
