#pragma once
// Out-of-core level of detail of a station's cloud: an octree (the Potree/Entwine idea) built once by
// streaming the cloud file, stored in one cache file, and read node by node while the view moves.
//
// Every point of the cloud is in exactly one node. A node keeps at most one point per cell of a grid of
// `grid` cells along its cube's edge (the first such point in file order) and passes the others to its
// eight children, so a node and its ancestors together are an even subsample of the node's cube whose
// spacing halves with each level; a node with few points (`leaf_points`) keeps them all. Points are
// stored at the cloud's own precision (station frame, single precision, with the file's shift) and
// carry their index in the cloud, so that picking and per-point attributes (planes) stay exact.
//
// The cache file is keyed by the text of everything that decides it (the cloud file's resolved path,
// size and modification time, and the build options); the key is stored in the file and compared on
// open. Every count in the file is bounded by the file's size before anything is allocated; the node
// table carries a checksum checked on open, and each node's points a checksum checked on each read.
// A missing, stale or damaged file is rebuilt, never used. Files are written atomically.
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <condition_variable>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "core/common/progress.h"
#include "core/station/cloud.h"

namespace stationreg {

struct OctreeOptions {
  int grid = 128;                  // cells along a node's edge: an inner node keeps one point per cell
  size_t node_points = 65536;      // at most this many points kept by an inner node
  size_t leaf_points = 40000;      // a node with no more points than this is a leaf holding them all
  int max_depth = 20;              // nodes at this depth hold all their points (duplicates)
  size_t memory_points = 4000000;  // points held at once while building; the rest spill to scratch files
  void Check() const;              // throws InputError naming the bad field
  std::string KeyText() const;
};

// One point as stored (20 bytes): position in the station frame (as Cloud::positions), colour,
// intensity mapped to 20..255 over the cloud's 2nd to 98th percentile (150 without intensity), and
// the point's index in the station's cloud.
struct OctreePoint {
  float x, y, z;
  uint8_t r, g, b, intensity;
  uint32_t index;
};
static_assert(sizeof(OctreePoint) == 20, "octree point record is 20 bytes");

struct OctreeNode {
  Eigen::Vector3f lo = Eigen::Vector3f::Zero();  // cube corner, station frame
  float size = 0;                                // cube edge
  int depth = 0;
  int32_t parent = -1;
  std::array<int32_t, 8> children{-1, -1, -1, -1, -1, -1, -1, -1};
  uint64_t first = 0;  // first point record
  uint32_t count = 0;
  uint64_t checksum = 0;
};

struct OctreeBuildStats {
  bool reused = false;       // the cache file was valid and used
  std::string rebuilt_why;   // why the cache file was not used (empty when reused)
  double build_seconds = 0;  // wall time of the build (0 when reused)
  size_t points = 0, nodes = 0;
  int spill_passes = 0;  // streaming passes over scratch files (0: the cloud fitted in memory)
};

class OctreeFile {
 public:
  // Opens the cache file at `path` when it is valid and was built for `key`; null otherwise, with the
  // reason in *why (missing, other key, damaged: what and where).
  static std::shared_ptr<OctreeFile> Open(const std::string& path, const std::string& key, std::string* why);
  ~OctreeFile();
  OctreeFile(const OctreeFile&) = delete;
  OctreeFile& operator=(const OctreeFile&) = delete;

  const std::string& path() const { return path_; }
  const std::vector<OctreeNode>& nodes() const { return nodes_; }
  size_t points() const { return points_; }
  int grid() const { return grid_; }
  bool has_colour() const { return has_colour_; }
  bool has_intensity() const { return has_intensity_; }
  const Eigen::Vector3d& shift() const { return shift_; }
  // The node's points (thread-safe). Throws InputError naming the file and node when its records fail
  // their checksum or hold an index beyond the cloud.
  std::vector<OctreePoint> ReadNode(int node) const;

