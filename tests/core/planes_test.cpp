#include "core/registration/planes.h"

#include <gtest/gtest.h>

#include <cmath>

#include "core/common/error.h"
#include "tests/core/plane_scenes.h"

namespace stationreg {
namespace {

using test::AddRect;
using V = Eigen::Vector3d;

const V kOrigin(4, 3, 1.5);

Cloud Room(double noise = 0.004) { return test::RoomCloud(10, 8, 3, 0.04, noise, 3); }

const Plane* FindByNormal(const std::vector<Plane>& planes, const V& n, double max_deg = 3) {
  const Plane* best = nullptr;
  for (const Plane& p : planes)
    if (std::acos(std::min(1.0, p.normal.dot(n))) * 180 / M_PI < max_deg &&
        (!best || p.inlier_count > best->inlier_count))
      best = &p;
  return best;
}

TEST(ExtractPlanes, BoxRoomGivesFloorWallsAndBoxFacesOrientedTowardsTheScanner) {
  const Cloud c = Room();
  const std::vector<Plane> planes = ExtractPlanes(c, kOrigin);
  ASSERT_GE(planes.size(), 8u);
  const Plane* floor = FindByNormal(planes, V(0, 0, 1));
  ASSERT_NE(floor, nullptr);
  EXPECT_TRUE(floor->horizontal);
  EXPECT_FALSE(floor->vertical);
  EXPECT_NEAR(floor->offset, 0.0, 0.005);
  EXPECT_NEAR(floor->area_m2, 80.0, 8.0);
  // Walls seen from inside: normals point into the room.
  for (const V& n : {V(1, 0, 0), V(-1, 0, 0), V(0, 1, 0), V(0, -1, 0)}) {
    const Plane* w = FindByNormal(planes, n);
    ASSERT_NE(w, nullptr) << n.transpose();
    EXPECT_TRUE(w->vertical);
    EXPECT_FALSE(w->horizontal);
    EXPECT_GT(w->normal.dot(kOrigin - w->centroid), 0);
  }
  // The box top (z = 1.2) is a separate horizontal plane.
  bool box_top = false;
  for (const Plane& p : planes)
    if (p.horizontal && std::abs(p.offset + 1.2) < 0.01) box_top = true;
  EXPECT_TRUE(box_top);
}

TEST(ExtractPlanes, PlanesCarryConsistentInliersOutlineColourAndOrder) {
  const Cloud c = Room();
  const PlaneOptions opt;
  const std::vector<Plane> planes = ExtractPlanes(c, kOrigin, opt);
  ASSERT_FALSE(planes.empty());
  for (size_t k = 0; k < planes.size(); ++k) {
    const Plane& p = planes[k];
    EXPECT_EQ(p.id, static_cast<int>(k));
    EXPECT_NEAR(p.normal.norm(), 1.0, 1e-9);
    EXPECT_NEAR(p.SignedDistance(p.centroid), 0.0, 1e-9);
    if (k > 0) {
      EXPECT_LE(p.inlier_count, planes[k - 1].inlier_count);
    }
    ASSERT_FALSE(p.inliers.empty());
    EXPECT_GE(p.inliers.size(), p.inlier_count / 2);
    for (uint32_t i : p.inliers) {
      ASSERT_LT(i, c.size());
      EXPECT_LE(std::abs(p.SignedDistance(c.positions[i].cast<double>())), opt.distance_threshold_m + 1e-6);
    }
    ASSERT_GE(p.outline.size(), 3u);
    for (const V& q : p.outline) EXPECT_NEAR(p.SignedDistance(q), 0.0, 1e-9);
    EXPECT_LT(p.rms_m, 0.01);
    EXPECT_GE(p.area_m2, opt.min_area_m2);
  }
  // Floor points are grey (120) in the scene; the floor's mean colour says so.
  const Plane* floor = FindByNormal(planes, V(0, 0, 1));
  ASSERT_NE(floor, nullptr);
  EXPECT_NEAR(floor->mean_color.x(), 120, 3);
  // A plane's inliers belong to it alone.
  std::vector<int> owner(c.size(), -1);
  for (const Plane& p : planes)
    for (uint32_t i : p.inliers) {
      EXPECT_EQ(owner[i], -1);
      owner[i] = p.id;
    }
}

TEST(ExtractPlanes, DeterministicAndIndependentOfThreadCount) {
  const Cloud c = Room();
  PlaneOptions one;
  one.threads = 1;
  PlaneOptions two;
  two.threads = 2;
  const auto a = ExtractPlanes(c, kOrigin, one);
  const auto b = ExtractPlanes(c, kOrigin, two);
  const auto a2 = ExtractPlanes(c, kOrigin, one);
  ASSERT_EQ(a.size(), b.size());
  ASSERT_EQ(a.size(), a2.size());
  for (size_t k = 0; k < a.size(); ++k) {
    EXPECT_EQ(a[k].inliers, b[k].inliers);
    EXPECT_EQ(a[k].normal, b[k].normal);
    EXPECT_EQ(a[k].inliers, a2[k].inliers);
    EXPECT_EQ(a[k].offset, a2[k].offset);
  }
}

TEST(ExtractPlanes, CoplanarButSeparatePatchesAreSeparatePlanes) {
  std::mt19937 rng(1);
  Cloud c;
  AddRect(&c, V(0, 0, 0), V(2, 0, 0), V(0, 2, 0), 0.03, 0.0, &rng);
  AddRect(&c, V(3, 0, 0), V(2, 0, 0), V(0, 2, 0), 0.03, 0.0, &rng);  // 1 m gap
  const auto planes = ExtractPlanes(c, V(2.5, 1, 2));
  ASSERT_EQ(planes.size(), 2u);
  EXPECT_NEAR(planes[0].area_m2, 4.0, 0.6);
  EXPECT_NEAR(planes[1].area_m2, 4.0, 0.6);
  EXPECT_GT(std::abs(planes[0].centroid.x() - planes[1].centroid.x()), 2.5);
  for (const auto& p : planes) {
    EXPECT_GT(p.normal.z(), 0.999);
    EXPECT_NEAR(p.offset, 0.0, 1e-5);
  }
}

TEST(ExtractPlanes, OutliersDoNotBecomePlanesNorDisturbTheRealOnes) {
  Cloud c = Room(0.004);
  std::mt19937 rng(5);
  const size_t real = c.size();
  test::AddOutliers(&c, V(0.2, 0.2, 0.2), V(9.8, 7.8, 2.8), static_cast<int>(real / 5), &rng);
  const auto planes = ExtractPlanes(c, kOrigin);
  ASSERT_GE(planes.size(), 5u);
  for (const Plane& p : planes) {
    // Every plane is one of the scene's: axis-aligned.
    const double m = p.normal.cwiseAbs().maxCoeff();
    EXPECT_GT(m, 0.999) << p.normal.transpose();
    size_t outl = 0;
    for (uint32_t i : p.inliers) outl += i >= real ? 1 : 0;
    EXPECT_LT(outl, p.inliers.size() / 10 + 5);
  }
  const Plane* floor = FindByNormal(planes, V(0, 0, 1), 0.5);
  ASSERT_NE(floor, nullptr);
  EXPECT_NEAR(floor->offset, 0.0, 0.003);
}

// Points scattered through a volume hold no plane: none is returned, and the full-cloud inlier pass has
// nothing to index (it indexed its per-plane tables at zero planes, which UBSan reports).
TEST(ExtractPlanes, ScatteredPointsGiveNoPlanes) {
  Cloud c;
  std::mt19937 rng(7);
  test::AddOutliers(&c, V(0, 0, 0), V(10, 8, 3), 20000, &rng);
  for (int threads : {1, 3}) {
    PlaneOptions o;
    o.threads = threads;
    EXPECT_TRUE(ExtractPlanes(c, kOrigin, o).empty()) << threads;
  }
}

TEST(ExtractPlanes, EmptyCloudGivesNoPlanesAndBadOptionsAreRejected) {
  EXPECT_TRUE(ExtractPlanes(Cloud{}, V::Zero()).empty());
  PlaneOptions bad;
  bad.voxel_m = 0;
  EXPECT_THROW(bad.Check(), InputError);
  bad = PlaneOptions{};
  bad.normal_angle_deg = 120;
  EXPECT_THROW(bad.Check(), InputError);
  bad = PlaneOptions{};
  bad.min_points = 1;
  EXPECT_THROW(ExtractPlanes(Room(), kOrigin, bad), InputError);
  EXPECT_NO_THROW(PlaneOptions{}.Check());
}

}  // namespace
}  // namespace stationreg
