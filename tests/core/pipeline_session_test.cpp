#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include "core/common/error.h"
#include "core/io/cloud_io.h"
#include "core/io/project_io.h"
#include "core/pipeline/jobs.h"

#include "core/pipeline/pipeline.h"
#include "tests/test_support.h"

namespace stationreg {
namespace {

// A small box room (floor and four walls), 5 cm spacing.
Cloud Room() {
  Cloud c;
  for (float a = -3; a <= 3; a += 0.05f)
    for (float b = -2; b <= 2; b += 0.05f) c.positions.emplace_back(a, b, -1.5f);
  for (float a = -3; a <= 3; a += 0.05f)
    for (float z = -1.5f; z <= 1.0f; z += 0.05f) {
      c.positions.emplace_back(a, -2, z);
      c.positions.emplace_back(a, 2, z);
    }
  for (float b = -2; b <= 2; b += 0.05f)
    for (float z = -1.5f; z <= 1.0f; z += 0.05f) {
      c.positions.emplace_back(-3, b, z);
      c.positions.emplace_back(3, b, z);
    }
  return c;
}

Project TwoStations(const std::string& dir) {
  WritePly(dir + "/room.ply", Room());
  Project p;
  p.path = dir + "/p.stationreg.json";
  for (const char* id : {"A", "B"}) {
    Station s;
    s.id = id;
    s.source.path = "room.ply";
    p.stations.push_back(s);
  }
  return p;
}

TEST(Session, UnknownStationIsBadInput) {
  Session session(TwoStations(test::ScratchDir("session_unknown")));
  EXPECT_THROW(session.RegisterPair("A", "Z", PipelineOptions{}), InputError);
  EXPECT_THROW(session.RegisterPair("A", "A", PipelineOptions{}), InputError);
}

TEST(Session, StageFineWithoutStartingPoseFailsWithAReasonAndNoTransform) {
  Session session(TwoStations(test::ScratchDir("session_fine")));
  PipelineOptions o;
  o.stage = Stage::kFine;
  const PairResult r = session.RegisterPair("A", "B", o);
  EXPECT_FALSE(r.ok);
  EXPECT_NE(r.reason.find("world_from_station"), std::string::npos);
  EXPECT_TRUE(r.target_from_source.isIdentity());
}

TEST(Session, PhotosRequestedWithoutPhotosFailsSayingWhatToDo) {
  Session session(TwoStations(test::ScratchDir("session_photos")));
  PipelineOptions o;
  o.coarse_mode = CoarseMode::kPhotos;
  const PairResult r = session.RegisterPair("A", "B", o);
  EXPECT_FALSE(r.ok);
  EXPECT_NE(r.reason.find("register it by planes or geometry"), std::string::npos) << r.reason;
  EXPECT_EQ(r.reason.find("--"), std::string::npos) << "the reason fits the window as well as the command line";
}

TEST(Session, IdenticalStationsFromTheirStartingPosesRegisterWithFullOverlap) {
  Project p = TwoStations(test::ScratchDir("session_same"));
  p.stations[0].world_from_station = Mat4::Identity();
  p.stations[1].world_from_station = Mat4::Identity();
  Session session(std::move(p));
  PipelineOptions o;
  o.stage = Stage::kFine;
  const ProjectResult r = session.RegisterProject(o);
  ASSERT_EQ(r.pairs.size(), 1u);
  const PairResult& pr = r.pairs[0];
  ASSERT_TRUE(pr.ok) << pr.reason;
  EXPECT_EQ(pr.coarse_method, CoarseMethod::kGiven);
  EXPECT_LT((pr.target_from_source - Mat4::Identity()).norm(), 1e-3);
  EXPECT_GT(pr.overlap, 0.9);
  EXPECT_LT(pr.free_space_conflict, 0.01);
  EXPECT_EQ(r.stations.at("B").status, StationStatus::kRegistered);
  EXPECT_TRUE(r.AllOk());
}

TEST(Session, AnOperatorsPointPairsGiveTheCoarseEstimateAndTheFineStageRunsFromIt) {
  Session session(TwoStations(test::ScratchDir("session_manual")));
  // Three room corners picked in both stations, a couple of centimetres apart (clicks are not exact).
  ManualCoarse manual;
  manual.point_pairs = {{Vec3(-3, -2, -1.5), Vec3(-2.98, -2.01, -1.5)},
                        {Vec3(3, -2, -1.5), Vec3(3.02, -1.99, -1.49)},
                        {Vec3(3, 2, 1.0), Vec3(2.99, 2.02, 1.0)}};
  const PairResult r = session.RegisterPairFrom("A", "B", manual, PipelineOptions{});
  ASSERT_TRUE(r.ok) << r.reason;
  EXPECT_EQ(r.coarse_method, CoarseMethod::kManual);
  ASSERT_TRUE(r.fine_decision.has_value());
  EXPECT_TRUE(r.fine_decision->success);
  EXPECT_LT((r.target_from_source - Mat4::Identity()).norm(), 2e-3) << "the fine stage corrects the picks";
  bool explained = false;
  for (const PairStep& st : r.steps) explained = explained || st.step == "coarse: manual";
  EXPECT_TRUE(explained);
  // A given transform works the same way.
  ManualCoarse given;
  given.target_from_source = MakeRigid(Eigen::AngleAxisd(0.01, Vec3::UnitZ()).toRotationMatrix(), Vec3(0.02, 0, 0));
  const PairResult g = session.RegisterPairFrom("A", "B", given, PipelineOptions{});
  ASSERT_TRUE(g.ok) << g.reason;
  EXPECT_EQ(g.coarse_method, CoarseMethod::kManual);
}

// A listed pair's start (the project's pair entry, as the window saves a second-round link) takes the place of
// its coarse step wherever the pair is registered, is saved and read back with the project, and is part of the
// pair's inputs alike for `register-pair` and for `adjust`'s plan.
TEST(Session, AListedPairsStartTakesThePlaceOfItsCoarseStepAndTravelsWithTheProject) {
  const std::string dir = test::ScratchDir("session_pair_start");
  Project p = TwoStations(dir);
  p.pairs = {{"A", "B"}};
  const Project without = p;
  const Mat4 start = MakeRigid(Eigen::AngleAxisd(0.01, Vec3::UnitZ()).toRotationMatrix(), Vec3(0.03, -0.02, 0));
  p.pair_starts[{"A", "B"}] = start;

  SaveProject(p, dir + "/p.stationreg.json");
  const Project q = LoadProject(dir + "/p.stationreg.json");
  ASSERT_TRUE(q.PairStart("A", "B").has_value());
  EXPECT_LT((*q.PairStart("A", "B") - start).norm(), 1e-12);
  EXPECT_FALSE(q.PairStart("B", "A").has_value());
  EXPECT_NE(ProjectToJson(q).find("\"start\""), std::string::npos);
  EXPECT_EQ(ProjectToJson(without).find("\"start\""), std::string::npos)
      << "a pair without a start stays [target, source]";

  PipelineOptions o;
  o.threads = 2;
  {
    Session session{Project(q)};
    const PairResult r = session.RegisterPair("A", "B", o);
    ASSERT_TRUE(r.ok) << r.reason;
    EXPECT_EQ(r.coarse_method, CoarseMethod::kComposed);
    EXPECT_LT((r.target_from_source - Mat4::Identity()).norm(), 2e-3) << "the fine stage runs from the start";
    const ProjectResult all = session.RegisterProject(o);
    ASSERT_EQ(all.pairs.size(), 1u);
    EXPECT_EQ(all.pairs[0].coarse_method, CoarseMethod::kComposed);
    const JobPlan plan = PlanProject(session, o);
    ASSERT_EQ(plan.pairs.size(), 1u);
    EXPECT_EQ(PlanInputsDigests(q, plan, o)[0], PairInputsDigest(q, "A", "B", o));
  }
  Session plain{Project(without)};
  EXPECT_NE(plain.RegisterPair("A", "B", o).coarse_method, CoarseMethod::kComposed);
  EXPECT_NE(PairInputsDigest(without, "A", "B", o), PairInputsDigest(q, "A", "B", o));

  // A start that is no rigid transform is refused naming the pair entry.
  Project scaled = q;
  scaled.pair_starts[{"A", "B"}].topLeftCorner<3, 3>() *= 2;
  const std::string text = ProjectToJson(scaled);
  try {
    ParseProject(text, dir + "/bad.stationreg.json");
    ADD_FAILURE() << "a scaled start was accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("pairs[0].start"), std::string::npos) << e.what();
  }
}

TEST(Session, TooFewOrCollinearPointPairsAreBadInputNamingTheProblem) {
  Session session(TwoStations(test::ScratchDir("session_manual_bad")));
  ManualCoarse two;
  two.point_pairs = {{Vec3(0, 0, 0), Vec3(0, 0, 0)}, {Vec3(1, 0, 0), Vec3(1, 0, 0)}};
  try {
    session.RegisterPairFrom("A", "B", two, PipelineOptions{});
    ADD_FAILURE() << "two point pairs accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("at least three"), std::string::npos) << e.what();
  }
  ManualCoarse line;
  line.point_pairs = {{Vec3(0, 0, 0), Vec3(0, 0, 0)}, {Vec3(1, 0, 0), Vec3(1, 0, 0)}, {Vec3(2, 0, 0), Vec3(2, 0, 0)}};
  try {
    session.RegisterPairFrom("A", "B", line, PipelineOptions{});
    ADD_FAILURE() << "collinear point pairs accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("one line"), std::string::npos) << e.what();
  }
}

TEST(Session, BadOptionsAreRejected) {
  PipelineOptions o;
  o.min_overlap = 2;
  EXPECT_THROW(o.Check(), InputError);
  o = PipelineOptions{};
  o.threads = -1;
  EXPECT_THROW(o.Check(), InputError);
}

}  // namespace
}  // namespace stationreg