 private:
  OctreeFile() = default;
  std::string path_;
  int fd_ = -1;
  uint64_t data_offset_ = 0;
  size_t points_ = 0;
  int grid_ = 0;
  bool has_colour_ = false, has_intensity_ = false;
  Eigen::Vector3d shift_ = Eigen::Vector3d::Zero();
  std::vector<OctreeNode> nodes_;
};

// The key text of the octree of `cloud_path` as the file is now (throws InputError when it cannot be
// read).
std::string OctreeKey(const std::string& cloud_path, const OctreeOptions& options);
// Builds the octree of the cloud file into `octree_path` (atomically; scratch files beside it are
// removed). `job` gets progress and may cancel (then nothing is written). Throws InputError for an
// unreadable cloud or an unwritable folder.
void BuildOctree(const std::string& cloud_path, const std::string& octree_path, const OctreeOptions& options,
                 JobControl* job = nullptr, OctreeBuildStats* stats = nullptr);
// The cached octree when it is valid for the cloud file as it is now, else a new build.
std::shared_ptr<OctreeFile> OpenOrBuildOctree(const std::string& cloud_path, const std::string& octree_path,
                                              const OctreeOptions& options, JobControl* job = nullptr,
                                              OctreeBuildStats* stats = nullptr);

// The octree of a cloud held in memory (a station's loaded and coloured cloud), keyed by the text of
// the inputs that decided that cloud (`inputs_key`, e.g. StationCache::BaseKey) and the options; the
// cached file is used when it was built for that key and holds as many points as the cloud.
std::string CloudOctreeKey(const std::string& inputs_key, const OctreeOptions& options);
std::shared_ptr<OctreeFile> OpenOrBuildOctree(const Cloud& cloud, const std::string& inputs_key,
                                              const std::string& octree_path, const OctreeOptions& options,
                                              JobControl* job = nullptr, OctreeBuildStats* stats = nullptr);

// Which nodes to draw for a camera.
struct OctreeCamera {
  Eigen::Matrix4d clip_from_world = Eigen::Matrix4d::Identity();  // OpenGL clip space (-w..w)
  Eigen::Vector3d eye = Eigen::Vector3d::Zero();
  double pixels_per_radian = 500;  // view height / 2 / tan(vertical view angle / 2)
};
struct OctreeInView {
  const OctreeFile* octree = nullptr;
  Eigen::Matrix4d world_from_station = Eigen::Matrix4d::Identity();
};
struct SelectedNode {
  int tree = 0, node = 0;
  double priority = 0;  // projected radius in pixels (larger first)
};
// The nodes to draw, largest on screen first, within `budget_points` (each tree's root in view always,
// even when it alone exceeds the budget): every selected node's parent is
// selected, nodes wholly outside the view are not, and a node is refined (its children considered)
// only while its point spacing on screen exceeds `spacing_px`. Deterministic (ties: tree, then node).
std::vector<SelectedNode> SelectOctreeNodes(const std::vector<OctreeInView>& trees, const OctreeCamera& camera,
                                            size_t budget_points, double spacing_px = 1.0);

// Reads nodes on a worker thread, in the order last wanted, keeping what it read within a memory
// budget (nodes no longer wanted go first, least recently wanted first). Never blocks the caller on
// the disk except in Fetch.
class OctreeLoader {
 public:
  using Points = std::shared_ptr<const std::vector<OctreePoint>>;
  explicit OctreeLoader(size_t budget_bytes);
  ~OctreeLoader();
  OctreeLoader(const OctreeLoader&) = delete;
  OctreeLoader& operator=(const OctreeLoader&) = delete;

  // Registers a tree; returns its id (the `tree` of SelectedNode). Remove drops its nodes.
  int AddTree(std::shared_ptr<OctreeFile> tree);
  void RemoveTree(int tree);
  void SetBudget(size_t budget_bytes);
  size_t budget() const;
  // Replaces what is wanted (in priority order).
  void Want(const std::vector<SelectedNode>& nodes);
  // The node's points when read, else null.
  Points Get(int tree, int node) const;
  // Reads the node now on the calling thread when it is not in memory (kept when within the budget).
  // Null when the tree is unknown or the node damaged (see error()).
  Points Fetch(int tree, int node);
  // Blocks until every wanted node that fits the budget is read (tests, benchmarks); false on timeout.
  bool WaitIdle(double seconds);
  size_t resident_bytes() const;
  size_t resident_nodes() const;
  // Whether reading the node failed (it is not read again).
  bool Failed(int tree, int node) const;
  // The first read error (a damaged node), empty when none.
  std::string error() const;

 private:
  void Run();
  bool NextLocked(int* tree, int* node);
  void InsertLocked(int tree, int node, Points pts);
  mutable std::mutex mutex_;
  std::condition_variable wake_, idle_;
  std::vector<std::shared_ptr<OctreeFile>> trees_;
  std::vector<SelectedNode> wanted_;
  struct Entry {
    Points points;
    uint64_t last_wanted = 0;
  };
  std::map<std::pair<int, int>, Entry> loaded_;
  std::map<std::pair<int, int>, bool> failed_;
  uint64_t generation_ = 0, stalled_ = ~uint64_t(0);
  size_t budget_ = 0, resident_ = 0;
  bool busy_ = false, stop_ = false;
  std::string error_;
  std::thread worker_;
};

}  // namespace stationreg
