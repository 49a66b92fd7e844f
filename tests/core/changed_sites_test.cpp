// The simulator's acceptance over several sites: sparse hybrid scans (about 120,000 points a station) of a
// site that changes between set-ups, with range noise growing with range, weak returns, mixed pixels and
// vegetation. For each of five seeds: the pair registers within 0.05 deg and 5 mm (each seed's error is
// printed), the moved objects are reported as change; from a pose 5 deg and 30 cm off, the fine stage refuses or
// comes back to the truth; and a station of another site is never accepted.
#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include "core/io/project_io.h"
#include "core/pipeline/pipeline.h"
#include "core/sim/simulator.h"
#include "tests/test_support.h"

namespace stationreg {
namespace {

constexpr uint64_t kSeeds[] = {11, 12, 13, 14, 15};

sim::SimulationOptions Sparse(uint64_t seed) {
  sim::SimulationOptions o;
  o.stations = 2;
  o.seed = seed;
  o.points_per_station = 120000;
  o.photos = 0;
  o.threads = 2;
  return o;
}

std::string SiteProject(uint64_t seed) {
  return sim::WriteSimulatedProject(Sparse(seed), test::ScratchDir("changed_sites_" + std::to_string(seed)));
}

std::string Explain(const PairResult& r) {
  std::string s;
  for (const std::string& line : ExplainPair(r)) s += line + "\n";
  return s;
}

PipelineOptions Options() {
  PipelineOptions o;
  o.threads = 2;
  return o;
}

TEST(ChangedSites, EveryPairOfFiveSitesRegistersWithinAFewHundredthsOfADegreeAndReportsChange) {
  for (uint64_t seed : kSeeds) {
    Session session(LoadProject(SiteProject(seed)));
    const ProjectResult r = session.RegisterProject(Options());
    ASSERT_EQ(r.pairs.size(), 1u);
    const PairResult& p = r.pairs[0];
    ASSERT_TRUE(p.ok) << "seed " << seed << ": " << Explain(p);
    ASSERT_TRUE(p.evaluation.has_value());
    std::printf("seed %llu: %.4f deg %.2f mm, %zu changes\n", static_cast<unsigned long long>(seed),
                p.evaluation->rotation_error_deg, 1e3 * p.evaluation->translation_error_m,
                p.free_space ? p.free_space->changes.size() : size_t(0));
    EXPECT_LT(p.evaluation->rotation_error_deg, 0.05) << "seed " << seed << "\n" << Explain(p);
    EXPECT_LT(p.evaluation->translation_error_m, 0.005) << "seed " << seed << "\n" << Explain(p);
    ASSERT_TRUE(p.free_space.has_value());
    EXPECT_FALSE(p.free_space->changes.empty()) << "seed " << seed << ": the site changed between the set-ups";
  }
}

TEST(ChangedSites, FromAPoseFiveDegreesAndThirtyCentimetresOffTheFineStageNeverAcceptsAWrongPose) {
  for (uint64_t seed : kSeeds) {
    Project project = LoadProject(SiteProject(seed));
    ASSERT_EQ(project.stations.size(), 2u);
    for (Station& st : project.stations) ASSERT_TRUE(st.ground_truth_world_from_station.has_value());
    const Mat4 off = MakeRigid(Eigen::AngleAxisd(5 * M_PI / 180, Vec3(0.2, 0.3, 0.93).normalized()).toRotationMatrix(),
                               Vec3(0.3, 0.0, 0.0));
    project.stations[0].world_from_station = project.stations[0].ground_truth_world_from_station;
    project.stations[1].world_from_station = *project.stations[1].ground_truth_world_from_station * off;
    const std::string t = project.stations[0].id, s = project.stations[1].id;
    Session session(std::move(project));
    PipelineOptions o = Options();
    o.stage = Stage::kFine;
    const PairResult p = session.RegisterPair(t, s, o);
    if (p.ok) {
      ASSERT_TRUE(p.evaluation.has_value());
      EXPECT_LT(p.evaluation->rotation_error_deg, 0.05) << "seed " << seed << "\n" << Explain(p);
      EXPECT_LT(p.evaluation->translation_error_m, 0.005) << "seed " << seed << "\n" << Explain(p);
    } else {
      EXPECT_FALSE(p.reason.empty());
    }
    if (p.ok && p.evaluation) {
      std::printf("seed %llu from 5 deg / 30 cm off: brought back to %.4f deg %.2f mm\n",
                  static_cast<unsigned long long>(seed), p.evaluation->rotation_error_deg,
                  1e3 * p.evaluation->translation_error_m);
    } else {
      std::printf("seed %llu from 5 deg / 30 cm off: %s\n", static_cast<unsigned long long>(seed),
                  p.reason.substr(0, 160).c_str());
    }
  }
}

TEST(ChangedSites, AStationOfAnotherSiteIsNeverAccepted) {
  for (size_t k = 0; k + 1 < std::size(kSeeds); ++k) {
    Project pa = LoadProject(SiteProject(kSeeds[k]));
    Project pb = LoadProject(SiteProject(kSeeds[k + 1]));
    Station other = pb.stations[1];
    other.source.path = pb.Resolve(other.source.path);
    other.ground_truth_world_from_station.reset();
    other.world_from_station.reset();
    pa.stations[1] = other;
    Session session(std::move(pa));
    const ProjectResult r = session.RegisterProject(Options());
    ASSERT_EQ(r.pairs.size(), 1u);
    EXPECT_FALSE(r.pairs[0].ok) << "sites " << kSeeds[k] << " and " << kSeeds[k + 1] << " registered\n"
                                << Explain(r.pairs[0]);
    EXPECT_FALSE(r.pairs[0].reason.empty());
  }
}

}  // namespace
}  // namespace stationreg
