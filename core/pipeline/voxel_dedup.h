#pragma once
// Voxel de-duplication for the merged export. Every point is offered once with its voxel key and a
// score; per voxel the point with the smallest score wins, ties going to the smallest point number,
// so the winners do not depend on the order of the offers.
//
// Memory stays small whatever the size of the site: offers are spread over 256 buckets by a hash of
// the key and kept in fixed-size chunks; full chunks go to a scratch file (16 bytes a point). The
// winners are then chosen one group of buckets at a time, with a hash table sized to that group, and
// returned as one flag per point. The scratch file is created only when a bucket overflows its
// first chunk, and never outlives the object (on POSIX it is unlinked as soon as it is open).
#include <cstdint>
#include <fstream>
#include <string>
#include <vector>

#include "core/common/progress.h"

namespace stationreg {

struct VoxelDedupLimits {
  size_t chunk_records = 2048;    // offers of one bucket held in memory before they go to the scratch file
  size_t group_records = 786432;  // offers per group of buckets: a table of at most 2^20 slots (16 MB)
};

class VoxelDeduplicator {
 public:
  // `scratch_path`: the scratch file to use if needed; `owner`: named in error messages (the export's output).
  VoxelDeduplicator(std::string scratch_path, std::string owner, VoxelDedupLimits limits = VoxelDedupLimits());
  ~VoxelDeduplicator();
  VoxelDeduplicator(const VoxelDeduplicator&) = delete;
  VoxelDeduplicator& operator=(const VoxelDeduplicator&) = delete;

  void Offer(uint64_t key, float score, uint32_t point);
  // One flag per point number in [0, points): whether it won its voxel. Every offered point number must
  // be below `points`. Called once, after the last offer; it frees the offers and the scratch file.
  std::vector<bool> Winners(size_t points, JobControl* job = nullptr);

  size_t offered() const { return offered_; }
  bool spilled() const { return chunks_written_ > 0; }

 private:
  struct Record {
    uint64_t key;
    float score;
    uint32_t point;
  };
  struct Bucket {
    std::vector<Record> tail;      // offers not yet in the scratch file
    std::vector<uint64_t> chunks;  // its full chunks in the scratch file, by chunk number
    size_t spilled_records = 0;
    size_t count() const { return tail.size() + spilled_records; }
  };
  static constexpr int kBucketBits = 8;

  void Spill(Bucket& b);
  void OpenScratch();
  void CloseScratch();

  std::string scratch_path_, owner_;
  VoxelDedupLimits limits_;
  std::vector<Bucket> buckets_;
  std::fstream scratch_;
  bool scratch_unlinked_ = false;
  uint64_t chunks_written_ = 0;
  size_t offered_ = 0;
  bool done_ = false;
};

}  // namespace stationreg
