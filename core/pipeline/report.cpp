#include "core/pipeline/report.h"

#include <algorithm>
#include <cmath>
#include <ctime>
#include <filesystem>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "core/common/atomic_file.h"
#include "core/common/error.h"

namespace stationreg {
namespace {

std::string Esc(const std::string& s) {
  std::string o;
  for (char c : s) {
    switch (c) {
      case '&': o += "&amp;"; break;
      case '<': o += "&lt;"; break;
      case '>': o += "&gt;"; break;
      case '"': o += "&quot;"; break;
      case '\'': o += "&#39;"; break;
      default: o += c;
    }
  }
  return o;
}

std::string F(double v, int prec) {
  if (!std::isfinite(v)) return "-";
  std::ostringstream os;
  os.setf(std::ios::fixed);
  os.precision(prec);
  os << v;
  return os.str();
}

std::string Base64(const std::vector<uchar>& data) {
  static const char* t = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((data.size() + 2) / 3 * 4);
  size_t i = 0;
  for (; i + 2 < data.size(); i += 3) {
    const uint32_t v = (uint32_t(data[i]) << 16) | (uint32_t(data[i + 1]) << 8) | data[i + 2];
    out += t[(v >> 18) & 63];
    out += t[(v >> 12) & 63];
    out += t[(v >> 6) & 63];
    out += t[v & 63];
  }
  if (i + 1 == data.size()) {
    const uint32_t v = uint32_t(data[i]) << 16;
    out += t[(v >> 18) & 63];
    out += t[(v >> 12) & 63];
    out += "==";
  } else if (i + 2 == data.size()) {
    const uint32_t v = (uint32_t(data[i]) << 16) | (uint32_t(data[i + 1]) << 8);
    out += t[(v >> 18) & 63];
    out += t[(v >> 12) & 63];
    out += t[(v >> 6) & 63];
    out += '=';
  }
  return out;
}

cv::Mat ToBgr(const cv::Mat& m) {
  if (m.empty()) return m;
  cv::Mat out;
  if (m.channels() == 1) cv::cvtColor(m, out, cv::COLOR_GRAY2BGR);
  else if (m.channels() == 4) cv::cvtColor(m, out, cv::COLOR_BGRA2BGR);
  else out = m.clone();
  if (out.depth() != CV_8U) out.convertTo(out, CV_8U);
  return out;
}

// The photo pair with the most matches, side by side, matches drawn: inliers green, outliers red.
std::string MatchImage(const Station& T, const Station& S, const CoarseResult& c, const ReportOptions& ro,
                       std::string* caption) {
  if (c.image_matches.empty()) return "";
  std::map<std::pair<int, int>, int> count;
  for (const ImageMatch& m : c.image_matches) ++count[{m.target_image, m.source_image}];
  auto best =
      std::max_element(count.begin(), count.end(), [](const auto& a, const auto& b) { return a.second < b.second; });
  const int ti = best->first.first, si = best->first.second;
  if (ti < 0 || si < 0 || ti >= static_cast<int>(T.images.size()) || si >= static_cast<int>(S.images.size())) return "";
  const cv::Mat a = ToBgr(T.images[ti].image), b = ToBgr(S.images[si].image);
  if (a.empty() || b.empty()) return "";
  const int h = std::max(a.rows, b.rows);
  cv::Mat canvas(h, a.cols + b.cols, CV_8UC3, cv::Scalar(40, 40, 40));
  a.copyTo(canvas(cv::Rect(0, 0, a.cols, a.rows)));
  b.copyTo(canvas(cv::Rect(a.cols, 0, b.cols, b.rows)));
  std::vector<const ImageMatch*> sel;
  for (const ImageMatch& m : c.image_matches)
    if (m.target_image == ti && m.source_image == si) sel.push_back(&m);
  std::stable_sort(sel.begin(), sel.end(),
                   [](const ImageMatch* x, const ImageMatch* y) { return x->inlier > y->inlier; });
  int inl = 0, outl = 0;
  for (const ImageMatch* m : sel) (m->inlier ? inl : outl)++;
  const size_t drawn = std::min<size_t>(sel.size(), static_cast<size_t>(ro.max_match_lines));
  const int thick = std::max(1, canvas.cols / 1200);
  // Outliers first so inliers stay visible on top.
  for (int pass = 0; pass < 2; ++pass) {
    for (size_t k = 0; k < drawn; ++k) {
      const ImageMatch& m = *sel[k];
      if (m.inlier != (pass == 1)) continue;
      const cv::Scalar col = m.inlier ? cv::Scalar(60, 220, 60) : cv::Scalar(50, 50, 230);
      const cv::Point2f pa(m.target_x, m.target_y), pb(m.source_x + a.cols, m.source_y);
      cv::line(canvas, pa, pb, col, thick, cv::LINE_AA);
      cv::circle(canvas, pa, 3 * thick, col, thick, cv::LINE_AA);
      cv::circle(canvas, pb, 3 * thick, col, thick, cv::LINE_AA);
    }
  }
  if (canvas.cols > ro.max_image_width) {
    const double s = static_cast<double>(ro.max_image_width) / canvas.cols;
    cv::resize(canvas, canvas, cv::Size(), s, s, cv::INTER_AREA);
  }
  std::vector<uchar> jpg;
  cv::imencode(".jpg", canvas, jpg, {cv::IMWRITE_JPEG_QUALITY, ro.jpeg_quality});
  std::ostringstream cap;
  cap << "target image " << ti << " (" << Esc(T.id) << ", left) and source image " << si << " (" << Esc(S.id)
      << ", right): " << sel.size() << " matches, " << inl << " coarse inliers (green), " << outl << " outliers (red)";
  if (drawn < sel.size()) cap << "; " << drawn << " drawn";
  *caption = cap.str();
  return "data:image/jpeg;base64," + Base64(jpg);
}

// Two overlaid histograms (before: grey, after: blue) of signed distances in millimetres.
std::string HistogramSvg(const std::vector<float>& before, const std::vector<float>& after) {
  if (before.empty() && after.empty()) return "";
  std::vector<float> all = before;
  all.insert(all.end(), after.begin(), after.end());
  std::vector<float> absd;
  for (float v : all) absd.push_back(std::abs(v));
  std::sort(absd.begin(), absd.end());
  double range = absd[std::min(absd.size() - 1, static_cast<size_t>(0.98 * absd.size()))] * 1000.0;
  range = std::max(range, 1.0);
  const int bins = 41;
  auto hist = [&](const std::vector<float>& v) {
    std::vector<int> h(bins, 0);
    for (float d : v) {
      const double mm = d * 1000.0;
      int b = static_cast<int>(std::floor((mm + range) / (2 * range) * bins));
      b = std::clamp(b, 0, bins - 1);
      ++h[b];
    }
    return h;
  };
  const auto hb = hist(before), ha = hist(after);
  const int maxc = std::max(*std::max_element(hb.begin(), hb.end()), *std::max_element(ha.begin(), ha.end()));
  const int W = 560, H = 200, L = 40, B = 30;
  std::ostringstream s;
  s << "<svg xmlns='http://www.w3.org/2000/svg' width='" << W << "' height='" << H + B + 10
    << "' font-size='11' font-family='sans-serif'>";
  const double bw = static_cast<double>(W - L - 10) / bins;
  auto bars = [&](const std::vector<int>& h, const char* colour, double opacity) {
    for (int i = 0; i < bins; ++i) {
      if (!h[i]) continue;
      const double bh = static_cast<double>(h[i]) / std::max(1, maxc) * H;
      s << "<rect x='" << F(L + i * bw, 1) << "' y='" << F(10 + H - bh, 1) << "' width='" << F(bw - 1, 1)
        << "' height='" << F(bh, 1) << "' fill='" << colour << "' fill-opacity='" << opacity << "'/>";
    }
  };
  bars(hb, "#999", 0.7);
  bars(ha, "#1f6fd1", 0.75);
  s << "<line x1='" << L << "' y1='" << 10 + H << "' x2='" << W - 10 << "' y2='" << 10 + H << "' stroke='#333'/>";
  for (int k = -2; k <= 2; ++k) {
    const double x = L + (W - L - 10) * (0.5 + k * 0.25);
    s << "<line x1='" << F(x, 1) << "' y1='" << 10 + H << "' x2='" << F(x, 1) << "' y2='" << 14 + H
      << "' stroke='#333'/><text x='" << F(x, 1) << "' y='" << 26 + H << "' text-anchor='middle'>"
      << F(range * k * 0.5, 1) << "</text>";
  }
  s << "<text x='" << W / 2 << "' y='" << H + B + 8 << "' text-anchor='middle'>point-to-plane distance, mm "
    << "(grey: before the fine step, blue: after)</text>";
  s << "<text x='4' y='20'>" << maxc << "</text></svg>";
  return s.str();
}

// Horizontal bars for the translation and rotation strength of each axis (0 to 1).
std::string StrengthSvg(const std::array<double, 3>& t, const std::array<double, 3>& r, double min_strength) {
  const int W = 420, row = 18;
  std::ostringstream s;
  s << "<svg xmlns='http://www.w3.org/2000/svg' width='" << W << "' height='" << row * 7 + 10
    << "' font-size='11' font-family='sans-serif'>";
  const char* names[] = {"x", "y", "z"};
  int y = 4;
  for (int part = 0; part < 2; ++part) {
    const auto& v = part == 0 ? t : r;
    s << "<text x='0' y='" << y + 12 << "' font-weight='bold'>" << (part == 0 ? "translation" : "rotation")
      << "</text>";
    y += row;
    for (int i = 0; i < 3; ++i) {
      const double w = std::clamp(v[i], 0.0, 1.0) * 300;
      const char* col = v[i] < min_strength ? "#d33" : "#3a3";
      s << "<text x='20' y='" << y + 12 << "'>" << names[i] << "</text><rect x='40' y='" << y + 2
        << "' width='300' height='12' fill='#eee'/><rect x='40' y='" << y + 2 << "' width='" << F(w, 1)
        << "' height='12' fill='" << col << "'/><text x='350' y='" << y + 12 << "'>" << F(v[i], 2) << "</text>";
      y += row;
    }
  }
  const double mx = 40 + 300 * std::clamp(min_strength, 0.0, 1.0);
  s << "<line x1='" << F(mx, 1) << "' y1='0' x2='" << F(mx, 1) << "' y2='" << y
    << "' stroke='#d33' stroke-dasharray='3,3'/>";
  s << "</svg>";
  return s.str();
}

// The stations (at their registered positions, seen from above; on a circle when not all are
// registered) and the pairs: green ok, red failed, orange flagged by the loop check.
std::string GraphSvg(const Project& project, const ProjectResult& result) {
  const int n = static_cast<int>(project.stations.size());
  std::vector<Eigen::Vector2d> pos(n);
  bool all = true;
  for (int i = 0; i < n; ++i) {
    auto it = result.stations.find(project.stations[i].id);
    if (it == result.stations.end() || !it->second.world_from_station) {
      all = false;
      break;
    }
    pos[i] = it->second.world_from_station->block<2, 1>(0, 3);
  }
  if (all && n > 1) {
    Eigen::Vector2d lo = pos[0], hi = pos[0];
    for (const auto& p : pos) {
      lo = lo.cwiseMin(p);
      hi = hi.cwiseMax(p);
    }
    if ((hi - lo).maxCoeff() < 1e-6) all = false;
  }
  if (!all || n <= 1) {
    for (int i = 0; i < n; ++i) {
      const double a = 2 * M_PI * i / std::max(1, n) - M_PI / 2;
      pos[i] = Eigen::Vector2d(std::cos(a), -std::sin(a));
    }
  }
  Eigen::Vector2d lo = pos.empty() ? Eigen::Vector2d::Zero() : pos[0], hi = lo;
  for (const auto& p : pos) {
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  const int W = 640, H = 420, M = 50;
  const double span = std::max({(hi - lo).x(), (hi - lo).y(), 1e-9});
  auto px = [&](const Eigen::Vector2d& p) {
    const double s = std::min(W - 2 * M, H - 2 * M) / span;
    const Eigen::Vector2d c = (lo + hi) / 2;
    return Eigen::Vector2d(W / 2 + (p.x() - c.x()) * s, H / 2 - (p.y() - c.y()) * s);
  };
  std::ostringstream s;
  s << "<svg xmlns='http://www.w3.org/2000/svg' width='" << W << "' height='" << H
    << "' font-family='sans-serif' font-size='12' style='background:#fafafa;border:1px solid #ddd'>";
  for (const PairResult& p : result.pairs) {
    const int a = project.FindStation(p.target), b = project.FindStation(p.source);
    if (a < 0 || b < 0) continue;
    const auto pa = px(pos[a]), pb = px(pos[b]);
    const char* col = p.ok ? "#2a2" : (p.flagged ? "#e80" : "#d22");
    s << "<line x1='" << F(pa.x(), 1) << "' y1='" << F(pa.y(), 1) << "' x2='" << F(pb.x(), 1) << "' y2='"
      << F(pb.y(), 1) << "' stroke='" << col << "' stroke-width='3'" << (p.ok ? "" : " stroke-dasharray='8,5'")
      << "><title>" << Esc(p.target + " - " + p.source + ": " + (p.ok ? "ok" : p.reason)) << "</title></line>";
    const Eigen::Vector2d mid = (pa + pb) / 2;
    std::string label = p.ok ? (p.fine ? F(p.fine->rmse_m * 1000, 1) + " mm" : std::string(ToString(p.coarse_method)))
                             : (p.flagged ? "flagged" : "failed");
    s << "<text x='" << F(mid.x(), 1) << "' y='" << F(mid.y() - 5, 1) << "' text-anchor='middle' fill='" << col << "'>"
      << Esc(label) << "</text>";
  }
  for (int i = 0; i < n; ++i) {
    const auto p = px(pos[i]);
    auto it = result.stations.find(project.stations[i].id);
    const StationStatus status = it == result.stations.end() ? StationStatus::kUnregistered : it->second.status;
    const char* fill = status == StationStatus::kReference    ? "#1f6fd1"
                       : status == StationStatus::kRegistered ? "#2a2"
                                                              : "#d22";
    s << "<circle cx='" << F(p.x(), 1) << "' cy='" << F(p.y(), 1) << "' r='9' fill='" << fill << "'><title>"
      << Esc(project.stations[i].id + ": " + ToString(status)) << "</title></circle><text x='" << F(p.x() + 12, 1)
      << "' y='" << F(p.y() + 16, 1) << "' font-weight='bold'>" << Esc(project.stations[i].id) << "</text>";
  }
  s << "<text x='8' y='" << H - 24 << "' fill='#555'>"
    << (all && n > 1 ? "stations at their registered positions, seen from above (world x right, y up)"
                     : "stations on a circle (not all registered)")
    << "</text><text x='8' y='" << H - 8
    << "' fill='#555'>pairs: green ok, red failed, orange flagged by the "
       "loop check</text></svg>";
  return s.str();
}

std::string PoseRow(const char* label, const PoseError& e) {
  std::ostringstream s;
  s << "<tr><td>" << label << "</td><td>" << F(e.deviation_x_deg, 3) << "</td><td>" << F(e.deviation_y_deg, 3)
    << "</td><td>" << F(e.deviation_z_deg, 3) << "</td><td>" << F(e.rotation_error_deg, 3) << "</td><td>"
    << F(e.translation_error_m * 1000, 1) << "</td></tr>";
  return s.str();
}

std::string PlaneList(const std::string& id, const std::vector<Plane>& planes, const std::vector<int>& used) {
  std::ostringstream s;
  s << "<details><summary>planes of " << Esc(id) << " (" << planes.size()
    << ")</summary><table><tr><th>id</th>"
       "<th>normal</th><th>offset m</th><th>area m&sup2;</th><th>points</th><th>rms mm</th><th>kind</th><th>used</th></tr>";
  for (const Plane& p : planes) {
    const bool u = std::find(used.begin(), used.end(), p.id) != used.end();
    s << "<tr" << (u ? " class='used'" : "") << "><td>" << p.id << "</td><td>(" << F(p.normal.x(), 3) << ", "
      << F(p.normal.y(), 3) << ", " << F(p.normal.z(), 3) << ")</td><td>" << F(p.offset, 3) << "</td><td>"
      << F(p.area_m2, 2) << "</td><td>" << p.inlier_count << "</td><td>" << F(p.rms_m * 1000, 1) << "</td><td>"
      << (p.horizontal ? "horizontal"
          : p.vertical ? "vertical"
                       : "oblique")
      << "</td><td>" << (u ? "yes" : "") << "</td></tr>";
  }
  s << "</table></details>";
  return s.str();
}

double Median(std::vector<float> v) {
  if (v.empty()) return NAN;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

double AbsMedian(const std::vector<float>& v) {
  std::vector<float> a;
  for (float x : v) a.push_back(std::abs(x));
  return Median(a);
}

std::string Csv(const std::string& s) {
  if (s.find_first_of(",\"\n\r") == std::string::npos) return s;
  std::string q = "\"";
  for (char c : s) q += c == '"' ? std::string("\"\"") : std::string(1, c);
  return q + "\"";
}

std::string CsvNum(double v, int prec = 6) {
  if (!std::isfinite(v)) return "";
  char b[64];
  std::snprintf(b, sizeof(b), "%.*g", prec + 3, v);
  return b;
}

}  // namespace

void ReportOptions::Check() const {
  if (max_match_lines < 0) throw InputError("report: max_match_lines must be >= 0");
  if (max_image_width < 100) throw InputError("report: max_image_width must be >= 100");
  if (jpeg_quality < 1 || jpeg_quality > 100) throw InputError("report: jpeg_quality must be in [1, 100]");
}

std::string ReportPairsCsv(const ProjectResult& result) {
  std::ostringstream s;
  s << "target,source,status,coarse_method,matches,correspondences,coarse_inliers,coarse_rmse_m,plane_coarse_agreement,"
       "plane_pairs,used_plane_pairs,fine_rmse_before_m,fine_rmse_m,axis_strength_x,axis_strength_y,axis_strength_z,"
       "rotation_strength_x,rotation_strength_y,rotation_strength_z,overlap,median_abs_distance_before_m,"
       "median_abs_distance_after_m,coarse_rotation_error_deg,coarse_translation_error_m,rotation_error_deg,"
       "translation_error_m,deviation_x_deg,deviation_y_deg,deviation_z_deg,seconds,reason\n";
  for (const PairResult& p : result.pairs) {
    s << Csv(p.target) << ',' << Csv(p.source) << ',' << ToString(p.status()) << ','
      << Csv(p.coarse_method == CoarseMethod::kNone ? "" : ToString(p.coarse_method)) << ',';
    if (p.coarse)
      s << p.coarse->matches << ',' << p.coarse->correspondences << ',' << p.coarse->inliers << ','
        << CsvNum(p.coarse->rmse_m);
    else s << ",,,";
    s << ',' << (p.plane_coarse ? CsvNum(p.plane_coarse->agreement) : "") << ',';
    if (p.fine) {
      const FineResult& f = *p.fine;
      s << f.plane_pairs.size() << ',' << f.used_plane_pairs << ',' << CsvNum(f.rmse_before_m) << ','
        << CsvNum(f.rmse_m);
      for (double v : f.axis_strength) s << ',' << CsvNum(v);
      for (double v : f.rotation_strength) s << ',' << CsvNum(v);
    } else {
      s << ",,,,,,,,,";
    }
    s << ',' << (p.overlap >= 0 ? CsvNum(p.overlap) : "") << ',' << CsvNum(AbsMedian(p.distances_before)) << ','
      << CsvNum(AbsMedian(p.distances_after)) << ',';
    if (p.coarse_evaluation)
      s << CsvNum(p.coarse_evaluation->rotation_error_deg) << ',' << CsvNum(p.coarse_evaluation->translation_error_m);
    else s << ',';
    s << ',';
    if (p.evaluation) {
      const PoseError& e = *p.evaluation;
      s << CsvNum(e.rotation_error_deg) << ',' << CsvNum(e.translation_error_m) << ',' << CsvNum(e.deviation_x_deg)
        << ',' << CsvNum(e.deviation_y_deg) << ',' << CsvNum(e.deviation_z_deg);
    } else {
      s << ",,,,";
    }
    s << ',' << CsvNum(p.seconds, 3) << ',' << Csv(p.ok ? "" : p.reason) << '\n';
  }
  return s.str();
}

std::string ReportLoopsCsv(const ProjectResult& result) {
  std::ostringstream s;
  s << "stations,rotation_error_before_deg,translation_error_before_m,rotation_error_after_deg,translation_error_after_m,consistent\n";
  for (const LoopResult& l : result.loops) {
    std::string st;
    for (size_t i = 0; i < l.stations.size(); ++i) st += (i ? " " : "") + l.stations[i];
    s << Csv(st) << ',' << CsvNum(l.rotation_error_before_deg) << ',' << CsvNum(l.translation_error_before_m) << ','
      << CsvNum(l.rotation_error_after_deg) << ',' << CsvNum(l.translation_error_after_m) << ','
      << (l.consistent ? 1 : 0) << '\n';
  }
  return s.str();
}

std::string ReportHtml(const Session& session, const ProjectResult& result, const PipelineOptions& options,
                       const ReportOptions& ro) {
  ro.Check();
  const Project& project = session.project();
  std::ostringstream h;
  const std::time_t now = std::time(nullptr);
  char date[64];
  std::strftime(date, sizeof(date), "%Y-%m-%d %H:%M UTC", std::gmtime(&now));
  const std::string title =
      project.name.empty() ? std::filesystem::path(project.path).filename().string() : project.name;
  int ok = 0, failed = 0;
  for (const PairResult& p : result.pairs) (p.ok ? ok : failed)++;
  int registered = 0, unregistered = 0;
  for (const auto& [id, s] : result.stations) (s.status == StationStatus::kUnregistered ? unregistered : registered)++;
  int inconsistent = 0;
  for (const LoopResult& l : result.loops) inconsistent += !l.consistent;

  h << "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>Registration report: " << Esc(title)
    << "</title><style>"
       "body{font-family:sans-serif;margin:24px;max-width:1450px;color:#222}"
       "table{border-collapse:collapse;margin:8px 0}td,th{border:1px solid #ccc;padding:3px 8px;font-size:13px;text-align:right}"
       "th{background:#f0f0f0}td:first-child,th:first-child{text-align:left}"
       ".ok{color:#182;font-weight:bold}.failed{color:#c11;font-weight:bold}tr.used{background:#e6f4e6}"
       ".verdict{padding:10px 14px;border-radius:6px;margin:10px 0;font-size:15px}"
       ".good{background:#e6f4e6;border:1px solid #8c8}.bad{background:#fbe9e9;border:1px solid #d88}"
       "section.pair{border-top:2px solid #bbb;margin-top:28px;padding-top:6px}"
       ".sign td{height:28px;min-width:220px}.note{color:#555;font-size:13px}img{max-width:100%}"
       "</style></head><body>";
  h << "<h1>Registration report: " << Esc(title) << "</h1>";
  h << "<p class='note'>Project " << Esc(project.path) << " &middot; " << date << " &middot; StationReg "
    << STATIONREG_VERSION << " &middot; stage " << ToString(options.stage) << ", coarse "
    << ToString(options.coarse_mode) << " &middot; reference station " << Esc(result.reference) << "</p>";

  // Summary to sign off.
  const bool good = failed == 0 && unregistered == 0 && inconsistent == 0;
  h << "<h2>Summary</h2><div class='verdict " << (good ? "good" : "bad") << "'>" << ok << " of " << result.pairs.size()
    << " pairs ok, " << registered << " of " << result.stations.size() << " stations registered, "
    << result.loops.size() << " loops" << (inconsistent ? " (" + std::to_string(inconsistent) + " inconsistent)" : "")
    << ". "
    << (good ? "Every pair registered and every loop closes within the limits."
             : "Not every pair registered: see the failed pairs below before using this result.")
    << "</div>";
  h << "<table><tr><th>pair</th><th>status</th><th>coarse</th><th>inliers</th><th>used planes</th><th>fine RMSE mm</th>"
       "<th>overlap</th><th>rot. error &deg;</th><th>transl. error mm</th><th>reason / notes</th></tr>";
  for (const PairResult& p : result.pairs) {
    h << "<tr><td><a href='#pair-" << Esc(p.target + "-" + p.source) << "'>" << Esc(p.target) << " &larr; "
      << Esc(p.source) << "</a></td><td class='" << (p.ok ? "ok'>ok" : "failed'>failed") << "</td><td>"
      << Esc(ToString(p.coarse_method)) << "</td><td>"
      << (p.coarse
              ? (p.coarse_method == CoarseMethod::kPhotos ? std::to_string(p.coarse->inliers)
                                                          : "(" + std::to_string(p.coarse->inliers) + ", not used)")
              : "-")
      << "</td><td>" << (p.fine ? std::to_string(p.fine->used_plane_pairs) : "-") << "</td><td>"
      << (p.fine && p.FineOk() ? F(p.fine->rmse_m * 1000, 1) : "-") << "</td><td>"
      << (p.overlap >= 0 ? F(100 * p.overlap, 0) + "%" : "-") << "</td><td>"
      << (p.evaluation ? F(p.evaluation->rotation_error_deg, 3) : "-") << "</td><td>"
      << (p.evaluation ? F(p.evaluation->translation_error_m * 1000, 1) : "-") << "</td><td style='text-align:left'>"
      << Esc(p.ok ? "" : p.reason);
    for (const auto& n : p.notes) h << "<br><span class='note'>" << Esc(n) << "</span>";
    h << "</td></tr>";
  }
  h << "</table>";
  h << "<table><tr><th>station</th><th>status</th><th>world position (x, y, z) m</th><th>reason</th></tr>";
  for (const Station& st : project.stations) {
    auto it = result.stations.find(st.id);
    if (it == result.stations.end()) continue;
    const StationResult& s = it->second;
    h << "<tr><td>" << Esc(st.id) << "</td><td class='" << (s.status == StationStatus::kUnregistered ? "failed" : "ok")
      << "'>" << ToString(s.status) << "</td><td>";
    if (s.world_from_station)
      h << F((*s.world_from_station)(0, 3), 3) << ", " << F((*s.world_from_station)(1, 3), 3) << ", "
        << F((*s.world_from_station)(2, 3), 3);
    h << "</td><td style='text-align:left'>" << Esc(s.reason) << "</td></tr>";
  }
  h << "</table>";
  h << "<table class='sign'><tr><th>checked by</th><td></td><th>date</th><td></td></tr>"
       "<tr><th>accepted for use</th><td></td><th>signature</th><td></td></tr></table>";

  h << "<h2>Stations and pairs</h2>" << GraphSvg(project, result);
  if (!result.loops.empty()) {
    h << "<h3>Loops</h3><p class='note'>Closure: the pairs composed around the loop, before the global adjustment. "
         "After: the largest difference between an adjusted pose pair and its measured pair on the loop (the "
         "adjusted poses close every loop exactly). A pair that disagrees with the others is flagged and left out "
         "of the adjustment.</p><table><tr><th>loop</th><th>closure &deg;</th><th>closure mm</th><th>after &deg;</th>"
         "<th>after mm</th><th>consistent</th></tr>";
    for (const LoopResult& l : result.loops) {
      std::string st;
      for (size_t i = 0; i < l.stations.size(); ++i) st += (i ? " &rarr; " : "") + Esc(l.stations[i]);
      h << "<tr><td>" << st << " &rarr; " << Esc(l.stations.empty() ? "" : l.stations[0]) << "</td><td>"
        << F(l.rotation_error_before_deg, 3) << "</td><td>" << F(l.translation_error_before_m * 1000, 1) << "</td><td>"
        << F(l.rotation_error_after_deg, 3) << "</td><td>" << F(l.translation_error_after_m * 1000, 1)
        << "</td><td class='" << (l.consistent ? "ok'>yes" : "failed'>no") << "</td></tr>";
    }
    h << "</table>";
  }

  for (const PairResult& p : result.pairs) {
    const int ti = project.FindStation(p.target), si = project.FindStation(p.source);
    if (ti < 0 || si < 0) continue;
    const Station& T = project.stations[ti];
    const Station& S = project.stations[si];
    h << "<section class='pair' id='pair-" << Esc(p.target + "-" + p.source) << "'><h2>Pair " << Esc(p.target)
      << " &larr; " << Esc(p.source) << ": <span class='" << (p.ok ? "ok'>ok" : "failed'>failed") << "</span></h2>";
    if (!p.ok) h << "<p><b>Reason:</b> " << Esc(p.reason) << "</p>";
    for (const auto& n : p.notes) h << "<p class='note'>" << Esc(n) << "</p>";
    h << "<p class='note'>coarse method: " << Esc(ToString(p.coarse_method)) << " &middot; " << F(p.seconds, 2)
      << " s</p>";

    h << "<h3>Coarse registration</h3>";
    if (p.coarse) {
      const CoarseResult& c = *p.coarse;
      h << "<table><tr><th>photo matches</th><th>lifted to 3D</th><th>dropped: no point</th><th>dropped: depth edge</th>"
           "<th>RANSAC inliers</th><th>inlier RMSE mm</th><th>iterations</th><th>result</th></tr><tr><td>"
        << c.matches << "</td><td>" << c.correspondences << "</td><td>" << c.dropped_no_point << "</td><td>"
        << c.dropped_discontinuity << "</td><td>" << c.inliers << "</td><td>" << F(c.rmse_m * 1000, 1) << "</td><td>"
        << c.iterations << "</td><td style='text-align:left'>" << (c.success ? "ok" : Esc(c.reason))
        << "</td></tr></table>";
      std::string caption;
      const std::string img = MatchImage(T, S, c, ro, &caption);
      if (!img.empty())
        h << "<figure><img src='" << img << "' alt='matches'><figcaption class='note'>" << caption
          << "</figcaption></figure>";
    } else {
      h << "<p class='note'>no photo matching for this pair</p>";
    }
    if (p.plane_coarse) {
      const PlaneCoarseResult& c = *p.plane_coarse;
      h << "<p>Coarse from planes: " << (c.success ? "ok" : Esc(c.reason)) << ", agreement " << F(100 * c.agreement, 1)
        << "% of source points, " << c.hypotheses << " hypotheses.</p>";
    }
    if (p.geometry_coarse) {
      const GeometryCoarseResult& g = *p.geometry_coarse;
      h << "<p>Coarse from the clouds' geometry (FPFH): " << (g.success ? "ok" : Esc(g.reason)) << ", "
        << g.correspondences << " descriptor matches, " << g.inliers << " inliers (RMSE " << F(g.rmse_m * 1000, 1)
        << " mm) at a " << F(g.voxel_m * 100, 1) << " cm voxel, agreement " << F(100 * g.agreement, 1)
        << "% of source points, best clearly different alternative " << F(100 * g.runner_up_agreement, 1) << "%.</p>";
      for (const auto& n : g.notes) h << "<p class='note'>" << Esc(n) << "</p>";
    }
    if (p.fine) {
      const FineResult& f = *p.fine;
      h << "<h3>Fine registration (plane to plane)</h3><table><tr><th>candidate plane pairs</th><th>used</th>"
           "<th>corner (x, y, z) m</th><th>RMSE before mm</th><th>RMSE after mm</th><th>ICP polish</th><th>result</th></tr><tr><td>"
        << f.plane_pairs.size() << "</td><td>" << f.used_plane_pairs << "</td><td>"
        << (f.has_corner ? F(f.corner.x(), 3) + ", " + F(f.corner.y(), 3) + ", " + F(f.corner.z(), 3) : "-")
        << "</td><td>" << F(f.rmse_before_m * 1000, 1) << "</td><td>" << F(f.rmse_m * 1000, 1) << "</td><td>"
        << (f.icp_applied ? "applied" : "-") << "</td><td style='text-align:left'>"
        << (f.success ? "ok" : Esc(f.reason)) << "</td></tr></table>";
      for (const auto& n : f.notes) h << "<p class='note'>" << Esc(n) << "</p>";
      h << "<table><tr><th>target plane</th><th>source plane</th><th>angle &deg;</th><th>offset mm</th><th>overlap</th>"
           "<th>used</th><th>corner</th></tr>";
      std::vector<int> used_t, used_s;
      for (size_t k = 0; k < f.plane_pairs.size(); ++k) {
        const PlanePair& pp = f.plane_pairs[k];
        if (pp.used) {
          used_t.push_back(pp.target_plane);
          used_s.push_back(pp.source_plane);
        }
        const bool corner = f.has_corner && std::find(f.corner_pairs.begin(), f.corner_pairs.end(),
                                                      static_cast<int>(k)) != f.corner_pairs.end();
        h << "<tr" << (pp.used ? " class='used'" : "") << "><td>" << pp.target_plane << "</td><td>" << pp.source_plane
          << "</td><td>" << F(pp.angle_deg, 2) << "</td><td>" << F(pp.offset_m * 1000, 1) << "</td><td>"
          << F(100 * pp.overlap, 0) << "%</td><td>"
          << (pp.rejected ? "rejected"
              : pp.used   ? "yes"
                          : "")
          << "</td><td>" << (corner ? "yes" : "") << "</td></tr>";
      }
      h << "</table>";
      h << PlaneList(T.id, session.Data(ti).planes, used_t) << PlaneList(S.id, session.Data(si).planes, used_s);
      if (!p.distances_after.empty()) {
        h << "<h4>Point-to-plane distances in the overlap</h4>" << HistogramSvg(p.distances_before, p.distances_after)
          << "<p class='note'>" << p.distances_after.size() << " source points on the used planes; median |distance| "
          << F(AbsMedian(p.distances_before) * 1000, 1) << " mm before, " << F(AbsMedian(p.distances_after) * 1000, 1)
          << " mm after</p>";
      }
      h << "<h4>How well the planes fix each axis</h4>"
        << StrengthSvg(f.axis_strength, f.rotation_strength, options.fine.min_axis_strength)
        << "<p class='note'>1 = as well as an orthogonal corner; below the dashed line an axis is unconstrained.</p>";
    }
    if (p.free_space) {
      const FreeSpaceResult& fs = *p.free_space;
      h << "<h3>Free space and changes of the site</h3><p class='note'>Points of either station standing where the "
           "other's scanner saw through, beyond "
        << F(options.free_space.k_sigma, 1) << " sigma of both scanners' range noise (" << Esc(p.target) << ": "
        << F(fs.target_noise.sigma_m * 1000, 2) << " mm + " << F(fs.target_noise.per_m * 1000, 3) << " mm/m + "
        << F(fs.target_noise.per_m2 * 1000, 3) << " mm/m², " << Esc(fs.target_noise.source) << "; " << Esc(p.source)
        << ": " << F(fs.source_noise.sigma_m * 1000, 2) << " mm + " << F(fs.source_noise.per_m * 1000, 3) << " mm/m + "
        << F(fs.source_noise.per_m2 * 1000, 3) << " mm/m², " << Esc(fs.source_noise.source) << "). " << fs.tested
        << " points tested, " << fs.hidden << " hidden behind the other's surfaces, " << fs.untestable
        << " at depth edges or grazing; " << fs.violations << " in free space, " << fs.in_changes
        << " of them in compact objects (changes); spread " << F(100 * fs.spread, 2) << "% against "
        << F(100 * fs.predicted, 2) << "% from the noise alone.</p>";
      if (!fs.changes.empty()) {
        h << "<table><tr><th>#</th><th>points of</th><th>centre (target frame) m</th><th>size m</th>"
             "<th>in front by m</th><th>sample points</th></tr>";
        for (size_t k = 0; k < fs.changes.size(); ++k) {
          const ChangeCluster& c = fs.changes[k];
          const Vec3 size = c.box_max - c.box_min;
          h << "<tr><td>" << k + 1 << "</td><td>" << Esc(c.station) << "</td><td>" << F(c.centroid.x(), 2) << ", "
            << F(c.centroid.y(), 2) << ", " << F(c.centroid.z(), 2) << "</td><td>" << F(size.x(), 2) << " x "
            << F(size.y(), 2) << " x " << F(size.z(), 2) << "</td><td>" << F(c.depth_m, 2) << "</td><td>" << c.points
            << "</td></tr>";
        }
        h << "</table>";
      }
    }
    if (!p.steps.empty()) {
      h << "<h3>What each step considered</h3><table><tr><th>step</th><th>candidate</th><th>kept</th><th>why</th></tr>";
      for (const PairStep& st : p.steps) {
        h << "<tr><td>" << Esc(st.step) << "</td><td>" << Esc(st.candidate) << "</td><td>"
          << (st.kept ? "kept" : "dropped") << "</td><td>" << Esc(st.why) << "</td></tr>";
      }
      h << "</table>";
    }
    if (p.evaluation || p.coarse_evaluation) {
      h << "<h3>Against ground truth (Table 1 style)</h3><p class='note'>Deviation angles of R_err = R_gt<sup>T</sup> "
           "R_est about X, Y, Z (R_err = Rz Ry Rx), degrees; total angle; translation error.</p><table><tr><th>step</th>"
           "<th>X &deg;</th><th>Y &deg;</th><th>Z &deg;</th><th>total &deg;</th><th>translation mm</th></tr>";
      const int ti2 = ti, si2 = si;
      const Station& a = project.stations[ti2];
      const Station& b = project.stations[si2];
      if (a.ground_truth_world_from_station && b.ground_truth_world_from_station) {
        const Mat4 gt =
            HeldFromFile(InverseRigid(*a.ground_truth_world_from_station) * *b.ground_truth_world_from_station,
                         p.target_shift, p.source_shift);
        h << PoseRow("original (identity)", ComparePoses(Mat4::Identity(), gt));
      }
      if (p.coarse_evaluation) h << PoseRow("after coarse", *p.coarse_evaluation);
      if (p.evaluation) h << PoseRow("after fine", *p.evaluation);
      h << "</table>";
    }
    h << "</section>";
  }
  h << "<p class='note'>The figures are also in the CSV files beside this report.</p></body></html>\n";
  return h.str();
}

void WriteReport(const std::string& html_path, const Session& session, const ProjectResult& result,
                 const PipelineOptions& options, const ReportOptions& report_options) {
  const std::string html = ReportHtml(session, result, options, report_options);
  WriteFileAtomically(html_path, [&](std::ostream& out) { out << html; });
  std::filesystem::path p(html_path);
  const std::string stem = (p.parent_path() / p.stem()).string();
  const std::string pairs = ReportPairsCsv(result), loops = ReportLoopsCsv(result);
  WriteFileAtomically(stem + ".csv", [&](std::ostream& out) { out << pairs; });
  WriteFileAtomically(stem + ".loops.csv", [&](std::ostream& out) { out << loops; });
}

}  // namespace stationreg
