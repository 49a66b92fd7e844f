#include "core/io/octree.h"

#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <numeric>
#include <random>
#include <set>

#include "core/common/error.h"
#include "core/io/cloud_io.h"
#include "core/io/cloud_stream.h"
#include "tests/test_support.h"

namespace stationreg {
namespace {

// A room: floor, walls and a box, with colour and intensity, plus a dense patch near the origin (a
// scanner's station is densest near itself).
Cloud Room(size_t n, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(0, 1);
  Cloud c;
  for (size_t i = 0; i < n; ++i) {
    float x = u(rng) * 12 - 6, y = u(rng) * 9 - 4.5f, z = u(rng) * 3;
    const int face = int(u(rng) * 6);
    if (face == 0) z = 0;
    if (face == 1) x = -6;
    if (face == 2) y = 4.5f;
    if (face == 3) x = 6;
    if (face == 4) {  // dense patch
      x = u(rng) * 0.2f;
      y = u(rng) * 0.2f;
      z = 0;
    }
    c.positions.emplace_back(x, y, z);
    c.colors.push_back({uint8_t(face * 40), uint8_t(255 - face * 30), uint8_t(i % 256)});
    c.intensity.push_back(u(rng) * 1000);
  }
  return c;
}

OctreeOptions SmallOptions() {
  OctreeOptions o;
  o.grid = 16;
  o.node_points = 500;
  o.leaf_points = 400;
  o.memory_points = 6000;  // forces streaming passes with scratch files
  return o;
}

std::string ReadBytes(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(f), {});
}

void Touch(const std::string& path, int seconds_later) {
  struct stat st;
  ASSERT_EQ(::stat(path.c_str(), &st), 0);
  const auto t = std::filesystem::last_write_time(path);
  std::filesystem::last_write_time(path, t + std::chrono::seconds(seconds_later));
}

TEST(CloudStream, ChunksAreTheCloudInOrder) {
  const std::string dir = test::ScratchDir("octree_stream");
  Cloud c = Room(10007, 1);
  c.positions[5] = Eigen::Vector3f(NAN, 0, 0);
  WritePly(dir + "/a.ply", c);
  const Cloud whole = ReadCloudFile(dir + "/a.ply");
  size_t k = 0, chunks = 0;
  ForEachCloudChunk(dir + "/a.ply", 1000, [&](const Cloud& part) {
    ASSERT_LE(part.size(), 1000u);
    ASSERT_EQ(part.colors.size(), part.size());
    for (size_t i = 0; i < part.size(); ++i, ++k) {
      ASSERT_LT(k, whole.size());
      EXPECT_EQ(part.positions[i], whole.positions[k]);
      EXPECT_EQ(part.colors[i], whole.colors[k]);
      EXPECT_EQ(part.intensity[i], whole.intensity[k]);
    }
    ++chunks;
  });
  EXPECT_EQ(k, whole.size());
  EXPECT_EQ(k, 10006u);
  EXPECT_EQ(chunks, 11u);
}

TEST(Octree, EveryPointOnceInsideItsNodeAndDeterministic) {
  const std::string dir = test::ScratchDir("octree_build");
  const Cloud c = Room(60000, 2);
  WritePly(dir + "/room.ply", c);
  OctreeBuildStats stats;
  BuildOctree(dir + "/room.ply", dir + "/a.octree", SmallOptions(), nullptr, &stats);
  EXPECT_GT(stats.spill_passes, 0);  // more points than memory_points: streamed through scratch files
  EXPECT_EQ(stats.points, c.size());
  std::string why;
  auto t = OctreeFile::Open(dir + "/a.octree", OctreeKey(dir + "/room.ply", SmallOptions()), &why);
  ASSERT_TRUE(t) << why;
  EXPECT_EQ(t->points(), c.size());
  EXPECT_TRUE(t->has_colour());
  EXPECT_TRUE(t->has_intensity());
  std::vector<int> seen(c.size(), 0);
  size_t max_inner = 0;
  for (size_t i = 0; i < t->nodes().size(); ++i) {
    const OctreeNode& n = t->nodes()[i];
    const auto pts = t->ReadNode(int(i));
    ASSERT_EQ(pts.size(), n.count);
    const bool leaf = std::all_of(n.children.begin(), n.children.end(), [](int k) { return k < 0; });
    if (!leaf) max_inner = std::max<size_t>(max_inner, pts.size());
    for (const OctreePoint& p : pts) {
      ASSERT_LT(p.index, c.size());
      ++seen[p.index];
      const Eigen::Vector3f& q = c.positions[p.index];
      EXPECT_EQ(p.x, q.x());  // full precision
      EXPECT_EQ(p.y, q.y());
      EXPECT_EQ(p.z, q.z());
      EXPECT_EQ(p.r, c.colors[p.index][0]);
      for (int a = 0; a < 3; ++a) {
        EXPECT_GE(q[a], n.lo[a]);
        EXPECT_LE(q[a], n.lo[a] + n.size);
      }
    }
  }
  EXPECT_TRUE(std::all_of(seen.begin(), seen.end(), [](int v) { return v == 1; }));
  EXPECT_LE(max_inner, SmallOptions().node_points);
  EXPECT_GT(t->nodes().size(), 10u);
  // No scratch file is left beside the cache.
  for (const auto& e : std::filesystem::directory_iterator(dir))
    EXPECT_EQ(e.path().string().find(".spill"), std::string::npos) << e.path();
  // Same input and options: the same bytes.
  BuildOctree(dir + "/room.ply", dir + "/b.octree", SmallOptions());
  EXPECT_EQ(ReadBytes(dir + "/a.octree"), ReadBytes(dir + "/b.octree"));
}

TEST(Octree, CacheReusedWhileTheCloudIsUnchangedAndRebuiltOtherwise) {
  const std::string dir = test::ScratchDir("octree_cache");
  WritePly(dir + "/room.ply", Room(8000, 3));
  const std::string cache = dir + "/cache/room.octree";
  OctreeBuildStats s;
  auto a = OpenOrBuildOctree(dir + "/room.ply", cache, SmallOptions(), nullptr, &s);
  ASSERT_TRUE(a);
  EXPECT_FALSE(s.reused);
  auto b = OpenOrBuildOctree(dir + "/room.ply", cache, SmallOptions(), nullptr, &s);
  EXPECT_TRUE(s.reused);
  EXPECT_EQ(b->nodes().size(), a->nodes().size());
  // Other options decide another tree.
  OctreeOptions o = SmallOptions();
  o.grid = 32;
  OpenOrBuildOctree(dir + "/room.ply", cache, o, nullptr, &s);
  EXPECT_FALSE(s.reused);
  EXPECT_NE(s.rebuilt_why.find("another cloud file"), std::string::npos) << s.rebuilt_why;
  OpenOrBuildOctree(dir + "/room.ply", cache, o, nullptr, &s);
  EXPECT_TRUE(s.reused);
  // The cloud file changed (rewritten, or only touched): rebuilt.
  WritePly(dir + "/room.ply", Room(9000, 4));
  Touch(dir + "/room.ply", 5);
  auto c = OpenOrBuildOctree(dir + "/room.ply", cache, o, nullptr, &s);
  EXPECT_FALSE(s.reused);
  EXPECT_EQ(c->points(), 9000u);
}

TEST(Octree, DamagedCacheIsRebuiltNeverTrusted) {
  const std::string dir = test::ScratchDir("octree_damage");
  WritePly(dir + "/room.ply", Room(8000, 5));
  const std::string cache = dir + "/room.octree";
  const std::string key = OctreeKey(dir + "/room.ply", SmallOptions());
  BuildOctree(dir + "/room.ply", cache, SmallOptions());
  const std::string good = ReadBytes(cache);
  auto write = [&](const std::string& bytes) {
    std::ofstream f(cache, std::ios::binary | std::ios::trunc);
    f << bytes;
  };
  std::string why;
  // Truncated anywhere.
  for (size_t cut : {size_t(0), size_t(10), size_t(100), good.size() / 2, good.size() - 1}) {
    write(good.substr(0, cut));
    EXPECT_FALSE(OctreeFile::Open(cache, key, &why)) << cut;
  }
  // A point count far beyond the file (no allocation from the header's word).
  {
    std::string bad = good;
    const uint64_t huge = uint64_t(1) << 40;
    std::memcpy(&bad[24], &huge, 8);  // node_count
    write(bad);
    EXPECT_FALSE(OctreeFile::Open(cache, key, &why));
    EXPECT_NE(why.find("node table"), std::string::npos) << why;
  }
  // A flipped byte in the node table: the checksum.
  {
    std::string bad = good;
    bad[bad.size() - 30] ^= 0x10;
    write(bad);
    EXPECT_FALSE(OctreeFile::Open(cache, key, &why));
    EXPECT_NE(why.find("checksum"), std::string::npos) << why;
    OctreeBuildStats s;
    auto t = OpenOrBuildOctree(dir + "/room.ply", cache, SmallOptions(), nullptr, &s);
    EXPECT_FALSE(s.reused);
    EXPECT_EQ(ReadBytes(cache), good);
  }
  // A flipped byte in the points: that node's read fails, naming file and node; the loader reports it.
  {
    std::string bad = good;
    bad[88 + key.size() + 7] ^= 0x01;  // first record
    write(bad);
    auto t = OctreeFile::Open(cache, key, &why);
    ASSERT_TRUE(t);
    int damaged = -1;
    for (size_t i = 0; i < t->nodes().size(); ++i)
      if (t->nodes()[i].first == 0 && t->nodes()[i].count > 0) damaged = int(i);
    ASSERT_GE(damaged, 0);
    try {
      t->ReadNode(damaged);
      ADD_FAILURE() << "damaged node read";
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find("node " + std::to_string(damaged) + " is damaged"), std::string::npos);
      EXPECT_NE(std::string(e.what()).find(cache), std::string::npos);
    }
    OctreeLoader loader(size_t(1) << 30);
    const int id = loader.AddTree(t);
    EXPECT_EQ(loader.Fetch(id, damaged), nullptr);
    EXPECT_NE(loader.error().find("damaged"), std::string::npos);
  }
}

