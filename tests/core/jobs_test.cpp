// Scale-out jobs and automatic pairs: plan, prepare each station, register each pair in its own
// session (as separate processes would), adjust from the folder: the same result as one run.
// Automatic pairs on a site listed in shuffled order find the overlapping pairs and register every
// station; a station from another site joins nothing, is named with its best candidate and why it
// failed, and never gets a link.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "core/common/error.h"
#include "core/io/project_io.h"
#include "core/pipeline/jobs.h"
#include "core/pipeline/pipeline.h"
#include "core/pipeline/station_cache.h"
#include "core/sim/simulator.h"
#include "tests/test_support.h"

namespace stationreg {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

std::string Timeless(const ProjectResult& r) {
  json j = json::parse(ResultToJson(r));
  for (auto& p : j["pairs"]) p.erase("seconds");
  return j.dump(1);
}

sim::SimulationOptions SmallSite(int stations, uint64_t seed) {
  sim::SimulationOptions o;
  o.stations = stations;
  o.seed = seed;
  o.points_per_station = 120000;
  o.photos = 3;
  o.width = 480;
  o.height = 360;
  return o;
}

// Runs the project as the separate jobs would: every step in a session of its own, sharing only the
// cache folder and the job folder.
ProjectResult RunAsJobs(const Project& project, const std::string& cache_dir, const std::string& job_dir,
                        const PipelineOptions& o = {}) {
  JobPlan plan;
  {
    Session s(project);
    s.UseCache(std::make_shared<StationCache>(cache_dir));
    plan = PlanProject(s, o);
    WritePlan(job_dir, plan);
  }
  for (const std::string& id : ReadPlan(job_dir).stations) {
    Session s(project);
    s.UseCache(std::make_shared<StationCache>(cache_dir));
    PrepareForProject(s, s.project().FindStation(id), o);
  }
  for (const PairCandidate& c : ReadPlan(job_dir).pairs) {
    Session s(project);
    auto cache = std::make_shared<StationCache>(cache_dir);
    s.UseCache(cache);
    PrepareForProject(s, s.project().FindStation(c.target), o);
    PrepareForProject(s, s.project().FindStation(c.source), o);
    EXPECT_EQ(cache->stats().misses, 0) << "pair " << c.target << "-" << c.source << " prepared a station again";
    const PairResult r = s.RegisterPair(c.target, c.source, o);
    WritePairFile(PairFilePath(job_dir, c.target, c.source), r, PairInputsDigest(project, c.target, c.source, o));
  }
  // adjust registers the second round of automatic pairs in its own session, as the command does.
  Session s(project);
  s.UseCache(std::make_shared<StationCache>(cache_dir));
  return AdjustFromFolder(project, job_dir, o, "", &s);
}

// World poses against the ground truth, in the reference's frame.
void ExpectNearTruth(const Project& p, const ProjectResult& r, double max_deg, double max_m) {
  const int ref = p.FindStation(r.reference);
  ASSERT_GE(ref, 0);
  const Mat4 gt_ref = *p.stations[ref].ground_truth_world_from_station;
  for (const Station& st : p.stations) {
    const StationResult& sr = r.stations.at(st.id);
    ASSERT_TRUE(sr.world_from_station) << st.id << ": " << ToString(sr.status) << " " << sr.reason;
    const PoseError e =
        ComparePoses(*sr.world_from_station, InverseRigid(gt_ref) * *st.ground_truth_world_from_station);
    EXPECT_LT(e.rotation_error_deg, max_deg) << st.id;
    EXPECT_LT(e.translation_error_m, max_m) << st.id;
  }
}

class JobsTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = test::ScratchDir("jobs");
    project_ = sim::WriteSimulatedProject(SmallSite(4, 7), dir_ + "/site");
    other_ = sim::WriteSimulatedProject(SmallSite(1, 99), dir_ + "/other");
  }
  // The site's stations in shuffled order, pairs automatic.
  static Project Shuffled() {
    Project p = LoadProject(project_);
    std::vector<Station> s = p.stations;
    p.stations = {s[2], s[0], s[3], s[1]};
    p.pairs.clear();
    p.auto_pairs = true;
    p.reference.clear();
    return p;
  }
  // Shuffled(), with the other site's first station, "Stranger", third (its files by absolute path).
  static Project ShuffledWithAStranger() {
    Project p = Shuffled();
    const Project other = LoadProject(other_);
    Station stranger = other.stations[0];
    stranger.id = "Stranger";
    stranger.source.path = other.Resolve(stranger.source.path);
    for (StationImage& im : stranger.images) im.path = other.Resolve(im.path);
    stranger.ground_truth_world_from_station.reset();
    p.stations.insert(p.stations.begin() + 2, stranger);
    return p;
  }
  static std::string dir_, project_, other_;
};
std::string JobsTest::dir_, JobsTest::project_, JobsTest::other_;

