#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <random>

#include "core/pipeline/pipeline.h"
#include "core/pipeline/pose_graph.h"

namespace stationreg {
namespace {

Mat4 Pose(double yaw_deg, double pitch_deg, const Vec3& t) {
  const Mat3 R = (Eigen::AngleAxisd(yaw_deg * M_PI / 180, Vec3::UnitZ()) *
                  Eigen::AngleAxisd(pitch_deg * M_PI / 180, Vec3::UnitY()))
                     .toRotationMatrix();
  return MakeRigid(R, t);
}

// World poses of four stations around a room.
std::vector<Mat4> TruePoses() {
  return {Mat4::Identity(), Pose(30, 1, {4, 0.5, 0.1}), Pose(75, -2, {5, 4, 0}), Pose(-40, 0.5, {0.5, 5, 0.2})};
}

PoseGraphEdge Edge(const std::vector<Mat4>& W, int t, int s, const Mat4& noise = Mat4::Identity()) {
  PoseGraphEdge e;
  e.target = t;
  e.source = s;
  e.target_from_source = InverseRigid(W[t]) * W[s] * noise;
  e.information.setIdentity();
  e.information.topLeftCorner<3, 3>() *= 1.0 / (0.005 * 0.005);
  e.information.bottomRightCorner<3, 3>() *= 1.0 / (0.001 * 0.001);
  return e;
}

Mat4 SmallNoise(std::mt19937& rng) {
  std::normal_distribution<double> n(0, 1);
  const Vec3 w(n(rng) * 0.0005, n(rng) * 0.0005, n(rng) * 0.0005);
  const Vec3 t(n(rng) * 0.002, n(rng) * 0.002, n(rng) * 0.002);
  return MakeRigid(Eigen::AngleAxisd(w.norm(), w.normalized()).toRotationMatrix(), t);
}

TEST(PoseGraph, ChainWithoutLoopsComposesThePairs) {
  const auto W = TruePoses();
  std::vector<PoseGraphEdge> edges{Edge(W, 0, 1), Edge(W, 1, 2), Edge(W, 2, 3)};
  const PoseGraphResult r = OptimizePoseGraph(4, 0, edges);
  ASSERT_TRUE(r.success) << r.reason;
  EXPECT_TRUE(r.loops.empty());
  for (int i = 0; i < 4; ++i) {
    ASSERT_TRUE(r.reached[i]);
    EXPECT_LT((r.world_from_node[i] - W[i]).norm(), 1e-9);
  }
}

TEST(PoseGraph, LoopErrorIsSpreadAndReportedBeforeAndAfter) {
  const auto W = TruePoses();
  std::mt19937 rng(3);
  std::vector<PoseGraphEdge> edges;
  for (auto [t, s] : std::vector<std::pair<int, int>>{{0, 1}, {1, 2}, {2, 3}, {3, 0}})
    edges.push_back(Edge(W, t, s, SmallNoise(rng)));
  const PoseGraphResult r = OptimizePoseGraph(4, 0, edges);
  ASSERT_TRUE(r.success) << r.reason;
  ASSERT_EQ(r.loops.size(), 1u);
  const PoseGraphLoop& loop = r.loops[0];
  EXPECT_EQ(loop.edges.size(), 4u);
  EXPECT_EQ(loop.nodes.size(), 4u);
  EXPECT_TRUE(loop.consistent);
  EXPECT_GT(loop.translation_error_before_m, 0.0);
  EXPECT_LT(loop.translation_error_after_m, loop.translation_error_before_m);
  for (bool x : r.edge_excluded) EXPECT_FALSE(x);
  for (int i = 0; i < 4; ++i) {
    EXPECT_LT((r.world_from_node[i].topRightCorner<3, 1>() - W[i].topRightCorner<3, 1>()).norm(), 0.02);
  }
}

TEST(PoseGraph, PairThatDisagreesWithTheRestIsFlaggedNotAveragedIn) {
  const auto W = TruePoses();
  std::mt19937 rng(5);
  std::vector<PoseGraphEdge> edges;
  const std::vector<std::pair<int, int>> pairs{{0, 1}, {1, 2}, {2, 3}, {3, 0}, {0, 2}, {1, 3}};
  for (auto [t, s] : pairs) edges.push_back(Edge(W, t, s, SmallNoise(rng)));
  // Pair 1-3 is wrong by 8 degrees and 40 cm.
  edges[5].target_from_source = edges[5].target_from_source * Pose(8, 0, {0.4, 0, 0});
  const PoseGraphResult r = OptimizePoseGraph(4, 0, edges);
  ASSERT_TRUE(r.success) << r.reason;
  ASSERT_EQ(r.edge_excluded.size(), 6u);
  for (int e = 0; e < 6; ++e) EXPECT_EQ(r.edge_excluded[e], e == 5) << "edge " << e;
  EXPECT_NE(r.edge_reason[5].find("disagrees"), std::string::npos);
  EXPECT_EQ(r.loops.size(), 3u);
  int inconsistent = 0;
  for (const auto& loop : r.loops) inconsistent += !loop.consistent;
  EXPECT_GE(inconsistent, 1);
  for (int i = 0; i < 4; ++i) {
    EXPECT_LT((r.world_from_node[i].topRightCorner<3, 1>() - W[i].topRightCorner<3, 1>()).norm(), 0.01)
        << "station " << i;
    EXPECT_LT(RotationAngleDeg(W[i].topLeftCorner<3, 3>().transpose() * r.world_from_node[i].topLeftCorner<3, 3>()),
              0.1);
  }
}

// A pair off by 0.3 deg and 31 mm is within the fixed limits (1 deg, 5 cm) but far beyond its own
// uncertainty (5 mm, 1 mrad): flagged. The same error in a pair that claims a deviation of 5 cm and 20 mrad is within
// its uncertainty: kept.
TEST(PoseGraph, APairIsFlaggedBeyondItsOwnUncertaintyNotOnlyBeyondTheFixedLimits) {
  const auto W = TruePoses();
  const std::vector<std::pair<int, int>> pairs{{0, 1}, {1, 2}, {2, 3}, {3, 0}, {0, 2}, {1, 3}};
  auto build = [&](double sigma_scale) {
    std::mt19937 rng(5);
    std::vector<PoseGraphEdge> edges;
    for (auto [t, s] : pairs) edges.push_back(Edge(W, t, s, SmallNoise(rng)));
    edges[5].target_from_source = edges[5].target_from_source * Pose(0.3, 0, {0.031, 0, 0});
    edges[5].information /= sigma_scale * sigma_scale;
    return edges;
  };
  {
    const PoseGraphResult r = OptimizePoseGraph(4, 0, build(1.0));
    ASSERT_TRUE(r.success) << r.reason;
    for (int e = 0; e < 6; ++e) EXPECT_EQ(r.edge_excluded[e], e == 5) << "edge " << e;
    EXPECT_NE(r.edge_reason[5].find("standard deviations of its own uncertainty"), std::string::npos)
        << r.edge_reason[5];
    EXPECT_GT(r.edge_sigmas[5], PoseGraphOptions{}.loop_sigmas);
    for (int e = 0; e < 5; ++e) EXPECT_LT(r.edge_sigmas[e], 3.0) << "edge " << e;
    // A loop's closure is checked against what its own pairs predict (here about 12 mm and 0.1 deg a
    // standard deviation, lever arms included), below the fixed limits' bound; a single loop cannot tell
    // which pair is wrong, the pair's own residual against all the loops can.
    for (const auto& loop : r.loops) {
      EXPECT_GT(loop.translation_tolerance_m, 0.0);
      EXPECT_LT(loop.translation_tolerance_m, 0.05 * std::sqrt(static_cast<double>(loop.edges.size())));
      EXPECT_GT(loop.rotation_tolerance_deg, 0.0);
      EXPECT_LT(loop.rotation_tolerance_deg, 1.0 * std::sqrt(static_cast<double>(loop.edges.size())));
    }
    for (int i = 0; i < 4; ++i)
      EXPECT_LT((r.world_from_node[i].topRightCorner<3, 1>() - W[i].topRightCorner<3, 1>()).norm(), 0.01) << i;
  }
  {
    const PoseGraphResult r = OptimizePoseGraph(4, 0, build(10.0));
    ASSERT_TRUE(r.success) << r.reason;
    for (int e = 0; e < 6; ++e) EXPECT_FALSE(r.edge_excluded[e]) << "edge " << e;
    EXPECT_LT(r.edge_sigmas[5], PoseGraphOptions{}.loop_sigmas);
  }
}

// The project's composition keeps each pair's residual under the adjustment: small for the pairs that
// agree, the size of the error for the pair flagged and left out; the result JSON carries it.
TEST(PoseGraph, EachPairsResidualAfterTheAdjustmentIsReported) {
  const auto W = TruePoses();
  std::mt19937 rng(5);
  Project project;
  for (int i = 0; i < 4; ++i) {
    Station st;
    st.id = "R" + std::to_string(i);
    project.stations.push_back(st);
  }
  ProjectResult result;
  const std::vector<std::pair<int, int>> pairs{{0, 1}, {1, 2}, {2, 3}, {3, 0}, {0, 2}, {1, 3}};
  for (auto [t, s] : pairs) {
    PairResult p;
    p.target = project.stations[t].id;
    p.source = project.stations[s].id;
    p.ok = true;
    p.target_from_source = Edge(W, t, s, SmallNoise(rng)).target_from_source;
    result.pairs.push_back(p);
  }
  result.pairs[5].target_from_source = result.pairs[5].target_from_source * Pose(8, 0, {0.4, 0, 0});
  ComposeStations(project, PipelineOptions{}, &result);
  for (int k = 0; k < 6; ++k) {
    ASSERT_TRUE(result.pairs[k].adjustment) << k;
    if (k == 5) {
      EXPECT_TRUE(result.pairs[k].flagged);
      EXPECT_GT(result.pairs[k].adjustment->rotation_deg, 5.0);
      EXPECT_GT(result.pairs[k].adjustment->translation_m, 0.2);
    } else {
      EXPECT_LT(result.pairs[k].adjustment->rotation_deg, 0.2) << k;
      EXPECT_LT(result.pairs[k].adjustment->translation_m, 0.02) << k;
    }
  }
  const ProjectResult back = ParseResultJson(ResultToJson(result), "result.json");
  ASSERT_EQ(back.pairs.size(), 6u);
  for (int k = 0; k < 6; ++k) {
    ASSERT_TRUE(back.pairs[k].adjustment);
    EXPECT_EQ(back.pairs[k].adjustment->rotation_deg, result.pairs[k].adjustment->rotation_deg);
    EXPECT_EQ(back.pairs[k].adjustment->translation_m, result.pairs[k].adjustment->translation_m);
    EXPECT_GE(result.pairs[k].adjustment->sigmas, 0.0);
    EXPECT_NEAR(back.pairs[k].adjustment->sigmas, result.pairs[k].adjustment->sigmas, 1e-6);  // written to 1e-6
  }
  // A pair that did not take part (failed) has none.
  result.pairs[0].ok = false;
  ComposeStations(project, PipelineOptions{}, &result);
  EXPECT_FALSE(result.pairs[0].adjustment);
}

// Automatic pairs with no reference named: the reference is the best-linked station of the largest group the
// links join, not the first station listed when that one joins only one other; a named reference, or a project
// with listed pairs, keeps its own.
TEST(PoseGraph, AutomaticPairsTakeTheReferenceFromTheLargestGroupOfLinkedStations) {
  const std::vector<Mat4> W{Mat4::Identity(),        Pose(10, 0, {4, 0, 0}),  Pose(20, 0, {8, 1, 0}),
                            Pose(30, 0, {12, 2, 0}), Pose(40, 0, {16, 3, 0}), Pose(-20, 0, {40, 0, 0})};
  Project project;
  project.auto_pairs = true;
  for (const char* id : {"A", "B", "C", "D", "E", "F"}) {
    Station st;
    st.id = id;
    project.stations.push_back(st);
  }
  ProjectResult result;
  // A-F alone; B-C-D-E a chain (C and D have two links each: C comes first).
  for (auto [t, s] : std::vector<std::pair<int, int>>{{0, 5}, {1, 2}, {2, 3}, {3, 4}}) {
    PairResult p;
    p.target = project.stations[t].id;
    p.source = project.stations[s].id;
    p.ok = true;
    p.target_from_source = Edge(W, t, s).target_from_source;
    result.pairs.push_back(p);
  }
  PairResult failed;
  failed.target = "A";
  failed.source = "B";
  failed.ok = false;
  failed.reason = "no overlap";
  result.pairs.push_back(failed);
  ComposeStations(project, PipelineOptions{}, &result);
  EXPECT_EQ(result.reference, "C");
  ASSERT_EQ(result.stations.size(), 6u);
  const auto id = [&](int i) { return project.stations[i].id; };
  EXPECT_EQ(result.stations[id(2)].status, StationStatus::kReference);
  for (int i : {1, 3, 4}) {
    const StationResult& sr = result.stations[id(i)];
    EXPECT_EQ(sr.status, StationStatus::kRegistered) << i;
    ASSERT_TRUE(sr.world_from_station) << i;
    const Mat4 expected = InverseRigid(W[2]) * W[i];
    EXPECT_LT((*sr.world_from_station - expected).norm(), 1e-6) << i;
  }
  for (int i : {0, 5}) EXPECT_EQ(result.stations[id(i)].status, StationStatus::kUnregistered) << i;
  EXPECT_NE(result.stations["A"].reason.find("A-B failed: no overlap"), std::string::npos)
      << result.stations["A"].reason;

  // Named reference, or the pairs listed: the project's own.
  project.reference = "A";
  ComposeStations(project, PipelineOptions{}, &result);
  EXPECT_EQ(result.reference, "A");
  project.reference.clear();
  project.auto_pairs = false;
  ComposeStations(project, PipelineOptions{}, &result);
  EXPECT_EQ(result.reference, "A");
}

TEST(PoseGraph, StationWithoutPairStaysUnreached) {
  const auto W = TruePoses();
  std::vector<PoseGraphEdge> edges{Edge(W, 0, 1), Edge(W, 1, 2)};
  const PoseGraphResult r = OptimizePoseGraph(4, 0, edges);
  ASSERT_TRUE(r.success);
  EXPECT_TRUE(r.reached[2]);
  EXPECT_FALSE(r.reached[3]);
}

TEST(PoseGraph, SameInputGivesTheSameAnswer) {
  const auto W = TruePoses();
  std::mt19937 rng(9);
  std::vector<PoseGraphEdge> edges;
  for (auto [t, s] : std::vector<std::pair<int, int>>{{0, 1}, {1, 2}, {2, 0}, {2, 3}})
    edges.push_back(Edge(W, t, s, SmallNoise(rng)));
  const PoseGraphResult a = OptimizePoseGraph(4, 0, edges);
  const PoseGraphResult b = OptimizePoseGraph(4, 0, edges);
  for (int i = 0; i < 4; ++i) EXPECT_EQ(a.world_from_node[i], b.world_from_node[i]);
}

}  // namespace
}  // namespace stationreg