OctreeCamera LookAt(const Eigen::Vector3d& eye, const Eigen::Vector3d& target, double fov_deg, int w, int h) {
  const Eigen::Vector3d f = (target - eye).normalized();
  const Eigen::Vector3d s = f.cross(Eigen::Vector3d::UnitZ()).normalized();
  const Eigen::Vector3d u = s.cross(f);
  Eigen::Matrix4d view = Eigen::Matrix4d::Identity();
  view.block<1, 3>(0, 0) = s.transpose();
  view.block<1, 3>(1, 0) = u.transpose();
  view.block<1, 3>(2, 0) = -f.transpose();
  view(0, 3) = -s.dot(eye);
  view(1, 3) = -u.dot(eye);
  view(2, 3) = f.dot(eye);
  const double t = std::tan(fov_deg * M_PI / 360.0), n = 0.1, fa = 1000, a = double(w) / h;
  Eigen::Matrix4d proj = Eigen::Matrix4d::Zero();
  proj(0, 0) = 1 / (a * t);
  proj(1, 1) = 1 / t;
  proj(2, 2) = -(fa + n) / (fa - n);
  proj(2, 3) = -2 * fa * n / (fa - n);
  proj(3, 2) = -1;
  OctreeCamera cam;
  cam.clip_from_world = proj * view;
  cam.eye = eye;
  cam.pixels_per_radian = h / 2.0 / t;
  return cam;
}