TEST_F(JobsTest, FolderJobsGiveTheSameResultAsOneRun) {
  const Project p = LoadProject(project_);
  Session one(p);
  const ProjectResult expected = one.RegisterProject({});
  ASSERT_TRUE(expected.AllOk());
  const ProjectResult jobs = RunAsJobs(p, dir_ + "/cache1", dir_ + "/jobs1");
  EXPECT_EQ(Timeless(jobs), Timeless(expected));
  // The plan's files: one station a line, one tab-separated pair a line.
  std::ifstream pairs(dir_ + "/jobs1/pairs.txt");
  std::string line;
  int n = 0;
  while (std::getline(pairs, line)) {
    ++n;
    EXPECT_NE(line.find('\t'), std::string::npos) << line;
  }
  EXPECT_EQ(n, static_cast<int>(expected.pairs.size()));
}

TEST_F(JobsTest, AMissingOrStalePairFileFailsThatPairNamingTheFile) {
  const Project p = LoadProject(project_);
  const std::string jobs = dir_ + "/jobs2";
  const ProjectResult full = RunAsJobs(p, dir_ + "/cache2", jobs);
  ASSERT_TRUE(full.AllOk());
  const JobPlan plan = ReadPlan(jobs);
  ASSERT_GE(plan.pairs.size(), 2u);
  const std::string missing = PairFilePath(jobs, plan.pairs[0].target, plan.pairs[0].source);
  fs::remove(missing);
  // The second pair's file recorded other inputs (as after a station's file changed).
  const std::string stale = PairFilePath(jobs, plan.pairs[1].target, plan.pairs[1].source);
  const PairResult kept = ReadPairFile(stale, plan.pairs[1].target, plan.pairs[1].source);
  WritePairFile(stale, kept, "0123456789abcdef");
  const ProjectResult r = AdjustFromFolder(p, jobs, {});
  ASSERT_EQ(r.pairs.size(), plan.pairs.size());
  EXPECT_FALSE(r.pairs[0].ok);
  EXPECT_NE(r.pairs[0].reason.find(missing), std::string::npos) << r.pairs[0].reason;
  EXPECT_FALSE(r.pairs[1].ok);
  EXPECT_NE(r.pairs[1].reason.find("other station files or options"), std::string::npos) << r.pairs[1].reason;
  EXPECT_FALSE(r.AllOk());
  // A plan of another project is refused, naming the plan.
  Project other = LoadProject(other_);
  other.stations[0].id = "X1";
  other.reference.clear();
  try {
    AdjustFromFolder(other, jobs, {});
    ADD_FAILURE() << "a plan of another project was accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("plan.json"), std::string::npos) << e.what();
  }
  // A folder without a plan.
  EXPECT_THROW(ReadPlan(dir_ + "/no_such_folder"), InputError);
}

