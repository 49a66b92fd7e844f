// Candidate pairs from the cues without registering anything: starting poses propose the nearest
// stations that their measured ranges can join (never those farther apart than both ranges reach);
// a station without photos, planes or pose is proposed by nothing; the list is ordered, without
// duplicates, and the same for the same input.
#include <gtest/gtest.h>

#include <optional>
#include <set>

#include "core/common/error.h"
#include "core/pipeline/auto_pairs.h"
#include "core/pipeline/pipeline.h"

namespace stationreg {
namespace {

// Stations on a line every 10 m, each cloud reaching `range` metres from its scanner.
Project LineOfStations(int n, double range, bool with_poses) {
  Project p;
  for (int i = 0; i < n; ++i) {
    Station s;
    s.id = "L" + std::to_string(i);
    s.cloud.positions = {Eigen::Vector3f(static_cast<float>(range), 0, 0), Eigen::Vector3f(0, 1, 0)};
    if (with_poses) {
      Mat4 w = Mat4::Identity();
      w(0, 3) = 10.0 * i;
      s.world_from_station = w;
    }
    p.stations.push_back(s);
  }
  return p;
}

TEST(AutoPairs, StartingPosesProposeTheNearestStationsTheirRangesJoin) {
  const Project p = LineOfStations(6, 8.0, true);  // neighbours 10 m apart, reach 8 + 8 = 16 m
  std::vector<StationData> data(p.stations.size());
  std::vector<const StationData*> ptr;
  for (const StationData& d : data) ptr.push_back(&d);
  AutoPairOptions o;
  o.photo_candidates = 0;
  o.plane_candidates = 0;
  const std::vector<PairCandidate> c = FindCandidatePairs(p, ptr, o);
  // Only neighbours are within 16 m: L0-L1, L1-L2, ..., L4-L5.
  ASSERT_EQ(c.size(), 5u);
  for (size_t k = 0; k < c.size(); ++k) {
    EXPECT_EQ(c[k].target, "L" + std::to_string(k));
    EXPECT_EQ(c[k].source, "L" + std::to_string(k + 1));
    ASSERT_EQ(c[k].cues.size(), 1u);
    EXPECT_EQ(c[k].cues[0], "poses 10.0 m");
  }
  // Longer ranges reach farther; pose_candidates bounds each station's proposals.
  const Project far = LineOfStations(6, 30.0, true);
  o.pose_candidates = 2;
  const std::vector<PairCandidate> f = FindCandidatePairs(far, ptr, o);
  for (const PairCandidate& x : f) {
    const int a = std::stoi(x.target.substr(1)), b = std::stoi(x.source.substr(1));
    EXPECT_LT(a, b);
    EXPECT_LE(b - a, 2) << x.target << "-" << x.source;
  }
  EXPECT_EQ(FindCandidatePairs(far, ptr, o).size(), f.size());
}

TEST(AutoPairs, AStationWithNoCueIsProposedByNothing) {
  Project p = LineOfStations(3, 8.0, true);
  p.stations[1].world_from_station.reset();
  std::vector<StationData> data(p.stations.size());
  std::vector<const StationData*> ptr{&data[0], &data[1], &data[2]};
  const std::vector<PairCandidate> c = FindCandidatePairs(p, ptr, {});
  for (const PairCandidate& x : c) {
    EXPECT_NE(x.target, "L1");
    EXPECT_NE(x.source, "L1");
  }
  // L0 and L2 are 20 m apart, beyond 8 + 8 m: no candidate at all.
  EXPECT_TRUE(c.empty());
  EXPECT_THROW(FindCandidatePairs(p, {&data[0]}, {}), InputError);
}

// The second round: the composed poses propose by the same test as the starting poses (nearest stations the
// two ranges join), a pair the first round tried is left out, an unregistered station proposes nothing, and
// each candidate carries round 2 and the relative pose it starts from.
TEST(AutoPairs, ComposedPosesProposeTheUntriedNearStationsWithTheirRelativePose) {
  const Project p = LineOfStations(5, 8.0, false);  // no starting poses: the first round had only photos, planes
  std::vector<std::optional<Mat4>> composed(p.stations.size());
  for (int i = 0; i < 5; ++i) {
    if (i == 3) continue;  // L3 not registered
    Mat4 w = Mat4::Identity();
    w(0, 3) = 10.0 * i;
    w(1, 3) = 0.5;
    composed[i] = w;
  }
  const std::vector<Eigen::Vector3d> origins(p.stations.size(), Eigen::Vector3d::Zero());
  std::vector<double> ranges(p.stations.size(), 8.0);
  ranges[4] = 13.0;  // reaches L2, 20 m away, but L3 between them has no pose
  AutoPairOptions o;
  const std::set<std::pair<std::string, std::string>> tried{{"L0", "L1"}};
  const std::vector<PairCandidate> c = FindComposedCandidates(p, composed, origins, ranges, tried, o);
  ASSERT_EQ(c.size(), 2u);
  EXPECT_EQ(c[0].target, "L1");
  EXPECT_EQ(c[0].source, "L2");
  EXPECT_EQ(c[1].target, "L2");
  EXPECT_EQ(c[1].source, "L4");
  for (const PairCandidate& x : c) {
    EXPECT_EQ(x.round, 2);
    ASSERT_TRUE(x.start);
    ASSERT_EQ(x.cues.size(), 1u);
  }
  EXPECT_EQ(c[0].cues[0], "composed poses 10.0 m");
  EXPECT_NEAR((*c[1].start)(0, 3), 20.0, 1e-12);  // L2_from_L4
  EXPECT_NEAR((*c[1].start)(1, 3), 0.0, 1e-12);
  // Deterministic, bounded per station, none without the second round.
  EXPECT_EQ(FindComposedCandidates(p, composed, origins, ranges, tried, o).size(), c.size());
  o.composed_candidates = 0;
  EXPECT_TRUE(FindComposedCandidates(p, composed, origins, ranges, tried, o).empty());
  EXPECT_THROW(FindComposedCandidates(p, composed, {}, ranges, tried, AutoPairOptions{}), InputError);
}

// Groups of stations the links join apart from each other each have poses in their own frame: each group
// proposes within itself, and stations of different groups are never compared, however near their poses lie
// in numbers (two frames say nothing about where one group stands from the other).
TEST(AutoPairs, EachGroupProposesWithinItsOwnFrameOnly) {
  const Project p = LineOfStations(4, 8.0, false);
  // L0, L1: the reference's group; L2, L3: a group composed from L2, whose frame puts L2 at the origin, on L0.
  std::vector<std::optional<Mat4>> composed(4, Mat4::Identity());
  (*composed[1])(0, 3) = 10.0;
  (*composed[3])(0, 3) = 10.0;
  const std::vector<Eigen::Vector3d> origins(4, Eigen::Vector3d::Zero());
  const std::vector<double> ranges(4, 8.0);
  const std::vector<int> groups{0, 0, 3, 3};
  AutoPairOptions o;
  const std::vector<PairCandidate> c = FindComposedCandidates(p, composed, origins, ranges, {}, o, groups);
  ASSERT_EQ(c.size(), 2u);
  EXPECT_EQ(c[0].target, "L0");
  EXPECT_EQ(c[0].source, "L1");
  EXPECT_EQ(c[1].target, "L2");
  EXPECT_EQ(c[1].source, "L3");
  ASSERT_TRUE(c[1].start);
  EXPECT_NEAR((*c[1].start)(0, 3), 10.0, 1e-12);  // L2_from_L3 in their group's frame
  // One frame for all (no groups): every pair lies within reach in numbers, across the groups too.
  EXPECT_EQ(FindComposedCandidates(p, composed, origins, ranges, {}, o).size(), 6u);
  EXPECT_THROW(FindComposedCandidates(p, composed, origins, ranges, {}, o, {0, 0}), InputError);
}

// The third round: two groups of linked stations whose only joining pair ranks below each of its stations' own
// best match (so the first round, one plane candidate a station, never proposes it) get it proposed between the
// groups, once, with round 3 and its group cue; pairs already tried are left out, group_candidates bounds each
// group, and stations of one group are never paired by it.
TEST(AutoPairs, GroupsProposeTheirBestPairsToOtherGroupsBeyondEachStationsOwnBest) {
  const Project p = LineOfStations(4, 8.0, false);
  const std::vector<Eigen::Vector4d> layout{{1, 0, 0, 0.1}, {0.8, 0.6, 0, 0}, {0, 0.6, 0.8, 0}, {0, 0, 1, 0.1}};
  std::vector<StationSummary> summaries(4);
  for (int i = 0; i < 4; ++i) {
    summaries[i].prepared = true;
    const Eigen::Vector4d v = layout[i].normalized();
    summaries[i].plane_signature.assign(v.data(), v.data() + 4);
  }
  AutoPairOptions o;
  o.photo_candidates = 0;
  o.pose_candidates = 0;
  o.plane_candidates = 1;
  const std::vector<PairCandidate> first = FindCandidatePairs(p, summaries, o);
  ASSERT_EQ(first.size(), 2u);  // L0-L1 and L2-L3: each station's best; L1-L2 is second for both
  EXPECT_EQ(first[0].target + first[0].source, "L0L1");
  EXPECT_EQ(first[1].target + first[1].source, "L2L3");
  std::set<std::pair<std::string, std::string>> tried;
  for (const PairCandidate& c : first) tried.insert({c.target, c.source});
  const StationCues cues = ComputeStationCues(summaries, o);
  const std::vector<int> groups{0, 0, 2, 2};
  o.group_candidates = 1;
  const std::vector<PairCandidate> c = FindGroupCandidates(p, cues, groups, tried, o);
  ASSERT_EQ(c.size(), 1u);  // both groups' best, proposed once
  EXPECT_EQ(c[0].target, "L1");
  EXPECT_EQ(c[0].source, "L2");
  EXPECT_EQ(c[0].round, 3);
  EXPECT_FALSE(c[0].start);
  ASSERT_EQ(c[0].cues.size(), 1u);
  EXPECT_EQ(c[0].cues[0], "group planes 0.360");
  // Two a group: the next pair between them (L0-L3, barely similar) too; never one within a group.
  o.group_candidates = 2;
  const std::vector<PairCandidate> two = FindGroupCandidates(p, cues, groups, tried, o);
  ASSERT_EQ(two.size(), 2u);
  EXPECT_EQ(two[0].target + two[0].source, "L0L3");
  EXPECT_EQ(two[1].target + two[1].source, "L1L2");
  // A pair already tried is not proposed again; one group alone proposes nothing; deterministic.
  tried.insert({"L1", "L2"});
  const std::vector<PairCandidate> rest = FindGroupCandidates(p, cues, groups, tried, o);
  ASSERT_EQ(rest.size(), 1u);
  EXPECT_EQ(rest[0].target + rest[0].source, "L0L3");
  EXPECT_TRUE(FindGroupCandidates(p, cues, {0, 0, 0, 0}, {}, o).empty());
  EXPECT_EQ(FindGroupCandidates(p, cues, groups, {}, o).size(), two.size());
  o.group_candidates = 0;
  EXPECT_TRUE(FindGroupCandidates(p, cues, groups, {}, o).empty());
  EXPECT_THROW(FindGroupCandidates(p, cues, {0, 0}, {}, AutoPairOptions{}), InputError);
}

}  // namespace
}  // namespace stationreg