TEST(Octree, SelectionWithinBudgetParentsFirstAndCulled) {
  const std::string dir = test::ScratchDir("octree_select");
  WritePly(dir + "/room.ply", Room(60000, 6));
  auto t = OpenOrBuildOctree(dir + "/room.ply", dir + "/room.octree", SmallOptions());
  const std::vector<OctreeInView> trees = {{t.get(), Eigen::Matrix4d::Identity()}};
  const OctreeCamera cam = LookAt({-15, -12, 8}, {0, 0, 1.5}, 30, 800, 600);
  for (size_t budget : {size_t(1000), size_t(5000), size_t(20000), size_t(1000000)}) {
    const auto sel = SelectOctreeNodes(trees, cam, budget, 0.0);
    size_t total = 0;
    std::set<int> chosen;
    for (const auto& s : sel) {
      const OctreeNode& n = t->nodes()[s.node];
      total += n.count;
      if (n.parent >= 0) EXPECT_TRUE(chosen.count(n.parent)) << "node " << s.node << " without its parent";
      chosen.insert(s.node);
    }
    EXPECT_LE(total, budget);
    if (budget == 1000000) EXPECT_EQ(total, t->points());  // the whole room is in view
    EXPECT_EQ(SelectOctreeNodes(trees, cam, budget, 0.0).size(), sel.size());
  }
  // A budget below the root's points: the root alone.
  const auto tiny = SelectOctreeNodes(trees, cam, 10, 0.0);
  ASSERT_EQ(tiny.size(), 1u);
  EXPECT_EQ(tiny[0].node, 0);
  // Farther away, fewer points are needed for the same spacing on screen.
  const auto near = SelectOctreeNodes(trees, LookAt({-15, -12, 8}, {0, 0, 1.5}, 30, 800, 600), 1000000, 1.0);
  const auto far = SelectOctreeNodes(trees, LookAt({-150, -120, 80}, {0, 0, 1.5}, 30, 800, 600), 1000000, 1.0);
  auto count = [&](const std::vector<SelectedNode>& s) {
    size_t n = 0;
    for (const auto& x : s) n += t->nodes()[x.node].count;
    return n;
  };
  EXPECT_LT(count(far), count(near));
  // Looking away from the room: nothing.
  EXPECT_TRUE(SelectOctreeNodes(trees, LookAt({0, 0, 1.5}, {0, 0, 1.5 + 1e-3}, 30, 800, 600), 1000000).size() <=
              t->nodes().size());
  EXPECT_TRUE(SelectOctreeNodes(trees, LookAt({100, 0, 1.5}, {200, 0, 1.5}, 30, 800, 600), 1000000).empty());
  // A pose moves the tree: looking where it went finds it.
  Eigen::Matrix4d moved = Eigen::Matrix4d::Identity();
  moved(0, 3) = 150;
  EXPECT_FALSE(
      SelectOctreeNodes({{t.get(), moved}}, LookAt({100, 0, 1.5}, {200, 0, 1.5}, 30, 800, 600), 1000000).empty());
}