TEST_F(JobsTest, AutomaticPairsRegisterAShuffledSiteAndTheJobsAgree) {
  const Project p = Shuffled();
  Session s(p);
  const ProjectResult r = s.RegisterProject({});
  ASSERT_FALSE(r.candidates.empty());
  EXPECT_EQ(r.reference, "S3");  // the first station listed
  int accepted = 0;
  for (const CandidateResult& c : r.candidates) {
    EXPECT_FALSE(c.candidate.cues.empty()) << c.candidate.target << "-" << c.candidate.source;
    accepted += c.accepted;
    if (!c.accepted) EXPECT_FALSE(c.reason.empty());
  }
  EXPECT_EQ(accepted, static_cast<int>(r.pairs.size()));
  // Consecutive stations of the site overlap: each such pair is a candidate and accepted.
  for (const auto& [a, b] :
       std::vector<std::pair<std::string, std::string>>{{"S1", "S2"}, {"S2", "S3"}, {"S3", "S4"}}) {
    bool found = false;
    for (const PairResult& pr : r.pairs)
      found |= (pr.target == a && pr.source == b) || (pr.target == b && pr.source == a);
    EXPECT_TRUE(found) << a << "-" << b << " not linked";
  }
  // More links than a chain: the graph has loops, and the adjustment used them.
  EXPECT_GT(r.pairs.size(), 3u);
  EXPECT_FALSE(r.loops.empty());
  EXPECT_TRUE(r.AllOk());
  ExpectNearTruth(p, r, 0.05, 0.01);
  // Candidates round-trip through the result JSON.
  const std::string json_path = dir_ + "/auto.json";
  WriteResultJson(json_path, r);
  const ProjectResult back = ReadResultJson(json_path);
  ASSERT_EQ(back.candidates.size(), r.candidates.size());
  for (size_t k = 0; k < r.candidates.size(); ++k) {
    EXPECT_EQ(back.candidates[k].candidate.target, r.candidates[k].candidate.target);
    EXPECT_EQ(back.candidates[k].accepted, r.candidates[k].accepted);
    EXPECT_EQ(back.candidates[k].candidate.cues, r.candidates[k].candidate.cues);
  }
  // The same through the jobs.
  EXPECT_EQ(Timeless(RunAsJobs(p, dir_ + "/cache3", dir_ + "/jobs3")), Timeless(r));
}

