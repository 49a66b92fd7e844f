// stationreg prepare: one station's preparation (load, colour, features, planes) into the cache.
#include <iostream>

#include "app/command.h"
#include "app/job_args.h"
#include "core/pipeline/jobs.h"
#include "core/pipeline/station_cache.h"

namespace stationreg::app {
namespace {

std::string Usage() { return "prepare PROJECT STATION" + JobOptionsUsage() + " [--quiet]"; }

int Run(const std::vector<std::string>& a) {
  std::vector<std::string> flags = JobFlagNames();
  flags.push_back("quiet");
  Args args(a, flags, JobOptionNames());
  args.ExpectPositional(2, 2, Usage());
  if (args.Flag("no-cache"))
    throw InputError("prepare writes the preparation cache: --no-cache leaves it nothing to do");
  Session session(LoadJobProject(args, args.positional()[0]));
  const PipelineOptions o = JobPipelineOptions(args, session.project());
  UseJobCache(args, session);
  const std::string id = args.positional()[1];
  const int index = session.project().FindStation(id);
  if (index < 0) throw InputError(session.project().path + ": no station '" + id + "'");
  const bool summary = PrepareStationJob(session, index, o);
  StationCache& cache = *session.cache();
  if (cache.stats().written == 0 && cache.stats().hits == 0)
    throw InputError(cache.dir() + ": the preparation of station " + id + " could not be written to the cache");
  if (!args.Flag("quiet")) {
    std::cout << "station " << id << ": " << cache.stats().hits << " parts from " << cache.dir() << ", "
              << cache.stats().written << " written" << (summary ? " (with its summary for the pair search)" : "")
              << "\n";
  }
  return kExitOk;
}

CommandRegistrar reg({"prepare", Usage(),
                      "prepare one station (load, colour, SURF features, planes; with automatic pairs also its "
                      "summary for the pair search) into the preparation cache (--cache DIR, default PROJECT.cache)",
                      &Run});

}  // namespace
}  // namespace stationreg::app
