#pragma once
// A project's registration as separable jobs with files between them (plan, prepare each station,
// register each pair, adjust), so that they can run on many machines; Session::RegisterProject runs the
// same steps in one process and gives the same result.
//
// Job folder DIR (plan --out DIR, adjust PROJECT DIR):
//   DIR/plan.json            the plan: project, stations to prepare, pairs to register (with the cues
//                            that proposed them when the project's pairs are automatic)
//   DIR/stations.txt         the station ids, one a line (for job arrays)
//   DIR/pairs.txt            "TARGET<tab>SOURCE" a line
//   DIR/pairs/<name>.json    one pair's result (PairFilePath), a "stationreg-result" with that one pair
//                            and the digest of its inputs ("inputs", PairInputsDigest)
// The stations' preparation goes to the preparation cache (station_cache.h).
#include <functional>
#include <string>
#include <vector>

#include "core/pipeline/auto_pairs.h"
#include "core/pipeline/pipeline.h"

namespace stationreg {

struct JobPlan {
  std::string project;                // the project file
  bool auto_pairs = false;            // pairs proposed by FindCandidatePairs (then each carries its cues)
  std::vector<std::string> stations;  // to prepare, in project order
  std::vector<PairCandidate> pairs;   // to register
  // Automatic pairs: each station's scanner origin and measured range (StationSummary's; project order),
  // what the second round's candidates need of it. Empty: no second round.
  std::vector<Eigen::Vector3d> origins;
  std::vector<double> ranges_m;
};

// Prepares what registering the project's pairs with `options` needs of station `index` (the same
// work Session::RegisterProject does for it).
void PrepareForProject(Session& session, int index, const PipelineOptions& options, JobControl* job = nullptr);

// The `prepare` job: PrepareForProject, and with automatic pairs and a cache also the station's summary
// entry (what PlanSummary reads), so that planning after the preparation jobs loads no station again.
// Returns whether the summary entry is in the cache afterwards (false without automatic pairs or cache).
bool PrepareStationJob(Session& session, int index, const PipelineOptions& options, JobControl* job = nullptr);

// `options` with the inner loops' threads set for `tasks` tasks running side by side on options.threads.
PipelineOptions InnerThreadOptions(const PipelineOptions& options, int tasks);

// What the candidate search needs of station `index`: from the cache's summary entry when it was made from
// the same inputs and options, else the station is prepared and summarised (and the summary stored); with a
// cache the station is then released (Session::ReleaseStation), so planning holds summaries, not clouds.
StationSummary PlanSummary(Session& session, int index, const PipelineOptions& options, JobControl* job = nullptr);

// The plan. Explicit pairs (or the file-order chain) are listed as they are; automatic pairs need every
// station's summary first (PlanSummary, stations side by side on options.threads). Throws InputError naming
// the project and the problem (unknown reference or pair station, ...).
JobPlan PlanProject(Session& session, const PipelineOptions& options, JobControl* job = nullptr);

// The project result from the registered pairs (`results[k]` for plan.pairs[k]): with explicit pairs
// they are the result's pairs; with automatic pairs the accepted ones are, and every candidate is
// listed under `candidates`; then ComposeStations, and stations that join nothing are named with
// their best candidate and why it failed.
ProjectResult AssembleProject(const Project& project, const PipelineOptions& options, const JobPlan& plan,
                              std::vector<PairResult> results);

// The second round of automatic pairs (auto_pairs.h FindComposedCandidates): `first` is AssembleProject of
// `plan` (the first round); the candidates its composed poses propose that the plan did not try, each with
// round 2 and its start. Every group of stations the ok links join proposes within itself: the reference's
// group from `first`'s poses, each other group composed in the frame of its earliest station
// (ComposeStationsFrom). None without automatic pairs, without the plan's origins and ranges, or with
// auto_pairs.composed_candidates 0.
std::vector<PairCandidate> ComposedRoundPairs(const Project& project, const PipelineOptions& options,
                                              const JobPlan& plan, const ProjectResult& first);

// The cues' vectors of every station (auto_pairs.h ComputeStationCues) from their summaries (PlanSummary,
// stations side by side on options.threads): with a cache, the summary entries the plan read or wrote, so that
// the third round scores pairs as the plan did without a score in the plan file.
StationCues PlanCues(Session& session, const PipelineOptions& options, JobControl* job = nullptr);

// The third round of automatic pairs (auto_pairs.h FindGroupCandidates): `current` is AssembleProject of `plan`
// (the rounds so far); the groups are those of the stations its ok links join (a station no ok link joins is a
// group of its own), each proposing its best pairs to the others by `cues` that the plan did not try, each with
// round 3. None without automatic pairs, with one group only, or with auto_pairs.group_candidates 0.
std::vector<PairCandidate> GroupRoundPairs(const Project& project, const PipelineOptions& options, const JobPlan& plan,
                                           const ProjectResult& current, const StationCues& cues);

// Every round: the first round's results (`results[k]` for plan.pairs[k]) assembled; the second round's
// candidates (ComposedRoundPairs) registered by `register_pairs` (their results in the same order); with
// `cues` (called only when the third round has groups to join), the third round's (GroupRoundPairs) and, when
// its links joined groups, the poses they compose propose again (ComposedRoundPairs, round 4). The project
// result of every candidate of every round (AssembleProject of the plan with each round's pairs appended in
// turn).
using RegisterPairs = std::function<std::vector<PairResult>(const JobPlan& second_round)>;
using CuesOfStations = std::function<StationCues()>;
ProjectResult AssembleRounds(const Project& project, const PipelineOptions& options, const JobPlan& plan,
                             std::vector<PairResult> results, const RegisterPairs& register_pairs,
                             const CuesOfStations& cues = {});

// Files of the job folder. WritePlan writes plan.json, stations.txt and pairs.txt; WriteStationList
// stations.txt alone (the stations to prepare before automatic pairs can be planned).
void WritePlan(const std::string& dir, const JobPlan& plan);
void WriteStationList(const std::string& dir, const std::vector<std::string>& stations);
JobPlan ReadPlan(const std::string& dir);  // InputError naming the file when missing or malformed
std::string PairFilePath(const std::string& dir, const std::string& target, const std::string& source);
// What a pair's result was computed from: the two stations' input files and entries (their cache base
// keys) and the options that decide a pair (stage, coarse mode, SURF and plane options), as a digest.
// A pair file records it; adjust takes a pair file only when it matches the project as it is now.
// The options that decide a pair are all of PipelineOptions but the threads, the pose graph's and the
// candidate search's (options_table.h names); the stations' starting poses count for stage fine, their ground
// truth for the evaluation.
std::string PairInputsDigest(const Project& project, const std::string& target, const std::string& source,
                             const PipelineOptions& options);
// PairInputsDigest of every pair of the plan (each station's inputs computed once); a pair with a start (the
// second round) has that start in its digest too.
std::vector<std::string> PlanInputsDigests(const Project& project, const JobPlan& plan, const PipelineOptions& options);
void WritePairFile(const std::string& path, const PairResult& result, const std::string& inputs_digest = "");
// InputError naming the file when it is missing, malformed or for another pair. *inputs_digest (when
// given): the digest the file records ("" when none).
PairResult ReadPairFile(const std::string& path, const std::string& target, const std::string& source,
                        std::string* inputs_digest = nullptr);

// adjust: the plan of DIR (checked against the project), its pair files, AssembleProject. Each pair's
// file is looked for in DIR/pairs/, then in `fallback_dir`/pairs/ (where register-pair writes without
// --out: the preparation cache's folder) when given. A pair file that is missing, or that was computed
// from other inputs or options than the project's now, fails that pair with a reason naming the file
// (the job that should have written it). With automatic pairs the later rounds follow (AssembleRounds: the
// third round's cues from the session's summaries, PlanCues), their pairs registered by `session`
// (Session::RegisterPlanPairs: with the session's cache, a pair file there that matches is taken and the others
// are written there); without a session there is no later round.
ProjectResult AdjustFromFolder(const Project& project, const std::string& dir, const PipelineOptions& options,
                               const std::string& fallback_dir = "", Session* session = nullptr);

}  // namespace stationreg
