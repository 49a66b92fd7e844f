#include <gtest/gtest.h>

#include <cmath>

#include "core/common/error.h"
#include "core/registration/fine.h"
#include "tests/core/plane_scenes.h"

namespace stationreg {
namespace {

using test::RotZYX;
using V = Eigen::Vector3d;

// Levelled stations (scanners stand upright), far apart and turned by 130 degrees.
const Mat4 kTargetFromWorld = InverseRigid(RotZYX(10, 0.3, -0.2, V(3, 2.5, 1.6)));
const Mat4 kSourceFromWorld = InverseRigid(RotZYX(140, -0.4, 0.5, V(7, 5.5, 1.4)));
const Mat4 kGt = kTargetFromWorld * InverseRigid(kSourceFromWorld);

Cloud AsymmetricRoom(unsigned seed) {
  Cloud w = test::RoomCloud(10, 8, 3, 0.05, 0.003, seed);
  std::mt19937 rng(seed + 1);
  // A partition 4 m long at y = 5.5 from the wall x = 0, both faces.
  test::AddRect(&w, V(0, 5.5, 0), V(4, 0, 0), V(0, 0, 3), 0.05, 0.003, &rng);
  test::AddRect(&w, V(0, 5.6, 0), V(4, 0, 0), V(0, 0, 3), 0.05, 0.003, &rng);
  return w;
}

struct Scene {
  Cloud target, source;
  std::vector<Plane> tp, sp;
};

Scene MakeScene(const Cloud& world_t, const Cloud& world_s) {
  Scene s;
  s.target = test::ToStation(world_t, kTargetFromWorld);
  s.source = test::ToStation(world_s, kSourceFromWorld);
  s.tp = ExtractPlanes(s.target, V::Zero());
  s.sp = ExtractPlanes(s.source, V::Zero());
  return s;
}

TEST(PlaneCoarseRegister, BoxRoomIsAlignedWithoutAnyInitialGuess) {
  const Scene s = MakeScene(AsymmetricRoom(1), AsymmetricRoom(2));
  const PlaneCoarseResult r = PlaneCoarseRegister(s.target, s.tp, s.source, s.sp);
  ASSERT_TRUE(r.success) << r.reason;
  EXPECT_TRUE(r.gravity_used);
  EXPECT_GT(r.hypotheses, 0);
  EXPECT_GT(r.agreement, 0.8);
  EXPECT_LT(r.runner_up_agreement, r.agreement);
  EXPECT_TRUE(r.refinement.success) << r.refinement.reason;
  const PoseError e = ComparePoses(r.target_from_source, kGt);
  EXPECT_LT(e.rotation_error_deg, 0.05);
  EXPECT_LT(e.translation_error_m, 0.005);
  // Deterministic.
  const PlaneCoarseResult r2 = PlaneCoarseRegister(s.target, s.tp, s.source, s.sp);
  EXPECT_EQ(r2.target_from_source, r.target_from_source);
  EXPECT_EQ(r2.agreement, r.agreement);
}

TEST(PlaneCoarseRegister, SymmetricRoomIsReportedAsAmbiguous) {
  const Cloud a = test::RoomCloud(10, 8, 3, 0.05, 0.003, 1, false);
  const Cloud b = test::RoomCloud(10, 8, 3, 0.05, 0.003, 2, false);
  const Scene s = MakeScene(a, b);
  const PlaneCoarseResult r = PlaneCoarseRegister(s.target, s.tp, s.source, s.sp);
  EXPECT_FALSE(r.success);
  EXPECT_NE(r.reason.find("ambiguous"), std::string::npos) << r.reason;
}

TEST(PlaneCoarseRegister, FloorAndOneWallCannotFixTheAlignment) {
  std::mt19937 rng(3);
  Cloud w;
  test::AddRect(&w, V(0, 0, 0), V(10, 0, 0), V(0, 8, 0), 0.05, 0.002, &rng);
  test::AddRect(&w, V(0, 0, 0), V(0, 8, 0), V(0, 0, 3), 0.05, 0.002, &rng);
  const Scene s = MakeScene(w, w);
  const PlaneCoarseResult r = PlaneCoarseRegister(s.target, s.tp, s.source, s.sp);
  EXPECT_FALSE(r.success);
  EXPECT_NE(r.reason.find("planes cannot fix the alignment"), std::string::npos) << r.reason;
}

TEST(PlaneCoarseRegister, InvalidOptionsAreRejected) {
  PlaneCoarseOptions o;
  o.verify_distance_m = -1;
  EXPECT_THROW(o.Check(), InputError);
  o = PlaneCoarseOptions{};
  o.top_planes = 2;
  EXPECT_THROW(o.Check(), InputError);
  EXPECT_NO_THROW(PlaneCoarseOptions{}.Check());
  const PlaneCoarseResult r = PlaneCoarseRegister(Cloud{}, {}, Cloud{}, {});
  EXPECT_FALSE(r.success);
}

}  // namespace
}  // namespace stationreg
