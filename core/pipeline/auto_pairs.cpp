// Candidate pairs from the stations' photos, starting poses and plane layouts (auto_pairs.h).
#include "core/pipeline/auto_pairs.h"

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <map>
#include <sstream>

#include "core/common/error.h"
#include "core/pipeline/pipeline.h"

namespace stationreg {
namespace {

using RowMatrixXf = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

std::string Fixed(double v, int prec) {
  std::ostringstream os;
  os.setf(std::ios::fixed);
  os.precision(prec);
  os << v;
  return os.str();
}

// All SURF descriptors of a station, one a row (empty when it has none).
RowMatrixXf StationDescriptors(const StationData* d) {
  if (!d || !d->has_features) return {};
  int rows = 0, cols = 0;
  for (const SurfFeatures& f : d->features.per_image) {
    if (f.descriptors.empty()) continue;
    rows += f.descriptors.rows;
    cols = f.descriptors.cols;
  }
  RowMatrixXf out(rows, cols);
  int r = 0;
  for (const SurfFeatures& f : d->features.per_image) {
    if (f.descriptors.empty() || f.descriptors.cols != cols) continue;
    for (int k = 0; k < f.descriptors.rows; ++k, ++r)
      for (int c = 0; c < cols; ++c) out(r, c) = f.descriptors.at<float>(k, c);
  }
  out.conservativeResize(r, cols);
  return out;
}

// Index of the nearest word for each row (ties: the lower index).
std::vector<int> Assign(const RowMatrixXf& x, const RowMatrixXf& words) {
  std::vector<int> out(x.rows(), 0);
  if (x.rows() == 0 || words.rows() == 0) return out;
  const Eigen::VectorXf wn = words.rowwise().squaredNorm();
  constexpr int kBlock = 2048;
  for (int b = 0; b < x.rows(); b += kBlock) {
    const int n = std::min<int>(kBlock, static_cast<int>(x.rows()) - b);
    // |x - w|^2 = |x|^2 + |w|^2 - 2 x.w; |x|^2 does not change the argmin.
    const RowMatrixXf dots = x.middleRows(b, n) * words.transpose();
    for (int i = 0; i < n; ++i) {
      int best = 0;
      float bd = wn[0] - 2 * dots(i, 0);
      for (int k = 1; k < words.rows(); ++k) {
        const float d = wn[k] - 2 * dots(i, k);
        if (d < bd) {
          bd = d;
          best = k;
        }
      }
      out[b + i] = best;
    }
  }
  return out;
}

// Lloyd's k-means from strided seeds; sums in sample order, so deterministic.
RowMatrixXf Vocabulary(const RowMatrixXf& sample, int words, int iterations) {
  const int n = static_cast<int>(sample.rows());
  const int k = std::min(words, n);
  RowMatrixXf centres(k, sample.cols());
  for (int i = 0; i < k; ++i) centres.row(i) = sample.row(static_cast<int>((static_cast<long>(i) * n) / k));
  for (int it = 0; it < iterations; ++it) {
    const std::vector<int> a = Assign(sample, centres);
    RowMatrixXf sum = RowMatrixXf::Zero(k, sample.cols());
    std::vector<int> count(k, 0);
    for (int i = 0; i < n; ++i) {
      sum.row(a[i]) += sample.row(i);
      ++count[a[i]];
    }
    for (int c = 0; c < k; ++c)
      if (count[c] > 0) centres.row(c) = sum.row(c) / static_cast<float>(count[c]);
  }
  return centres;
}

// Cosine similarity of L2-normalised vectors (0 when either is empty).
double Cosine(const Eigen::VectorXd& a, const Eigen::VectorXd& b) {
  if (a.size() == 0 || b.size() == 0 || a.size() != b.size()) return 0;
  return a.dot(b);
}

Eigen::VectorXd Normalised(Eigen::VectorXd v) {
  const double n = v.norm();
  if (!(n > 0)) return {};
  return v / n;
}

// Plane layout signature: 18 bins of the angle (0-90 deg) between pairs of vertical planes, 40 bins of
// the height difference (0-10 m) between pairs of horizontal planes, each pair weighted by the square
// root of the product of the areas. Independent of the station's pose.
Eigen::VectorXd PlaneSignature(const StationData* d) {
  if (!d || !d->has_planes || d->planes.size() < 2) return {};
  Eigen::VectorXd h = Eigen::VectorXd::Zero(18 + 40);
  const auto& P = d->planes;
  for (size_t i = 0; i < P.size(); ++i)
    for (size_t j = i + 1; j < P.size(); ++j) {
      const double w = std::sqrt(std::max(0.0, P[i].area_m2) * std::max(0.0, P[j].area_m2));
      if (P[i].vertical && P[j].vertical) {
        Eigen::Vector2d a(P[i].normal.x(), P[i].normal.y()), b(P[j].normal.x(), P[j].normal.y());
        if (a.norm() < 1e-9 || b.norm() < 1e-9) continue;
        const double c = std::abs(a.normalized().dot(b.normalized()));
        const double deg = std::acos(std::clamp(c, 0.0, 1.0)) * 180 / M_PI;  // 0..90
        h[std::min(17, static_cast<int>(deg / 5))] += w;
      } else if (P[i].horizontal && P[j].horizontal) {
        // Height of a horizontal plane: its centroid's z (the station frame is level to a few degrees).
        const double dz = std::abs(P[i].centroid.z() - P[j].centroid.z());
        if (dz < 10) h[18 + std::min(39, static_cast<int>(dz / 0.25))] += w;
      }
    }
  return Normalised(h);
}

// Range of a station's scanner: the farthest of a strided sample of its points from its origin.
double StationRange(const Station& st, const Eigen::Vector3d& origin) {
  double r = 0;
  const size_t step = std::max<size_t>(1, st.cloud.size() / 20000);
  for (size_t i = 0; i < st.cloud.size(); i += step)
    r = std::max(r, (st.cloud.positions[i].cast<double>() - origin).norm());
  return r;
}

// The k best other stations by score (ties: the lower index), among those with score > 0.
std::vector<int> TopK(const std::vector<double>& score, int self, int k) {
  std::vector<int> idx;
  for (int j = 0; j < static_cast<int>(score.size()); ++j)
    if (j != self && score[j] > 0) idx.push_back(j);
  std::stable_sort(idx.begin(), idx.end(), [&](int a, int b) { return score[a] > score[b]; });
  if (static_cast<int>(idx.size()) > k) idx.resize(k);
  return idx;
}

// Station b is one of a's k nearest stations (scanner to scanner, under the poses given) among those
// whose scanners lie within the sum of the two measured ranges (no point of one can be where the other
// looked otherwise; a range of 0 is unknown and passes).
struct Neighbour {
  int a = 0, b = 0;
  double distance_m = 0;
};
// `groups` (empty: every pose in one frame): stations whose poses lie in different frames are not compared.
std::vector<Neighbour> PoseNeighbours(const std::vector<std::optional<Eigen::Matrix4d>>& poses,
                                      const std::vector<Eigen::Vector3d>& origins, const std::vector<double>& range,
                                      int k, const std::vector<int>& groups = {}) {
  const int n = static_cast<int>(poses.size());
  std::vector<Neighbour> out;
  for (int i = 0; i < n; ++i) {
    const auto& wi = poses[i];
    if (!wi) continue;
    std::vector<double> score(n, 0.0), dist(n, 0.0);
    const Eigen::Vector3d oi = wi->topLeftCorner<3, 3>() * origins[i] + wi->topRightCorner<3, 1>();
    for (int j = 0; j < n; ++j) {
      const auto& wj = poses[j];
      if (j == i || !wj) continue;
      if (!groups.empty() && groups[i] != groups[j]) continue;
      const Eigen::Vector3d oj = wj->topLeftCorner<3, 3>() * origins[j] + wj->topRightCorner<3, 1>();
      dist[j] = (oi - oj).norm();
      const double reach = range[i] + range[j];
      if (reach > 0 && dist[j] > reach) continue;
      score[j] = 1.0 / (1.0 + dist[j]);
    }
    for (int j : TopK(score, i, k)) out.push_back({i, j, dist[j]});
  }
  return out;
}

}  // namespace

StationSummary SummariseStation(const Station& station, const StationData& data) {
  StationSummary s;
  s.prepared = true;
  s.descriptors = StationDescriptors(&data);
  const Eigen::VectorXd sig = PlaneSignature(&data);
  s.plane_signature.assign(sig.data(), sig.data() + sig.size());
  s.origin = data.origin;
  s.range_m = StationRange(station, data.origin);
  return s;
}

std::vector<PairCandidate> FindCandidatePairs(const Project& project, const std::vector<const StationData*>& data,
                                              const AutoPairOptions& options) {
  const int n = static_cast<int>(project.stations.size());
  if (static_cast<int>(data.size()) != n) throw InputError("auto pairs: one data entry per station is needed");
  std::vector<StationSummary> summaries(n);
  for (int i = 0; i < n; ++i)
    if (data[i]) summaries[i] = SummariseStation(project.stations[i], *data[i]);
  return FindCandidatePairs(project, summaries, options);
}

void AutoPairOptions::Check() const {
  if (photo_candidates < 0 || pose_candidates < 0 || plane_candidates < 0 || composed_candidates < 0 ||
      group_candidates < 0)
    throw InputError("auto pairs: candidates per station and group must be >= 0");
  if (photo_candidates + pose_candidates + plane_candidates < 1)
    throw InputError("auto pairs: at least one cue must propose candidates");
  if (vocabulary_words < 2) throw InputError("auto pairs: vocabulary_words must be >= 2");
  if (vocabulary_sample < vocabulary_words)
    throw InputError("auto pairs: vocabulary_sample must be >= vocabulary_words");
  if (vocabulary_iterations < 0) throw InputError("auto pairs: vocabulary_iterations must be >= 0");
}

StationCues ComputeStationCues(const std::vector<StationSummary>& summaries, const AutoPairOptions& options) {
  const int n = static_cast<int>(summaries.size());
  StationCues cues;
  cues.photos.resize(n);
  cues.planes.resize(n);
  // Photos: bag of visual words. Descriptors of another length than the first station's are not comparable:
  // left out.
  std::vector<const RowMatrixXf*> desc(n);
  const RowMatrixXf none;
  long total = 0;
  int cols = 0;
  for (int i = 0; i < n; ++i) {
    desc[i] = &summaries[i].descriptors;
    if (desc[i]->rows() == 0) continue;
    if (cols == 0) cols = static_cast<int>(desc[i]->cols());
    if (desc[i]->cols() != cols) desc[i] = &none;
    total += desc[i]->rows();
  }
  if (total >= options.vocabulary_words && cols > 0) {
    const long stride = std::max<long>(1, total / options.vocabulary_sample);
    RowMatrixXf sample(std::min<long>(total, total / stride + 1), cols);
    long g = 0, m = 0;
    for (int i = 0; i < n; ++i)
      for (int r = 0; r < desc[i]->rows(); ++r, ++g)
        if (g % stride == 0 && m < sample.rows()) sample.row(m++) = desc[i]->row(r);
    sample.conservativeResize(m, cols);
    const RowMatrixXf words = Vocabulary(sample, options.vocabulary_words, options.vocabulary_iterations);
    const int K = static_cast<int>(words.rows());
    std::vector<Eigen::VectorXd> tf(n);
    Eigen::VectorXd df = Eigen::VectorXd::Zero(K);
    int with_photos = 0;
    for (int i = 0; i < n; ++i) {
      if (desc[i]->rows() == 0) continue;
      ++with_photos;
      tf[i] = Eigen::VectorXd::Zero(K);
      for (int w : Assign(*desc[i], words)) tf[i][w] += 1;
      tf[i] /= static_cast<double>(desc[i]->rows());
      for (int k = 0; k < K; ++k) df[k] += tf[i][k] > 0 ? 1 : 0;
    }
    for (int i = 0; i < n; ++i) {
      if (tf[i].size() == 0) continue;
      Eigen::VectorXd v(K);
      for (int k = 0; k < K; ++k) v[k] = tf[i][k] * std::log((with_photos + 1.0) / (df[k] + 1.0));
      cues.photos[i] = Normalised(v);
    }
  }
  // Plane layout.
  for (int i = 0; i < n; ++i)
    cues.planes[i] = Eigen::Map<const Eigen::VectorXd>(summaries[i].plane_signature.data(),
                                                       static_cast<Eigen::Index>(summaries[i].plane_signature.size()));
  return cues;
}

std::vector<PairCandidate> FindCandidatePairs(const Project& project, const std::vector<StationSummary>& summaries,
                                              const AutoPairOptions& options) {
  options.Check();
  const int n = static_cast<int>(project.stations.size());
  if (static_cast<int>(summaries.size()) != n) throw InputError("auto pairs: one summary per station is needed");
  std::map<std::pair<int, int>, PairCandidate> found;
  auto propose = [&](int a, int b, const std::string& cue, double photo_score) {
    const int t = std::min(a, b), s = std::max(a, b);
    PairCandidate& c = found[{t, s}];
    c.target = project.stations[t].id;
    c.source = project.stations[s].id;
    c.score = std::max(c.score, photo_score);
    if (std::find(c.cues.begin(), c.cues.end(), cue) == c.cues.end()) c.cues.push_back(cue);
  };

  const StationCues cues = ComputeStationCues(summaries, options);

  // --- Photos: bag of visual words.
  if (options.photo_candidates > 0) {
    for (int i = 0; i < n; ++i) {
      if (cues.photos[i].size() == 0) continue;
      std::vector<double> score(n, 0.0);
      for (int j = 0; j < n; ++j)
        if (j != i) score[j] = Cosine(cues.photos[i], cues.photos[j]);
      for (int j : TopK(score, i, options.photo_candidates)) propose(i, j, "photos " + Fixed(score[j], 3), score[j]);
    }
  }

  // --- Starting poses.
  if (options.pose_candidates > 0) {
    std::vector<std::optional<Eigen::Matrix4d>> poses(n);
    std::vector<Eigen::Vector3d> origins(n);
    std::vector<double> range(n, 0.0);
    for (int i = 0; i < n; ++i) {
      poses[i] = project.stations[i].world_from_station;
      origins[i] = summaries[i].origin;
      if (poses[i] && summaries[i].prepared) range[i] = summaries[i].range_m;
    }
    for (const Neighbour& nb : PoseNeighbours(poses, origins, range, options.pose_candidates))
      propose(nb.a, nb.b, "poses " + Fixed(nb.distance_m, 1) + " m", 0);
  }

  // --- Plane layout.
  if (options.plane_candidates > 0) {
    for (int i = 0; i < n; ++i) {
      if (cues.planes[i].size() == 0) continue;
      std::vector<double> score(n, 0.0);
      for (int j = 0; j < n; ++j)
        if (j != i) score[j] = Cosine(cues.planes[i], cues.planes[j]);
      for (int j : TopK(score, i, options.plane_candidates)) propose(i, j, "planes " + Fixed(score[j], 3), 0);
    }
  }

  std::vector<PairCandidate> out;
  for (auto& [key, c] : found) out.push_back(std::move(c));
  return out;
}

std::vector<PairCandidate> FindComposedCandidates(const Project& project,
                                                  const std::vector<std::optional<Eigen::Matrix4d>>& world_from_station,
                                                  const std::vector<Eigen::Vector3d>& origins,
                                                  const std::vector<double>& ranges_m,
                                                  const std::set<std::pair<std::string, std::string>>& tried,
                                                  const AutoPairOptions& options, const std::vector<int>& groups) {
  options.Check();
  const int n = static_cast<int>(project.stations.size());
  if (static_cast<int>(world_from_station.size()) != n || static_cast<int>(origins.size()) != n ||
      static_cast<int>(ranges_m.size()) != n)
    throw InputError("auto pairs: one composed pose, scanner origin and range per station is needed");
  if (!groups.empty() && static_cast<int>(groups.size()) != n)
    throw InputError("auto pairs: one group per station is needed");
  std::map<std::pair<int, int>, PairCandidate> found;
  if (options.composed_candidates <= 0) return {};
  for (const Neighbour& nb :
       PoseNeighbours(world_from_station, origins, ranges_m, options.composed_candidates, groups)) {
    const int t = std::min(nb.a, nb.b), s = std::max(nb.a, nb.b);
    const std::string &tid = project.stations[t].id, &sid = project.stations[s].id;
    if (tried.count({tid, sid}) || tried.count({sid, tid})) continue;
    PairCandidate& c = found[{t, s}];
    const std::string cue = "composed poses " + Fixed(nb.distance_m, 1) + " m";
    if (c.cues.empty()) {
      c.target = tid;
      c.source = sid;
      c.round = 2;
      c.start = InverseRigid(*world_from_station[t]) * *world_from_station[s];
      c.cues.push_back(cue);
    }
  }
  std::vector<PairCandidate> out;
  for (auto& [key, c] : found) out.push_back(std::move(c));
  return out;
}

std::vector<PairCandidate> FindGroupCandidates(const Project& project, const StationCues& cues,
                                               const std::vector<int>& groups,
                                               const std::set<std::pair<std::string, std::string>>& tried,
                                               const AutoPairOptions& options) {
  options.Check();
  const int n = static_cast<int>(project.stations.size());
  if (static_cast<int>(cues.photos.size()) != n || static_cast<int>(cues.planes.size()) != n)
    throw InputError("auto pairs: one photo and one plane cue entry per station is needed");
  if (static_cast<int>(groups.size()) != n) throw InputError("auto pairs: one group per station is needed");
  if (options.group_candidates <= 0) return {};
  // The groups in the order of their earliest station; members in project order.
  std::vector<int> order;
  std::map<int, std::vector<int>> members;
  for (int i = 0; i < n; ++i) {
    if (!members.count(groups[i])) order.push_back(groups[i]);
    members[groups[i]].push_back(i);
  }
  std::map<std::pair<int, int>, PairCandidate> found;
  struct Scored {
    double score;
    int t, s;
  };
  for (const int g : order) {
    const std::vector<int>& in = members[g];
    for (const bool photos : {true, false}) {
      const std::vector<Eigen::VectorXd>& v = photos ? cues.photos : cues.planes;
      std::vector<Scored> pairs;
      for (const int i : in) {
        if (v[i].size() == 0) continue;
        for (int j = 0; j < n; ++j) {
          if (groups[j] == g || v[j].size() == 0) continue;
          const int t = std::min(i, j), s = std::max(i, j);
          const std::string &tid = project.stations[t].id, &sid = project.stations[s].id;
          if (tried.count({tid, sid}) || tried.count({sid, tid})) continue;
          const double score = Cosine(v[i], v[j]);
          if (score > 0) pairs.push_back({score, t, s});
        }
      }
      // The best first; ties: the earlier pair in project order.
      std::sort(pairs.begin(), pairs.end(), [](const Scored& a, const Scored& b) {
        if (a.score != b.score) return a.score > b.score;
        return std::make_pair(a.t, a.s) < std::make_pair(b.t, b.s);
      });
      if (static_cast<int>(pairs.size()) > options.group_candidates) pairs.resize(options.group_candidates);
      for (const Scored& p : pairs) {
        PairCandidate& c = found[{p.t, p.s}];
        c.target = project.stations[p.t].id;
        c.source = project.stations[p.s].id;
        c.round = 3;
        if (photos) c.score = std::max(c.score, p.score);
        const std::string cue = (photos ? "group photos " : "group planes ") + Fixed(p.score, 3);
        if (std::find(c.cues.begin(), c.cues.end(), cue) == c.cues.end()) c.cues.push_back(cue);
      }
    }
  }
  std::vector<PairCandidate> out;
  for (auto& [key, c] : found) out.push_back(std::move(c));
  return out;
}

}  // namespace stationreg