TEST(Octree, LoaderKeepsWithinItsBudget) {
  const std::string dir = test::ScratchDir("octree_loader");
  WritePly(dir + "/room.ply", Room(60000, 7));
  auto t = OpenOrBuildOctree(dir + "/room.ply", dir + "/room.octree", SmallOptions());
  const std::vector<OctreeInView> trees = {{t.get(), Eigen::Matrix4d::Identity()}};
  const size_t budget = 10000 * sizeof(OctreePoint);
  OctreeLoader loader(budget);
  const int id = loader.AddTree(t);
  const auto sel = SelectOctreeNodes(trees, LookAt({-15, -12, 8}, {0, 0, 1.5}, 30, 800, 600), 1000000, 0.0);
  std::vector<SelectedNode> wanted = sel;
  for (auto& s : wanted) s.tree = id;
  loader.Want(wanted);
  ASSERT_TRUE(loader.WaitIdle(30));
  EXPECT_LE(loader.resident_bytes(), budget);
  // The most important nodes are in, in order, until the budget.
  size_t bytes = 0;
  for (const auto& s : wanted) {
    bytes += t->nodes()[s.node].count * sizeof(OctreePoint);
    if (bytes > budget) break;
    EXPECT_TRUE(loader.Get(id, s.node)) << s.node;
  }
  // Another view: what is no longer wanted makes room.
  const auto other = SelectOctreeNodes(trees, LookAt({15, 12, 8}, {0, 0, 1.5}, 30, 800, 600), 1000000, 0.0);
  std::vector<SelectedNode> w2(other.rbegin(), other.rbegin() + std::min<size_t>(other.size(), 5));
  for (auto& s : w2) s.tree = id;
  loader.Want(w2);
  ASSERT_TRUE(loader.WaitIdle(30));
  EXPECT_LE(loader.resident_bytes(), budget);
  for (const auto& s : w2) EXPECT_TRUE(loader.Get(id, s.node));
  // Fetch reads on the caller's thread; the points are those of the file.
  const auto p = loader.Fetch(id, 0);
  ASSERT_TRUE(p);
  EXPECT_EQ(p->size(), t->nodes()[0].count);
  EXPECT_TRUE(loader.error().empty());
}

