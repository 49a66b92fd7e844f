// Descriptor matching: ratio test, mutual check, Laplacian sign, ordering and determinism, on crafted
// descriptors whose distances are known.
#include "core/features/matching.h"

#include <gtest/gtest.h>

#include <cmath>
#include <opencv2/core.hpp>

#include "core/common/error.h"

namespace stationreg {
namespace {

// Rows are points on the first coordinate axis of a 4-d space: distance = difference of the values.
cv::Mat Line(const std::vector<float>& v) {
  cv::Mat m(static_cast<int>(v.size()), 4, CV_32F, cv::Scalar(0));
  for (size_t i = 0; i < v.size(); ++i) m.at<float>(static_cast<int>(i), 0) = v[i];
  return m;
}

TEST(Matching, KeepsDistinctNearestNeighbours) {
  const cv::Mat a = Line({0, 10, 20});
  const cv::Mat b = Line({20.5f, 0.2f, 10.1f});
  const auto m = MatchDescriptors(a, {}, b, {});
  ASSERT_EQ(m.size(), 3u);
  EXPECT_EQ(m[0].a, 0);
  EXPECT_EQ(m[0].b, 1);
  EXPECT_NEAR(m[0].distance, 0.2f, 1e-5);
  EXPECT_EQ(m[1].a, 1);
  EXPECT_EQ(m[1].b, 2);
  EXPECT_EQ(m[2].a, 2);
  EXPECT_EQ(m[2].b, 0);
  EXPECT_NEAR(m[2].distance, 0.5f, 1e-5);
}

TEST(Matching, RatioTestDropsAmbiguousMatches) {
  // a0 is 1 from b0 and 1.2 from b1: 1 < 0.8 * 1.2 fails, so no match; with ratio 0.9 it passes.
  const cv::Mat a = Line({0});
  const cv::Mat b = Line({1, -1.2f});
  EXPECT_TRUE(MatchDescriptors(a, {}, b, {}).empty());
  MatchOptions opt;
  opt.ratio = 0.9;
  const auto m = MatchDescriptors(a, {}, b, {}, opt);
  ASSERT_EQ(m.size(), 1u);
  EXPECT_EQ(m[0].b, 0);
}

TEST(Matching, MutualCheckDropsOneSidedMatches) {
  // a0's nearest in b is b0 (distance 3, next 10: passes the ratio), but b0's nearest in a is a1.
  const cv::Mat a = Line({0, 2.5f});
  const cv::Mat b = Line({3, -10});
  MatchOptions opt;
  opt.ratio = 1.0;
  const auto m = MatchDescriptors(a, {}, b, {}, opt);
  for (const auto& x : m) EXPECT_FALSE(x.a == 0 && x.b == 0);
  ASSERT_EQ(m.size(), 1u);
  EXPECT_EQ(m[0].a, 1);
  EXPECT_EQ(m[0].b, 0);
  opt.mutual = false;
  const auto one_sided = MatchDescriptors(a, {}, b, {}, opt);
  ASSERT_EQ(one_sided.size(), 2u);
  EXPECT_EQ(one_sided[0].a, 0);
  EXPECT_EQ(one_sided[0].b, 0);
}

TEST(Matching, OnlyComparesKeypointsWithTheSameLaplacianSign) {
  // b0 is nearest to a0 but has the other sign; b1 (same sign) becomes the match, with b2 second.
  const cv::Mat a = Line({0});
  const cv::Mat b = Line({0.1f, 1, 5});
  const auto m = MatchDescriptors(a, {1}, b, {-1, 1, 1});
  ASSERT_EQ(m.size(), 1u);
  EXPECT_EQ(m[0].b, 1);
  EXPECT_NEAR(m[0].distance, 1.0f, 1e-5);
  MatchOptions opt;
  opt.check_laplacian = false;  // b0 is nearest, b1 second: 0.1 < 0.8
  const auto unchecked = MatchDescriptors(a, {1}, b, {-1, 1, 1}, opt);
  ASSERT_EQ(unchecked.size(), 1u);
  EXPECT_EQ(unchecked[0].b, 0);
}

TEST(Matching, NeedsASecondNeighbourOfTheSameSign) {
  const cv::Mat a = Line({0});
  EXPECT_TRUE(MatchDescriptors(a, {}, Line({0.5f}), {}).empty());
  EXPECT_TRUE(MatchDescriptors(a, {1}, Line({0.5f, 0.6f}), {1, -1}).empty());
}

TEST(Matching, EmptyInputsGiveNoMatches) {
  const cv::Mat a = Line({0, 1});
  EXPECT_TRUE(MatchDescriptors(cv::Mat(), {}, a, {}).empty());
  EXPECT_TRUE(MatchDescriptors(a, {}, cv::Mat(0, 4, CV_32F), {}).empty());
}

TEST(Matching, RejectsInconsistentInput) {
  const cv::Mat a = Line({0, 1});
  EXPECT_THROW(MatchDescriptors(a, {1}, a, {}), InputError);  // one sign for two rows
  EXPECT_THROW(MatchDescriptors(a, {}, cv::Mat(2, 5, CV_32F, cv::Scalar(0)), {}), InputError);
  cv::Mat d;
  a.convertTo(d, CV_64F);
  EXPECT_THROW(MatchDescriptors(d, {}, a, {}), InputError);
  MatchOptions opt;
  opt.ratio = 0;
  EXPECT_THROW(MatchDescriptors(a, {}, a, {}, opt), InputError);
}

TEST(Matching, SortedAndIndependentOfThreadCount) {
  cv::RNG rng(3);
  cv::Mat b(600, 64, CV_32F);
  rng.fill(b, cv::RNG::UNIFORM, -1, 1);
  cv::Mat a(400, 64, CV_32F);
  std::vector<int> la, lb;
  for (int i = 0; i < b.rows; ++i) lb.push_back(i % 3 ? 1 : -1);
  for (int i = 0; i < a.rows; ++i) {
    // Noisy copies of a shuffled subset of b, so there are many true matches.
    const int src = (i * 7) % b.rows;
    cv::Mat noise(1, 64, CV_32F);
    rng.fill(noise, cv::RNG::NORMAL, 0, 0.05);
    a.row(i) = b.row(src) + noise;
    la.push_back(lb[src]);
  }
  MatchOptions opt;
  opt.threads = 1;
  const auto ref = MatchDescriptors(a, la, b, lb, opt);
  EXPECT_GT(ref.size(), 350u);
  for (size_t i = 1; i < ref.size(); ++i)
    EXPECT_TRUE(ref[i - 1].a < ref[i].a || (ref[i - 1].a == ref[i].a && ref[i - 1].b < ref[i].b));
  for (const auto& m : ref) EXPECT_EQ(m.b, (m.a * 7) % b.rows);
  for (int t : {2, 5}) {
    opt.threads = t;
    const auto m = MatchDescriptors(a, la, b, lb, opt);
    ASSERT_EQ(m.size(), ref.size());
    for (size_t i = 0; i < m.size(); ++i) {
      EXPECT_EQ(m[i].a, ref[i].a);
      EXPECT_EQ(m[i].b, ref[i].b);
      EXPECT_EQ(m[i].distance, ref[i].distance);
    }
  }
}

}  // namespace
}  // namespace stationreg