// With one photo candidate a station and no plane cue, the first round tries only a few pairs; the poses its
// links compose propose the others that lie within reach, each registered from the composed relative pose
// (coarse "composed") and as right as any pair; they are listed after the first round's candidates with round
// 2 and their start, round-trip through the result JSON, and the jobs (adjust running the second round) agree.
TEST_F(JobsTest, TheSecondRoundRegistersThePairsTheComposedPosesPutTogetherAndTheJobsAgree) {
  const Project p = Shuffled();
  PipelineOptions o;
  o.auto_pairs.photo_candidates = 1;
  o.auto_pairs.plane_candidates = 0;
  Session s(p);
  const ProjectResult r = s.RegisterProject(o);
  int first = 0, second = 0, second_ok = 0;
  for (const CandidateResult& c : r.candidates) {
    if (c.candidate.round == 1) {
      EXPECT_EQ(second, 0) << "the first round's candidates come first";
      EXPECT_FALSE(c.candidate.start);
      ++first;
      continue;
    }
    ASSERT_EQ(c.candidate.round, 2);
    ++second;
    second_ok += c.accepted;
    ASSERT_TRUE(c.candidate.start) << c.candidate.target << "-" << c.candidate.source;
    ASSERT_EQ(c.candidate.cues.size(), 1u);
    EXPECT_EQ(c.candidate.cues[0].rfind("composed poses ", 0), 0u) << c.candidate.cues[0];
    for (const CandidateResult& d : r.candidates)
      if (d.candidate.round == 1)
        EXPECT_FALSE(d.candidate.target == c.candidate.target && d.candidate.source == c.candidate.source);
  }
  ASSERT_GT(first, 0);
  EXPECT_GT(second, 0);
  EXPECT_GT(second_ok, 0);
  // No false link: every accepted pair within the loop check's fixed limits of the ground truth (the stations
  // themselves within 0.05 deg and 1 cm below).
  for (const PairResult& pr : r.pairs) {
    ASSERT_TRUE(pr.evaluation) << pr.target << "-" << pr.source;
    EXPECT_LT(pr.evaluation->rotation_error_deg, o.pose_graph.max_rotation_deg) << pr.target << "-" << pr.source;
    EXPECT_LT(pr.evaluation->translation_error_m, o.pose_graph.max_translation_m) << pr.target << "-" << pr.source;
  }
  int composed = 0;
  for (const PairResult& pr : r.pairs) composed += pr.coarse_method == CoarseMethod::kComposed;
  EXPECT_EQ(composed, second_ok);
  ExpectNearTruth(p, r, 0.05, 0.01);
  const std::string json_path = dir_ + "/second_round.json";
  WriteResultJson(json_path, r);
  const ProjectResult back = ReadResultJson(json_path);
  ASSERT_EQ(back.candidates.size(), r.candidates.size());
  for (size_t k = 0; k < r.candidates.size(); ++k) {
    EXPECT_EQ(back.candidates[k].candidate.round, r.candidates[k].candidate.round);
    ASSERT_EQ(bool(back.candidates[k].candidate.start), bool(r.candidates[k].candidate.start));
    if (r.candidates[k].candidate.start)
      EXPECT_LT((*back.candidates[k].candidate.start - *r.candidates[k].candidate.start).norm(), 1e-9);
  }
  EXPECT_EQ(Timeless(RunAsJobs(p, dir_ + "/cache5", dir_ + "/jobs5", o)), Timeless(r));
  EXPECT_EQ(static_cast<int>(ReadPlan(dir_ + "/jobs5").pairs.size()), first);
}

TEST_F(JobsTest, AStationOfAnotherSiteJoinsNothingAndIsNamedWithItsBestCandidate) {
  Project p = ShuffledWithAStranger();
  Session s(p);
  const ProjectResult r = s.RegisterProject({});
  const StationResult& sr = r.stations.at("Stranger");
  EXPECT_EQ(sr.status, StationStatus::kUnregistered);
  EXPECT_FALSE(sr.world_from_station);
  EXPECT_NE(sr.reason.find("joins no other station"), std::string::npos) << sr.reason;
  EXPECT_NE(sr.reason.find("the best, with"), std::string::npos) << sr.reason;
  for (const PairResult& pr : r.pairs) {
    EXPECT_NE(pr.target, "Stranger");
    EXPECT_NE(pr.source, "Stranger");
  }
  // The site's own stations are registered as without it.
  for (const std::string id : {"S1", "S2", "S3", "S4"})
    EXPECT_EQ(r.stations.at(id).status == StationStatus::kUnregistered, false) << id;
}

