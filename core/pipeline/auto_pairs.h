#pragma once
// Automatic pairs ("pairs": "auto", register --pairs auto): candidate pairs proposed by cheap per-station
// cues, each then verified by the pairwise registration. Bounded candidates per station keep the work
// close to linear in the number of stations.
//
// Cues:
// - photos: a global image descriptor per station, a bag of visual words over the station's SURF
//   descriptors (vocabulary: k-means over an evenly strided sample of every station's descriptors, in
//   project order, seeded by strided picks: deterministic), tf-idf weighted, cosine similarity; each
//   station proposes its photo_candidates most similar stations.
// - poses: when both stations have a starting world_from_station, each station proposes its
//   pose_candidates nearest stations within the sum of their measured ranges (the farthest point of
//   each cloud from its scanner).
// - planes: a pose-free signature of the plane layout (angles between the vertical planes, height
//   differences between the horizontal ones, area weighted), cosine similarity; each station proposes
//   its plane_candidates most similar stations.
// Second round (composed_candidates > 0): once the first round's accepted links have composed the
// stations' poses (each group of stations they join in its own frame, from its own reference), each
// station with a pose proposes its composed_candidates nearest stations of its group under those poses,
// by the same test as the starting-pose cue (scanners within the sum of the stations' measured ranges);
// the pairs the first round did not try are verified by the pairwise registration starting from the
// relative pose the composed poses give.
// Third round (group_candidates > 0): each group of stations the links of the first two rounds join, and
// each station no link joins, proposes its group_candidates best pairs to stations outside it that no
// earlier round tried, by photo similarity and (as many again) by plane-layout similarity: the same
// scores as the first round's cues, ranked over the group's pairs to the rest of the site instead of each
// station's own best few, so a group whose stations' best matches all lie elsewhere on a repetitive site
// still proposes its joining pairs. Verified by the pairwise registration from its coarse step (no pose
// relates two groups). The poses those links compose then propose as in the second round (round 4).
#include <Eigen/Core>
#include <optional>
#include <set>
#include <string>
#include <utility>
#include <vector>

namespace stationreg {

struct Project;
struct Station;
struct StationData;

struct AutoPairOptions {
  int photo_candidates = 4;  // per station
  int pose_candidates = 4;   // per station
  int plane_candidates = 2;  // per station
  // Per station in the second round, from the composed poses; 0: no second round.
  int composed_candidates = 4;
  // Per group of linked stations (and per station no link joins) and cue (photos, planes) in the third
  // round, to stations outside the group; 0: no third round.
  int group_candidates = 4;
  int vocabulary_words = 256;
  int vocabulary_sample = 20000;  // descriptors the vocabulary is built from (strided over all stations)
  int vocabulary_iterations = 8;  // k-means (Lloyd) iterations
  void Check() const;
};

struct PairCandidate {
  std::string target, source;     // target: the earlier of the two in the project's station order
  double score = 0;               // photo similarity (0 when the photos did not propose it)
  std::vector<std::string> cues;  // what proposed it, e.g. "photos 0.412", "poses 6.2 m", "planes 0.88"
  // 1: the stations' own cues; 2: the poses the first round's links composed ("composed poses 6.2 m");
  // 3: the cues' scores between groups of linked stations ("group photos 0.310", "group planes 0.950");
  // 4: the poses composed once the third round's links joined groups ("composed poses 6.2 m").
  int round = 1;
  // Rounds 2 and 4: target_from_source in the file frames as the composed poses give it; the pair's
  // registration starts from it.
  std::optional<Eigen::Matrix4d> start;
};

// What the candidate search needs of one station: a few hundred kilobytes beside a cloud of hundreds of
// megabytes, so that planning a site holds these and not every station's cloud (the preparation cache
// keeps them as their own entry).
struct StationSummary {
  bool prepared = false;  // false: only the station's pose (if any) can propose it
  // Every SURF descriptor of the station's photos, one a row (empty without photos or features).
  Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> descriptors;
  std::vector<double> plane_signature;               // the plane layout signature (empty with fewer than two planes)
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();  // scanner position in the station frame
  double range_m = 0;                                // farthest point from the scanner (strided sample)
};

// What the photo and plane cues compare, one entry a station (empty: the station has none): its tf-idf
// bag-of-words vector over the site's vocabulary (built from every station's descriptors) and its plane
// layout signature, both L2-normalised; their dot products are the cues' similarities.
struct StationCues {
  std::vector<Eigen::VectorXd> photos;
  std::vector<Eigen::VectorXd> planes;
};

// The summary of a station as `data` and its cloud hold it (features and planes where `data` has them).
StationSummary SummariseStation(const Station& station, const StationData& data);

// The candidates, ordered by (target, source) in the project's station order, no duplicates. `summaries[i]`:
// station i's summary. Deterministic.
std::vector<PairCandidate> FindCandidatePairs(const Project& project, const std::vector<StationSummary>& summaries,
                                              const AutoPairOptions& options);
// The second round: `world_from_station[i]` station i's composed pose (none: not registered), `origins[i]`
// and `ranges_m[i]` its scanner position and measured range (StationSummary's; range 0: unknown, any distance
// passes). Pairs in `tried` (target, source ids as the first round ordered them) are left out. Ordered by
// (target, source) in the project's station order, each with round 2 and its start. `groups[i]`: the frame
// station i's pose is composed in (each group of stations the links join has its own, from its own reference);
// only stations of one group are compared. Empty: every pose in one frame. Deterministic.
std::vector<PairCandidate> FindComposedCandidates(const Project& project,
                                                  const std::vector<std::optional<Eigen::Matrix4d>>& world_from_station,
                                                  const std::vector<Eigen::Vector3d>& origins,
                                                  const std::vector<double>& ranges_m,
                                                  const std::set<std::pair<std::string, std::string>>& tried,
                                                  const AutoPairOptions& options, const std::vector<int>& groups = {});
// The cues' vectors of every station (`summaries[i]`: station i's), as FindCandidatePairs compares them.
// Deterministic.
StationCues ComputeStationCues(const std::vector<StationSummary>& summaries, const AutoPairOptions& options);
// The third round: `groups[i]` the group of station i (the stations the links join; a station no link joins has
// a group of its own). Each group proposes its options.group_candidates best pairs (one of its stations, one
// outside it) by photo similarity and as many by plane similarity, among the pairs not in `tried` and with a
// similarity above 0 (ties: the earlier stations in project order). Ordered by (target, source) in the project's
// station order, each with round 3 and cues "group photos 0.310" / "group planes 0.950"; score: the photo
// similarity. Deterministic.
std::vector<PairCandidate> FindGroupCandidates(const Project& project, const StationCues& cues,
                                               const std::vector<int>& groups,
                                               const std::set<std::pair<std::string, std::string>>& tried,
                                               const AutoPairOptions& options);
// The same from prepared data: `data[i]` station i's data, or nullptr when not prepared.
std::vector<PairCandidate> FindCandidatePairs(const Project& project, const std::vector<const StationData*>& data,
                                              const AutoPairOptions& options);

}  // namespace stationreg
