#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

#include "core/geometry/point_ops.h"

namespace stationreg {
namespace {

// A cloud of clustered and scattered points, and queries near and far from it.
struct NearCase {
  std::vector<Eigen::Vector3f> cloud;
  std::vector<Vec3> queries;
};

NearCase MakeNearCase(unsigned seed) {
  NearCase c;
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-3.0, 3.0), small(-0.05, 0.05);
  for (int k = 0; k < 20000; ++k) c.cloud.emplace_back(float(u(rng)), float(u(rng)), float(0.1 * u(rng)));
  // A dense cluster: many points in one cell.
  for (int k = 0; k < 5000; ++k) c.cloud.emplace_back(float(1 + small(rng)), float(1 + small(rng)), 0.f);
  for (int k = 0; k < 3000; ++k) c.queries.emplace_back(u(rng), u(rng), 0.2 * u(rng));
  for (int k = 0; k < 500; ++k) c.queries.emplace_back(1 + 2 * small(rng), 1 + 2 * small(rng), small(rng));
  // Negative coordinates across cell boundaries, and queries that no point is near.
  c.queries.emplace_back(-0.0001, -0.0001, 0.0);
  c.queries.emplace_back(50.0, 50.0, 50.0);
  return c;
}

std::vector<uint8_t> BruteForce(const NearCase& c, double r) {
  std::vector<uint8_t> out(c.queries.size(), 0);
  for (size_t k = 0; k < c.queries.size(); ++k)
    for (const Eigen::Vector3f& p : c.cloud)
      if ((c.queries[k] - p.cast<double>()).squaredNorm() <= r * r) {
        out[k] = 1;
        break;
      }
  return out;
}

TEST(NearQueries, AgreesWithBruteForceAtSeveralRadii) {
  const NearCase c = MakeNearCase(5);
  for (double r : {0.005, 0.02, 0.05, 0.3}) {
    const std::vector<uint8_t> got = NearQueries(c.cloud, c.queries, r, 1);
    const std::vector<uint8_t> want = BruteForce(c, r);
    ASSERT_EQ(got, want) << "radius " << r;
    size_t near = 0;
    for (uint8_t v : got) near += v;
    EXPECT_GT(near, 0u) << "radius " << r;
    EXPECT_LT(near, got.size()) << "radius " << r;
  }
}

TEST(NearQueries, DoesNotDependOnThreadCount) {
  const NearCase c = MakeNearCase(9);
  const std::vector<uint8_t> one = NearQueries(c.cloud, c.queries, 0.04, 1);
  for (int t : {2, 3, 8}) EXPECT_EQ(NearQueries(c.cloud, c.queries, 0.04, t), one) << t << " threads";
}

TEST(NearQueries, NonFiniteAndEmptyInputsAnswerNo) {
  NearCase c = MakeNearCase(3);
  c.cloud.emplace_back(std::numeric_limits<float>::quiet_NaN(), 0.f, 0.f);
  c.queries.emplace_back(std::numeric_limits<double>::quiet_NaN(), 0.0, 0.0);
  const std::vector<uint8_t> got = NearQueries(c.cloud, c.queries, 0.05, 2);
  ASSERT_EQ(got.size(), c.queries.size());
  EXPECT_EQ(got.back(), 0);
  EXPECT_EQ(NearQueries({}, c.queries, 0.05), std::vector<uint8_t>(c.queries.size(), 0));
  EXPECT_TRUE(NearQueries(c.cloud, {}, 0.05).empty());
  EXPECT_EQ(NearQueries(c.cloud, c.queries, 0.0), std::vector<uint8_t>(c.queries.size(), 0));
}

}  // namespace
}  // namespace stationreg