// The third round: with one photo candidate a station and no plane cue, the first round tries a station of another
// site with one of the site's stations only; between the groups the links leave apart (that station alone among
// them) the cues' scores propose the untried pairs, each with round 3 and a group cue, after the earlier rounds'
// candidates. None of them links the stranger (its pairs fail as any pair between two sites), the site's stations
// are registered as right as ever, and the jobs (adjust running the later rounds from the cached summaries) agree.
TEST_F(JobsTest, TheThirdRoundProposesPairsBetweenGroupsAndTheJobsAgree) {
  Project p = ShuffledWithAStranger();
  PipelineOptions o;
  o.auto_pairs.photo_candidates = 1;
  o.auto_pairs.plane_candidates = 0;
  Session s(p);
  const ProjectResult r = s.RegisterProject(o);
  int third = 0, last_round = 1;
  for (const CandidateResult& c : r.candidates) {
    EXPECT_GE(c.candidate.round, last_round) << "the rounds' candidates in turn";
    last_round = c.candidate.round;
    if (c.candidate.round != 3) continue;
    ++third;
    EXPECT_FALSE(c.candidate.start);
    ASSERT_FALSE(c.candidate.cues.empty());
    for (const std::string& cue : c.candidate.cues) EXPECT_EQ(cue.rfind("group ", 0), 0u) << cue;
    for (const CandidateResult& d : r.candidates)
      if (d.candidate.round != 3)
        EXPECT_FALSE(d.candidate.target == c.candidate.target && d.candidate.source == c.candidate.source);
  }
  EXPECT_GT(third, 0);
  for (const PairResult& pr : r.pairs) {
    EXPECT_NE(pr.target, "Stranger");
    EXPECT_NE(pr.source, "Stranger");
  }
  EXPECT_EQ(r.stations.at("Stranger").status, StationStatus::kUnregistered);
  for (const std::string id : {"S1", "S2", "S3", "S4"})
    EXPECT_NE(r.stations.at(id).status, StationStatus::kUnregistered) << id;
  // Rounds round-trip through the result JSON.
  const std::string json_path = dir_ + "/third_round.json";
  WriteResultJson(json_path, r);
  const ProjectResult back = ReadResultJson(json_path);
  ASSERT_EQ(back.candidates.size(), r.candidates.size());
  for (size_t k = 0; k < r.candidates.size(); ++k) {
    EXPECT_EQ(back.candidates[k].candidate.round, r.candidates[k].candidate.round);
    EXPECT_EQ(back.candidates[k].candidate.cues, r.candidates[k].candidate.cues);
  }
  EXPECT_EQ(Timeless(RunAsJobs(p, dir_ + "/cache6", dir_ + "/jobs6", o)), Timeless(r));
}

TEST_F(JobsTest, PlanningAfterThePrepareJobsLoadsNoStation) {
  const Project p = Shuffled();
  const std::string cache_dir = dir_ + "/cache-prepared";
  for (const Station& st : p.stations) {
    Session s(p);
    s.UseCache(std::make_shared<StationCache>(cache_dir));
    EXPECT_TRUE(PrepareStationJob(s, s.project().FindStation(st.id), {})) << st.id;
  }
  Session s(p);
  auto cache = std::make_shared<StationCache>(cache_dir);
  s.UseCache(cache);
  const JobPlan plan = PlanProject(s, {});
  EXPECT_FALSE(plan.pairs.empty());
  // Only the summaries were read: no part computed, one entry a station, and no station held.
  EXPECT_EQ(cache->stats().misses, 0);
  EXPECT_EQ(cache->stats().hits, static_cast<int>(p.stations.size()));
  for (size_t i = 0; i < p.stations.size(); ++i) EXPECT_FALSE(s.Data(static_cast<int>(i)).prepared) << i;
  // The same plan as planning from the stations themselves.
  Session fresh(p);
  const JobPlan direct = PlanProject(fresh, {});
  ASSERT_EQ(direct.pairs.size(), plan.pairs.size());
  for (size_t k = 0; k < plan.pairs.size(); ++k) {
    EXPECT_EQ(plan.pairs[k].target, direct.pairs[k].target);
    EXPECT_EQ(plan.pairs[k].source, direct.pairs[k].source);
    EXPECT_EQ(plan.pairs[k].cues, direct.pairs[k].cues);
  }
  // Explicit pairs need no summary: none written.
  Project chain = LoadProject(project_);
  Session c(chain);
  c.UseCache(std::make_shared<StationCache>(dir_ + "/cache-chain"));
  EXPECT_FALSE(PrepareStationJob(c, 0, {}));
}