TEST(Octree, OptionsChecked) {
  OctreeOptions o;
  o.grid = 2;
  EXPECT_THROW(o.Check(), InputError);
  o = OctreeOptions();
  o.memory_points = 10;
  EXPECT_THROW(o.Check(), InputError);
  const std::string dir = test::ScratchDir("octree_missing");
  EXPECT_THROW(OpenOrBuildOctree(dir + "/none.ply", dir + "/x.octree", OctreeOptions()), InputError);
}

TEST(Octree, CancelWritesNothing) {
  const std::string dir = test::ScratchDir("octree_cancel");
  WritePly(dir + "/room.ply", Room(20000, 8));
  JobControl job([](double f, const std::string&) {});
  int calls = 0;
  JobControl cancelling([&](double, const std::string&) {
    if (++calls == 3) throw Cancelled();
  });
  EXPECT_THROW(BuildOctree(dir + "/room.ply", dir + "/room.octree", SmallOptions(), &cancelling), Cancelled);
  EXPECT_FALSE(std::filesystem::exists(dir + "/room.octree"));
  for (const auto& e : std::filesystem::directory_iterator(dir))
    EXPECT_EQ(e.path().string().find(".spill"), std::string::npos) << e.path();
}

}  // namespace
}  // namespace stationreg

namespace stationreg {
namespace {

TEST(Octree, OfACloudInMemoryKeyedByItsInputs) {
  const std::string dir = test::ScratchDir("octree_memory");
  const Cloud c = Room(30000, 9);
  OctreeBuildStats s;
  auto a = OpenOrBuildOctree(c, "station S1 inputs A", dir + "/s1.octree", SmallOptions(), nullptr, &s);
  EXPECT_FALSE(s.reused);
  EXPECT_EQ(a->points(), c.size());
  std::vector<int> seen(c.size(), 0);
  for (size_t i = 0; i < a->nodes().size(); ++i)
    for (const OctreePoint& p : a->ReadNode(int(i))) {
      ASSERT_LT(p.index, c.size());
      ++seen[p.index];
      EXPECT_EQ(Eigen::Vector3f(p.x, p.y, p.z), c.positions[p.index]);
    }
  EXPECT_TRUE(std::all_of(seen.begin(), seen.end(), [](int v) { return v == 1; }));
  OpenOrBuildOctree(c, "station S1 inputs A", dir + "/s1.octree", SmallOptions(), nullptr, &s);
  EXPECT_TRUE(s.reused);
  // Other inputs, or a cloud of another size under the same key: built again.
  OpenOrBuildOctree(c, "station S1 inputs B", dir + "/s1.octree", SmallOptions(), nullptr, &s);
  EXPECT_FALSE(s.reused);
  const Cloud d = Room(20000, 10);
  auto b = OpenOrBuildOctree(d, "station S1 inputs B", dir + "/s1.octree", SmallOptions(), nullptr, &s);
  EXPECT_FALSE(s.reused);
  EXPECT_EQ(b->points(), d.size());
}

}  // namespace
}  // namespace stationreg