// The third round's rule for links between groups, on pairs given as results (no registration): two groups,
// {L0, L1} and {L2, L3}, whose cross pairs L1-L2 and L0-L3 the cues propose. When both links agree they join the
// groups (a loop checks them); when one slides 20 m (as a repetitive facade can make a pair register), the loop
// check leaves one out, nothing tells which, and neither is taken; a single link joins the groups alone.
TEST(AssembleRounds, LinksBetweenGroupsThatDisagreeAreNotTaken) {
  Project p;
  p.auto_pairs = true;
  for (int i = 0; i < 4; ++i) {
    Station st;
    st.id = "L" + std::to_string(i);
    p.stations.push_back(st);
  }
  auto link = [](const std::string& t, const std::string& s, double dx) {
    PairResult r;
    r.target = t;
    r.source = s;
    r.ok = true;
    r.target_from_source(0, 3) = dx;
    return r;
  };
  JobPlan plan;
  plan.auto_pairs = true;
  for (const Station& st : p.stations) plan.stations.push_back(st.id);
  for (const auto& [t, s] : std::vector<std::pair<std::string, std::string>>{{"L0", "L1"}, {"L2", "L3"}}) {
    PairCandidate c;
    c.target = t;
    c.source = s;
    plan.pairs.push_back(c);
  }
  const std::vector<PairResult> first{link("L0", "L1", 10), link("L2", "L3", 10)};
  // Plane cues: L1 like L2, L0 like L3, nothing else alike between the groups.
  StationCues cues;
  cues.photos.resize(4);
  const std::vector<Eigen::Vector4d> layout{{1, 0, 0, 0}, {0, 1, 0, 0}, {0, 1, 1, 0}, {1, 0, 0, 1}};
  for (const Eigen::Vector4d& v : layout) cues.planes.push_back(v.normalized());
  auto run = [&](double l0_l3_dx, bool l0_l3_ok) {
    return AssembleRounds(
        p, {}, plan, first,
        [&](const JobPlan& round) {
          std::vector<PairResult> out;
          for (const PairCandidate& c : round.pairs) {
            EXPECT_EQ(c.round, 3);
            PairResult r = link(c.target, c.source, c.target == "L1" ? 10 : l0_l3_dx);
            if (c.target == "L0" && !l0_l3_ok) {
              r.ok = false;
              r.reason = "coarse step failed";
            }
            out.push_back(r);
          }
          return out;
        },
        [&]() { return cues; });
  };
  auto registered = [](const ProjectResult& r) {
    int n = 0;
    for (const auto& [id, s] : r.stations) n += s.status != StationStatus::kUnregistered;
    return n;
  };
  const ProjectResult agree = run(30, true);
  ASSERT_EQ(agree.candidates.size(), 4u);
  EXPECT_EQ(agree.candidates[2].candidate.target + agree.candidates[2].candidate.source, "L0L3");
  EXPECT_EQ(agree.candidates[3].candidate.target + agree.candidates[3].candidate.source, "L1L2");
  EXPECT_TRUE(agree.candidates[2].accepted);
  EXPECT_TRUE(agree.candidates[3].accepted);
  EXPECT_EQ(registered(agree), 4);
  const ProjectResult slide = run(50, true);
  ASSERT_EQ(slide.candidates.size(), 4u);
  for (int k : {2, 3}) {
    EXPECT_FALSE(slide.candidates[k].accepted);
    EXPECT_NE(slide.candidates[k].reason.find("the links between groups disagree"), std::string::npos)
        << slide.candidates[k].reason;
  }
  EXPECT_EQ(registered(slide), 2);
  const ProjectResult alone = run(30, false);
  EXPECT_FALSE(alone.candidates[2].accepted);
  EXPECT_TRUE(alone.candidates[3].accepted);
  EXPECT_EQ(registered(alone), 4);
}

TEST(AutoPairOptions, CheckRejectsBadValues) {
  AutoPairOptions o;
  EXPECT_NO_THROW(o.Check());
  o.photo_candidates = -1;
  EXPECT_THROW(o.Check(), InputError);
  o = {};
  o.photo_candidates = o.pose_candidates = o.plane_candidates = 0;
  EXPECT_THROW(o.Check(), InputError);
  o = {};
  o.vocabulary_words = 1;
  EXPECT_THROW(o.Check(), InputError);
}

}  // namespace
}  // namespace stationreg
