// Result JSON ("stationreg-result" version 1, shared formats.md) and the matches CSV.
#include <climits>
#include <cmath>
#include <cstdint>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "core/common/atomic_file.h"
#include "core/common/error.h"
#include "core/common/json_text.h"
#include "core/common/limits.h"
#include "core/common/text.h"
#include "core/io/options_json.h"
#include "core/pipeline/options_table.h"
#include "core/pipeline/pipeline.h"

namespace stationreg {
namespace {

using nlohmann::json;

json MatJson(const Mat4& m) { return json(RowMajor(m)); }

json PoseErrorJson(const PoseError& e) {
  return {{"rotation_error_deg", e.rotation_error_deg},
          {"translation_error_m", e.translation_error_m},
          {"deviation_deg", {{"x", e.deviation_x_deg}, {"y", e.deviation_y_deg}, {"z", e.deviation_z_deg}}}};
}

json PairJson(const PairResult& p) {
  // Transforms in the file frames' meaning: the clouds are held minus their shifts.
  auto MatJson = [&](const Mat4& m) { return json(RowMajor(FileFromHeld(m, p.target_shift, p.source_shift))); };
  json j;
  j["target"] = p.target;
  j["source"] = p.source;
  j["status"] = ToString(p.status());
  if (!p.ok) j["reason"] = p.reason.empty() ? std::string("registration failed") : p.reason;
  // A failed pair carries no transform anywhere: nothing in it may be taken for a result.
  if (p.ok) j["target_from_source"] = MatJson(p.target_from_source);
  if (p.target_shift != Vec3::Zero() || p.source_shift != Vec3::Zero()) {
    j["target_shift"] = {p.target_shift.x(), p.target_shift.y(), p.target_shift.z()};
    j["source_shift"] = {p.source_shift.x(), p.source_shift.y(), p.source_shift.z()};
  }
  if (p.coarse_method != CoarseMethod::kNone) j["coarse_method"] = ToString(p.coarse_method);
  const bool coarse_used = p.ok && (p.coarse_method == CoarseMethod::kPhotos);
  if (p.coarse) {
    const CoarseResult& c = *p.coarse;
    json cj = {{"matches", c.matches},
               {"correspondences", c.correspondences},
               {"inliers", c.inliers},
               {"rmse_m", c.rmse_m},
               {"dropped_no_point", c.dropped_no_point},
               {"dropped_discontinuity", c.dropped_discontinuity},
               {"iterations", c.iterations},
               {"success", c.success}};
    if (!c.success && !c.reason.empty()) cj["reason"] = c.reason;
    if (c.success) {
      // The estimate's predicted deviation (the pose graph's information for a direction kept from it).
      cj["rotation_sigma_deg"] = c.rotation_sigma_deg;
      cj["translation_sigma_m"] = c.translation_sigma_m;
    }
    if (coarse_used && c.success) cj["target_from_source"] = MatJson(c.target_from_source);
    j["coarse"] = cj;
  }
  // The documented coarse object always carries the coarse estimate the fine step started from, also
  // when it came from the planes (the photo figures then say why the photos did not give it).
  const bool planes_used =
      p.ok && p.coarse_method == CoarseMethod::kPlanes && p.plane_coarse && p.plane_coarse->success;
  if (planes_used) {
    if (!j.contains("coarse")) {
      j["coarse"] = {{"matches", 0},     {"correspondences", 0},
                     {"inliers", 0},     {"rmse_m", p.fine ? p.fine->rmse_before_m : 0.0},
                     {"success", false}, {"reason", "photos not used (coarse from planes)"}};
    }
    j["coarse"]["target_from_source"] = MatJson(p.plane_coarse->target_from_source);
    j["coarse"]["method"] = ToString(CoarseMethod::kPlanes);
  } else if (p.ok && p.coarse_method == CoarseMethod::kGeometry && p.geometry_coarse && p.geometry_coarse->success) {
    if (!j.contains("coarse")) {
      j["coarse"] = {{"matches", 0},     {"correspondences", 0},
                     {"inliers", 0},     {"rmse_m", p.fine ? p.fine->rmse_before_m : 0.0},
                     {"success", false}, {"reason", "photos not used (coarse from geometry)"}};
    }
    j["coarse"]["target_from_source"] = MatJson(p.geometry_coarse->target_from_source);
    j["coarse"]["method"] = ToString(CoarseMethod::kGeometry);
  } else if (coarse_used && p.coarse && p.coarse->success) {
    j["coarse"]["method"] = ToString(CoarseMethod::kPhotos);
  }
  if (p.plane_coarse) {
    const PlaneCoarseResult& c = *p.plane_coarse;
    json cj = {{"agreement", c.agreement}, {"hypotheses", c.hypotheses}, {"success", c.success}};
    if (!c.success && !c.reason.empty()) cj["reason"] = c.reason;
    if (p.ok && p.coarse_method == CoarseMethod::kPlanes && c.success)
      cj["target_from_source"] = MatJson(c.target_from_source);
    j["plane_coarse"] = cj;
  }
  if (p.geometry_coarse) {
    const GeometryCoarseResult& g = *p.geometry_coarse;
    json gj = {{"success", g.success},
               {"voxel_m", g.voxel_m},
               {"target_points", g.target_points},
               {"source_points", g.source_points},
               {"correspondences", g.correspondences},
               {"inliers", g.inliers},
               {"rmse_m", g.rmse_m},
               {"iterations", g.iterations},
               {"hypotheses", g.hypotheses},
               {"agreement", g.agreement},
               {"runner_up_agreement", g.runner_up_agreement}};
    if (!g.success && !g.reason.empty()) gj["reason"] = g.reason;
    if (!g.notes.empty()) gj["notes"] = g.notes;
    if (p.ok && p.coarse_method == CoarseMethod::kGeometry && g.success)
      gj["target_from_source"] = MatJson(g.target_from_source);
    j["geometry_coarse"] = gj;
  }
  if (p.fine) {
    const FineResult& f = *p.fine;
    json fj;
    fj["plane_pairs"] = f.plane_pairs.size();
    fj["used_plane_pairs"] = f.used_plane_pairs;
    if (f.has_corner) {
      const Vec3 c = f.corner + p.target_shift;
      fj["corner"] = {c.x(), c.y(), c.z()};
    }
    fj["rmse_m"] = f.rmse_m;
    fj["rmse_before_m"] = f.rmse_before_m;
    fj["axis_strength"] = {f.axis_strength[0], f.axis_strength[1], f.axis_strength[2]};
    fj["rotation_strength"] = {f.rotation_strength[0], f.rotation_strength[1], f.rotation_strength[2]};
    fj["icp_applied"] = f.icp_applied;
    // The fine stage's decision (method, success, reason) is the pipeline's; the planes' own outcome beside it.
    FineDecision decision;
    if (p.fine_decision) {
      decision = *p.fine_decision;
    } else {
      decision.success = f.success;
      decision.reason = f.reason;
    }
    fj["method"] = ToString(decision.method);
    if (decision.direction_from_start) fj["direction_from_start"] = true;
    if (p.icp) {
      const IcpResult& ic = *p.icp;
      fj["icp"] = {{"success", ic.success}, {"converged", ic.converged},   {"rmse_m", ic.rmse_m},
                   {"fitness", ic.fitness}, {"iterations", ic.iterations}, {"conditioning", ic.conditioning}};
      fj["icp"]["direction_conditioning"] =
          std::vector<double>(ic.direction_conditioning.begin(), ic.direction_conditioning.end());
      if (!ic.success && !ic.reason.empty()) fj["icp"]["reason"] = ic.reason;
    }
    fj["success"] = decision.success;
    if (!decision.success && !decision.reason.empty()) fj["reason"] = decision.reason;
    if (f.success != decision.success) {
      fj["planes_success"] = f.success;
      if (!f.success && !f.reason.empty()) fj["planes_reason"] = f.reason;
    }
    std::vector<std::string> notes = f.notes;
    notes.insert(notes.end(), decision.notes.begin(), decision.notes.end());
    if (!notes.empty()) fj["notes"] = notes;
    json list = json::array();
    for (const PlanePair& pp : f.plane_pairs) {
      list.push_back({{"target_plane", pp.target_plane},
                      {"source_plane", pp.source_plane},
                      {"angle_deg", pp.angle_deg},
                      {"offset_m", pp.offset_m},
                      {"overlap", pp.overlap},
                      {"used", pp.used},
                      {"rejected", pp.rejected}});
    }
    fj["plane_pair_list"] = list;
    if (f.has_corner) fj["corner_pairs"] = {f.corner_pairs[0], f.corner_pairs[1], f.corner_pairs[2]};
    j["fine"] = fj;
  }
  if (p.evaluation) j["evaluation"] = PoseErrorJson(*p.evaluation);
  if (p.coarse_evaluation) j["coarse_evaluation"] = PoseErrorJson(*p.coarse_evaluation);
  if (!p.notes.empty()) j["notes"] = p.notes;
  if (p.overlap >= 0) j["overlap"] = p.overlap;
  if (p.free_space_conflict >= 0) j["free_space_conflict"] = p.free_space_conflict;
  if (p.free_space) {
    const FreeSpaceResult& f = *p.free_space;
    auto noise = [](const RangeNoise& n) {
      return json{{"sigma_m", n.sigma_m},
                  {"per_m", n.per_m},
                  {"per_m2", n.per_m2},
                  {"footprint_rad", n.footprint_rad},
                  {"source", n.source}};
    };
    json changes = json::array();
    for (const ChangeCluster& c : f.changes) {
      changes.push_back({{"station", c.station},
                         {"centroid", {c.centroid.x(), c.centroid.y(), c.centroid.z()}},
                         {"box_min", {c.box_min.x(), c.box_min.y(), c.box_min.z()}},
                         {"box_max", {c.box_max.x(), c.box_max.y(), c.box_max.z()}},
                         {"points", c.points},
                         {"depth_m", c.depth_m}});
    }
    j["free_space"] = {{"tested", f.tested},
                       {"violations", f.violations},
                       {"in_changes", f.in_changes},
                       {"untestable", f.untestable},
                       {"hidden", f.hidden},
                       {"spread", f.spread},
                       {"predicted", f.predicted},
                       {"median_tolerance_m", f.median_tolerance_m},
                       {"target_noise", noise(f.target_noise)},
                       {"source_noise", noise(f.source_noise)}};
    j["changes"] = changes;
  }
  if (!p.steps.empty()) {
    json steps = json::array();
    for (const PairStep& st : p.steps)
      steps.push_back({{"step", st.step}, {"candidate", st.candidate}, {"kept", st.kept}, {"why", st.why}});
    j["steps"] = steps;
  }
  if (p.flagged) j["flagged"] = true;
  if (p.adjustment) {
    j["adjustment"] = {{"rotation_residual_deg", p.adjustment->rotation_deg},
                       {"translation_residual_m", p.adjustment->translation_m}};
    // To a millionth: a tree pair's zero residual is rounding noise of its transform's last bits, which a
    // pair read back from a result file does not reproduce.
    if (p.adjustment->sigmas >= 0) j["adjustment"]["sigmas"] = std::round(p.adjustment->sigmas * 1e6) / 1e6;
  }
  j["seconds"] = p.seconds;
  return j;
}

// Reading: every key is checked; a wrong type names the file and the key.
struct Reader {
  std::string file;
  size_t bytes = SIZE_MAX;  // the file's size: no count read from it may ask for more items than this

  [[noreturn]] void Fail(const std::string& where, const std::string& what) const {
    throw InputError(file + ": " + Printable(where, 200) + ": " + Printable(what, 300));
  }
  const json& Need(const json& o, const char* key, const std::string& where) const {
    if (!o.is_object() || !o.contains(key)) Fail(where, std::string("missing key '") + key + "'");
    return o.at(key);
  }
  double Num(const json& v, const std::string& where) const {
    if (!v.is_number()) Fail(where, "expected a number");
    const double d = v.get<double>();
    if (!std::isfinite(d)) Fail(where, "expected a finite number");
    return d;
  }
  int Int(const json& v, const std::string& where) const {
    if (!v.is_number_integer()) Fail(where, "expected an integer");
    if (v.is_number_unsigned() ? v.get<uint64_t>() > uint64_t(INT_MAX)
                               : (v.get<int64_t>() > INT_MAX || v.get<int64_t>() < INT_MIN))
      Fail(where, "the integer is out of range");
    return v.get<int>();
  }
  bool Bool(const json& v, const std::string& where) const {
    if (!v.is_boolean()) Fail(where, "expected true or false");
    return v.get<bool>();
  }
  std::string Str(const json& v, const std::string& where) const {
    if (!v.is_string()) Fail(where, "expected a string");
    return v.get<std::string>();
  }
  // One of an enum's names (core/common/enum_names.h).
  template <class E>
  E Enum(const json& v, const std::string& where) const {
    const std::string s = Str(v, where);
    if (const std::optional<E> e = ParseEnum<E>(s)) return *e;
    Fail(where, "expected " + EnumChoices<E>() + ", got '" + s + "'");
  }
  Mat4 Matrix(const json& v, const std::string& where) const {
    if (!v.is_array() || v.size() != 16) Fail(where, "expected a 4x4 matrix as 16 numbers");
    std::vector<double> m;
    for (const auto& x : v) m.push_back(Num(x, where));
    const Mat4 M = Mat4FromRowMajor(m);
    if (!IsRigid(M, 1e-3)) Fail(where, "the matrix is not a rigid transform");
    if (M.topRightCorner<3, 1>().cwiseAbs().maxCoeff() > kMaxCoordinateM)
      Fail(where, "the translation is beyond 9e12 m, where a double no longer keeps millimetres");
    return M;
  }
  std::array<double, 3> Triple(const json& v, const std::string& where) const {
    if (!v.is_array() || v.size() != 3) Fail(where, "expected 3 numbers");
    return {Num(v[0], where), Num(v[1], where), Num(v[2], where)};
  }
  PoseError Error(const json& v, const std::string& where) const {
    PoseError e;
    e.rotation_error_deg = Num(Need(v, "rotation_error_deg", where), where + ".rotation_error_deg");
    e.translation_error_m = Num(Need(v, "translation_error_m", where), where + ".translation_error_m");
    if (v.contains("deviation_deg")) {
      const json& d = v["deviation_deg"];
      e.deviation_x_deg = Num(Need(d, "x", where), where + ".deviation_deg.x");
      e.deviation_y_deg = Num(Need(d, "y", where), where + ".deviation_deg.y");
      e.deviation_z_deg = Num(Need(d, "z", where), where + ".deviation_deg.z");
    }
    return e;
  }
  std::vector<std::string> Strings(const json& v, const std::string& where) const {
    if (!v.is_array()) Fail(where, "expected a list of strings");
    std::vector<std::string> out;
    for (const auto& s : v) out.push_back(Str(s, where));
    return out;
  }
};

PairResult ReadPair(const Reader& rd, const json& j, const std::string& where) {
  PairResult p;
  p.target = rd.Str(rd.Need(j, "target", where), where + ".target");
  p.source = rd.Str(rd.Need(j, "source", where), where + ".source");
  p.ok = rd.Enum<PairStatus>(rd.Need(j, "status", where), where + ".status") == PairStatus::kOk;
  if (j.contains("reason")) p.reason = rd.Str(j["reason"], where + ".reason");
  if (p.ok) p.target_from_source = rd.Matrix(rd.Need(j, "target_from_source", where), where + ".target_from_source");
  if (j.contains("coarse_method"))
    p.coarse_method = rd.Enum<CoarseMethod>(j["coarse_method"], where + ".coarse_method");
  if (j.contains("coarse")) {
    const json& c = j["coarse"];
    const std::string w = where + ".coarse";
    CoarseResult r;
    r.matches = rd.Int(rd.Need(c, "matches", w), w + ".matches");
    r.correspondences = rd.Int(rd.Need(c, "correspondences", w), w + ".correspondences");
    r.inliers = rd.Int(rd.Need(c, "inliers", w), w + ".inliers");
    r.rmse_m = rd.Num(rd.Need(c, "rmse_m", w), w + ".rmse_m");
    if (c.contains("dropped_no_point")) r.dropped_no_point = rd.Int(c["dropped_no_point"], w + ".dropped_no_point");
    if (c.contains("dropped_discontinuity"))
      r.dropped_discontinuity = rd.Int(c["dropped_discontinuity"], w + ".dropped_discontinuity");
    if (c.contains("iterations")) r.iterations = rd.Int(c["iterations"], w + ".iterations");
    r.success = c.contains("success") ? rd.Bool(c["success"], w + ".success") : c.contains("target_from_source");
    if (c.contains("reason")) r.reason = rd.Str(c["reason"], w + ".reason");
    if (c.contains("target_from_source"))
      r.target_from_source = rd.Matrix(c["target_from_source"], w + ".target_from_source");
    if (c.contains("rotation_sigma_deg"))
      r.rotation_sigma_deg = rd.Num(c["rotation_sigma_deg"], w + ".rotation_sigma_deg");
    if (c.contains("translation_sigma_m"))
      r.translation_sigma_m = rd.Num(c["translation_sigma_m"], w + ".translation_sigma_m");
    p.coarse = r;
  }
  if (j.contains("plane_coarse")) {
    const json& c = j["plane_coarse"];
    const std::string w = where + ".plane_coarse";
    PlaneCoarseResult r;
    r.agreement = rd.Num(rd.Need(c, "agreement", w), w + ".agreement");
    r.hypotheses = rd.Int(rd.Need(c, "hypotheses", w), w + ".hypotheses");
    r.success = rd.Bool(rd.Need(c, "success", w), w + ".success");
    if (c.contains("reason")) r.reason = rd.Str(c["reason"], w + ".reason");
    if (c.contains("target_from_source"))
      r.target_from_source = rd.Matrix(c["target_from_source"], w + ".target_from_source");
    p.plane_coarse = r;
  }
  if (j.contains("geometry_coarse")) {
    const json& c = j["geometry_coarse"];
    const std::string w = where + ".geometry_coarse";
    GeometryCoarseResult r;
    r.success = rd.Bool(rd.Need(c, "success", w), w + ".success");
    r.agreement = rd.Num(rd.Need(c, "agreement", w), w + ".agreement");
    if (c.contains("runner_up_agreement"))
      r.runner_up_agreement = rd.Num(c["runner_up_agreement"], w + ".runner_up_agreement");
    if (c.contains("voxel_m")) r.voxel_m = rd.Num(c["voxel_m"], w + ".voxel_m");
    if (c.contains("target_points")) r.target_points = rd.Int(c["target_points"], w + ".target_points");
    if (c.contains("source_points")) r.source_points = rd.Int(c["source_points"], w + ".source_points");
    if (c.contains("correspondences")) r.correspondences = rd.Int(c["correspondences"], w + ".correspondences");
    if (c.contains("inliers")) r.inliers = rd.Int(c["inliers"], w + ".inliers");
    if (c.contains("rmse_m")) r.rmse_m = rd.Num(c["rmse_m"], w + ".rmse_m");
    if (c.contains("iterations")) r.iterations = rd.Int(c["iterations"], w + ".iterations");
    if (c.contains("hypotheses")) r.hypotheses = rd.Int(c["hypotheses"], w + ".hypotheses");
    if (c.contains("reason")) r.reason = rd.Str(c["reason"], w + ".reason");
    if (c.contains("notes")) r.notes = rd.Strings(c["notes"], w + ".notes");
    if (c.contains("target_from_source"))
      r.target_from_source = rd.Matrix(c["target_from_source"], w + ".target_from_source");
    p.geometry_coarse = r;
  }
  if (j.contains("fine")) {
    const json& f = j["fine"];
    const std::string w = where + ".fine";
    FineResult r;
    r.used_plane_pairs = rd.Int(rd.Need(f, "used_plane_pairs", w), w + ".used_plane_pairs");
    if (f.contains("corner")) {
      const auto c = rd.Triple(f["corner"], w + ".corner");
      r.has_corner = true;
      r.corner = Eigen::Vector3d(c[0], c[1], c[2]);
    }
    r.rmse_m = rd.Num(rd.Need(f, "rmse_m", w), w + ".rmse_m");
    if (f.contains("rmse_before_m")) r.rmse_before_m = rd.Num(f["rmse_before_m"], w + ".rmse_before_m");
    if (f.contains("axis_strength")) r.axis_strength = rd.Triple(f["axis_strength"], w + ".axis_strength");
    if (f.contains("rotation_strength"))
      r.rotation_strength = rd.Triple(f["rotation_strength"], w + ".rotation_strength");
    if (f.contains("icp_applied")) r.icp_applied = rd.Bool(f["icp_applied"], w + ".icp_applied");
    if (f.contains("icp")) {
      // The whole-cloud ICP's figures as written (its transform is the pair's when the method says so).
      const json& ij = f["icp"];
      const std::string wi = w + ".icp";
      if (!ij.is_object()) rd.Fail(wi, "expected an object");
      IcpResult ic;
      ic.success = rd.Bool(rd.Need(ij, "success", wi), wi + ".success");
      ic.converged = rd.Bool(rd.Need(ij, "converged", wi), wi + ".converged");
      ic.rmse_m = rd.Num(rd.Need(ij, "rmse_m", wi), wi + ".rmse_m");
      ic.fitness = rd.Num(rd.Need(ij, "fitness", wi), wi + ".fitness");
      ic.iterations = rd.Int(rd.Need(ij, "iterations", wi), wi + ".iterations");
      ic.conditioning = rd.Num(rd.Need(ij, "conditioning", wi), wi + ".conditioning");
      if (ij.contains("direction_conditioning")) {
        const json& dc = ij["direction_conditioning"];
        if (!dc.is_array() || dc.size() != 6) rd.Fail(wi + ".direction_conditioning", "expected 6 numbers");
        for (int k = 0; k < 6; ++k)
          ic.direction_conditioning[k] = rd.Num(dc[k], wi + ".direction_conditioning[" + std::to_string(k) + "]");
      }
      if (ij.contains("reason")) ic.reason = rd.Str(ij["reason"], wi + ".reason");
      p.icp = ic;
    }
    FineDecision decision;
    if (f.contains("method")) decision.method = rd.Enum<FineMethod>(f["method"], w + ".method");
    decision.success = f.contains("success") ? rd.Bool(f["success"], w + ".success") : p.ok;
    if (f.contains("reason")) decision.reason = rd.Str(f["reason"], w + ".reason");
    if (f.contains("direction_from_start"))
      decision.direction_from_start = rd.Bool(f["direction_from_start"], w + ".direction_from_start");
    if (p.ok) decision.target_from_source = p.target_from_source;
    r.success = f.contains("planes_success") ? rd.Bool(f["planes_success"], w + ".planes_success") : decision.success;
    r.reason = f.contains("planes_reason") ? rd.Str(f["planes_reason"], w + ".planes_reason") : decision.reason;
    p.fine_decision = decision;
    if (f.contains("notes")) r.notes = rd.Strings(f["notes"], w + ".notes");
    if (f.contains("plane_pair_list")) {
      const json& list = f["plane_pair_list"];
      if (!list.is_array()) rd.Fail(w + ".plane_pair_list", "expected a list");
      for (size_t i = 0; i < list.size(); ++i) {
        const std::string wi = w + ".plane_pair_list[" + std::to_string(i) + "]";
        PlanePair pp;
        pp.target_plane = rd.Int(rd.Need(list[i], "target_plane", wi), wi + ".target_plane");
        pp.source_plane = rd.Int(rd.Need(list[i], "source_plane", wi), wi + ".source_plane");
        pp.angle_deg = rd.Num(rd.Need(list[i], "angle_deg", wi), wi + ".angle_deg");
        pp.offset_m = rd.Num(rd.Need(list[i], "offset_m", wi), wi + ".offset_m");
        pp.overlap = rd.Num(rd.Need(list[i], "overlap", wi), wi + ".overlap");
        pp.used = rd.Bool(rd.Need(list[i], "used", wi), wi + ".used");
        pp.rejected = rd.Bool(rd.Need(list[i], "rejected", wi), wi + ".rejected");
        r.plane_pairs.push_back(pp);
      }
    } else if (f.contains("plane_pairs")) {
      // Only the count is known (a file from another writer).
      const size_t n = static_cast<size_t>(std::max(0, rd.Int(f["plane_pairs"], w + ".plane_pairs")));
      if (n > rd.bytes) rd.Fail(w + ".plane_pairs", "claims more plane pairs than the file has bytes");
      r.plane_pairs.resize(n);
    }
    if (f.contains("corner_pairs")) {
      const auto c = rd.Triple(f["corner_pairs"], w + ".corner_pairs");
      r.corner_pairs = {static_cast<int>(c[0]), static_cast<int>(c[1]), static_cast<int>(c[2])};
    }
    if (p.ok) r.target_from_source = p.target_from_source;
    p.fine = r;
  }
  if (j.contains("evaluation")) p.evaluation = rd.Error(j["evaluation"], where + ".evaluation");
  if (j.contains("coarse_evaluation"))
    p.coarse_evaluation = rd.Error(j["coarse_evaluation"], where + ".coarse_evaluation");
  if (j.contains("notes")) p.notes = rd.Strings(j["notes"], where + ".notes");
  if (j.contains("overlap")) p.overlap = rd.Num(j["overlap"], where + ".overlap");
  if (j.contains("free_space_conflict"))
    p.free_space_conflict = rd.Num(j["free_space_conflict"], where + ".free_space_conflict");
  if (j.contains("free_space")) {
    const json& f = j["free_space"];
    const std::string w = where + ".free_space";
    FreeSpaceResult r;
    r.tested = rd.Int(rd.Need(f, "tested", w), w + ".tested");
    r.violations = rd.Int(rd.Need(f, "violations", w), w + ".violations");
    if (f.contains("in_changes")) r.in_changes = rd.Int(f["in_changes"], w + ".in_changes");
    if (f.contains("untestable")) r.untestable = rd.Int(f["untestable"], w + ".untestable");
    if (f.contains("hidden")) r.hidden = rd.Int(f["hidden"], w + ".hidden");
    if (f.contains("spread")) r.spread = rd.Num(f["spread"], w + ".spread");
    if (f.contains("predicted")) r.predicted = rd.Num(f["predicted"], w + ".predicted");
    if (f.contains("median_tolerance_m"))
      r.median_tolerance_m = rd.Num(f["median_tolerance_m"], w + ".median_tolerance_m");
    for (const char* key : {"target_noise", "source_noise"}) {
      if (!f.contains(key)) continue;
      const std::string wn = w + "." + key;
      RangeNoise n;
      n.sigma_m = rd.Num(rd.Need(f[key], "sigma_m", wn), wn + ".sigma_m");
      n.per_m = rd.Num(rd.Need(f[key], "per_m", wn), wn + ".per_m");
      if (f[key].contains("per_m2")) n.per_m2 = rd.Num(f[key]["per_m2"], wn + ".per_m2");
      if (f[key].contains("footprint_rad")) n.footprint_rad = rd.Num(f[key]["footprint_rad"], wn + ".footprint_rad");
      if (f[key].contains("source")) n.source = rd.Str(f[key]["source"], wn + ".source");
      (std::string(key) == "target_noise" ? r.target_noise : r.source_noise) = n;
    }
    r.conflict = p.free_space_conflict;
    if (j.contains("changes")) {
      const json& list = j["changes"];
      if (!list.is_array()) rd.Fail(where + ".changes", "expected a list");
      for (size_t i = 0; i < list.size(); ++i) {
        const std::string wi = where + ".changes[" + std::to_string(i) + "]";
        ChangeCluster c;
        c.station = rd.Str(rd.Need(list[i], "station", wi), wi + ".station");
        const auto ce = rd.Triple(rd.Need(list[i], "centroid", wi), wi + ".centroid");
        const auto lo = rd.Triple(rd.Need(list[i], "box_min", wi), wi + ".box_min");
        const auto hi = rd.Triple(rd.Need(list[i], "box_max", wi), wi + ".box_max");
        c.centroid = Eigen::Vector3d(ce[0], ce[1], ce[2]);
        c.box_min = Eigen::Vector3d(lo[0], lo[1], lo[2]);
        c.box_max = Eigen::Vector3d(hi[0], hi[1], hi[2]);
        c.points = rd.Int(rd.Need(list[i], "points", wi), wi + ".points");
        c.depth_m = rd.Num(rd.Need(list[i], "depth_m", wi), wi + ".depth_m");
        r.changes.push_back(c);
      }
    }
    p.free_space = r;
  }
  if (j.contains("steps")) {
    const json& list = j["steps"];
    if (!list.is_array()) rd.Fail(where + ".steps", "expected a list");
    for (size_t i = 0; i < list.size(); ++i) {
      const std::string wi = where + ".steps[" + std::to_string(i) + "]";
      PairStep st;
      st.step = rd.Str(rd.Need(list[i], "step", wi), wi + ".step");
      st.candidate = rd.Str(rd.Need(list[i], "candidate", wi), wi + ".candidate");
      st.kept = rd.Bool(rd.Need(list[i], "kept", wi), wi + ".kept");
      st.why = rd.Str(rd.Need(list[i], "why", wi), wi + ".why");
      p.steps.push_back(st);
    }
  }
  if (j.contains("flagged")) p.flagged = rd.Bool(j["flagged"], where + ".flagged");
  if (j.contains("adjustment")) {
    const json& a = j["adjustment"];
    const std::string wa = where + ".adjustment";
    if (!a.is_object()) rd.Fail(wa, "expected an object");
    PairResult::Residual r;
    r.rotation_deg = rd.Num(rd.Need(a, "rotation_residual_deg", wa), wa + ".rotation_residual_deg");
    r.translation_m = rd.Num(rd.Need(a, "translation_residual_m", wa), wa + ".translation_residual_m");
    if (a.contains("sigmas")) r.sigmas = rd.Num(a["sigmas"], wa + ".sigmas");
    p.adjustment = r;
  }
  if (j.contains("seconds")) p.seconds = rd.Num(j["seconds"], where + ".seconds");
  // The file holds the file frames' transforms; held clouds are those frames minus the shifts.
  if (j.contains("target_shift") || j.contains("source_shift")) {
    const auto t = rd.Triple(rd.Need(j, "target_shift", where), where + ".target_shift");
    const auto s = rd.Triple(rd.Need(j, "source_shift", where), where + ".source_shift");
    p.target_shift = Vec3(t[0], t[1], t[2]);
    p.source_shift = Vec3(s[0], s[1], s[2]);
    auto held = [&](Mat4& m) { m = HeldFromFile(m, p.target_shift, p.source_shift); };
    held(p.target_from_source);
    if (p.coarse) held(p.coarse->target_from_source);
    if (p.plane_coarse) held(p.plane_coarse->target_from_source);
    if (p.geometry_coarse) held(p.geometry_coarse->target_from_source);
    if (p.fine) {
      held(p.fine->target_from_source);
      if (p.fine->has_corner) p.fine->corner -= p.target_shift;
    }
  }
  return p;
}

}  // namespace

bool ProjectResult::AllOk() const {
  for (const auto& p : pairs)
    if (!p.ok) return false;
  for (const auto& [id, s] : stations)
    if (s.status == StationStatus::kUnregistered) return false;
  return true;
}

std::string ResultToJson(const ProjectResult& result) {
  json j;
  j["format"] = "stationreg-result";
  j["version"] = 1;
  if (!result.reference.empty()) j["reference"] = result.reference;
  json stations = json::object();
  for (const auto& [id, s] : result.stations) {
    json sj;
    if (s.world_from_station && s.status != StationStatus::kUnregistered)
      sj["world_from_station"] = MatJson(*s.world_from_station);
    sj["status"] = ToString(s.status);
    if (!s.reason.empty()) sj["reason"] = s.reason;
    stations[id] = sj;
  }
  j["stations"] = stations;
  json pairs = json::array();
  for (const auto& p : result.pairs) pairs.push_back(PairJson(p));
  j["pairs"] = pairs;
  if (!result.loops.empty()) {
    json loops = json::array();
    for (const auto& l : result.loops) {
      loops.push_back({{"stations", l.stations},
                       {"rotation_error_before_deg", l.rotation_error_before_deg},
                       {"translation_error_before_m", l.translation_error_before_m},
                       {"rotation_error_after_deg", l.rotation_error_after_deg},
                       {"translation_error_after_m", l.translation_error_after_m},
                       {"consistent", l.consistent}});
      if (l.rotation_tolerance_deg > 0 || l.translation_tolerance_m > 0) {
        loops.back()["rotation_tolerance_deg"] = l.rotation_tolerance_deg;
        loops.back()["translation_tolerance_m"] = l.translation_tolerance_m;
      }
    }
    j["loops"] = loops;
  }
  if (!result.candidates.empty()) {
    // Automatic pairs: every candidate pair, what proposed it and whether its registration accepted it.
    json cands = json::array();
    for (const auto& c : result.candidates) {
      json cj = {{"target", c.candidate.target}, {"source", c.candidate.source},
                 {"cues", c.candidate.cues},     {"score", c.candidate.score},
                 {"round", c.candidate.round},   {"status", c.accepted ? "accepted" : "rejected"}};
      if (c.candidate.start) cj["start"] = MatJson(*c.candidate.start);
      if (!c.accepted) cj["reason"] = c.reason;
      cands.push_back(cj);
    }
    j["candidates"] = cands;
  }
  if (result.options) j["options"] = json::parse(OptionsJsonText(AllOptions(*result.options)));
  return j.dump(2) + "\n";
}

void WriteResultJson(const std::string& path, const ProjectResult& result) {
  const std::string text = ResultToJson(result);
  WriteFileAtomically(path, [&](std::ostream& out) { out << text; });
}

ProjectResult ReadResultJson(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path + ": cannot open the result file");
  std::stringstream ss;
  ss << in.rdbuf();
  return ParseResultJson(ss.str(), path);
}

void CheckResultStations(const ProjectResult& result, const Project& project, const std::string& path) {
  const Reader rd{path};
  auto known = [&](const std::string& id, const std::string& where) {
    if (project.FindStation(id) < 0) {
      rd.Fail(where, "names station '" + id + "', which the project " + project.path +
                         " does not have (is it the result of another project?)");
    }
  };
  for (const auto& [id, s] : result.stations) known(id, "stations." + id);
  for (size_t i = 0; i < result.pairs.size(); ++i) {
    known(result.pairs[i].target, "pairs[" + std::to_string(i) + "].target");
    known(result.pairs[i].source, "pairs[" + std::to_string(i) + "].source");
  }
}

ProjectResult ParseResultJson(const std::string& text, const std::string& path) {
  const json j = ParseJsonText(text, path);
  Reader rd{path, text.size()};
  if (!j.is_object()) rd.Fail("top level", "expected an object");
  if (rd.Str(rd.Need(j, "format", "top level"), "format") != "stationreg-result")
    rd.Fail("format", "expected \"stationreg-result\"");
  if (rd.Int(rd.Need(j, "version", "top level"), "version") != 1) rd.Fail("version", "only version 1 is known");
  ProjectResult r;
  if (j.contains("reference")) r.reference = rd.Str(j["reference"], "reference");
  const json& stations = rd.Need(j, "stations", "top level");
  if (!stations.is_object()) rd.Fail("stations", "expected an object keyed by station id");
  for (auto it = stations.begin(); it != stations.end(); ++it) {
    const std::string where = "stations." + it.key();
    StationResult s;
    s.status = rd.Enum<StationStatus>(rd.Need(it.value(), "status", where), where + ".status");
    if (it.value().contains("world_from_station"))
      s.world_from_station = rd.Matrix(it.value()["world_from_station"], where + ".world_from_station");
    else if (s.status != StationStatus::kUnregistered)
      rd.Fail(where, std::string("a ") + ToString(s.status) + " station needs 'world_from_station'");
    if (it.value().contains("reason")) s.reason = rd.Str(it.value()["reason"], where + ".reason");
    if (s.status == StationStatus::kReference && r.reference.empty()) r.reference = it.key();
    r.stations[it.key()] = s;
  }
  const json& pairs = rd.Need(j, "pairs", "top level");
  if (!pairs.is_array()) rd.Fail("pairs", "expected a list");
  for (size_t i = 0; i < pairs.size(); ++i)
    r.pairs.push_back(ReadPair(rd, pairs[i], "pairs[" + std::to_string(i) + "]"));
  if (j.contains("loops")) {
    const json& loops = j["loops"];
    if (!loops.is_array()) rd.Fail("loops", "expected a list");
    for (size_t i = 0; i < loops.size(); ++i) {
      const std::string w = "loops[" + std::to_string(i) + "]";
      LoopResult l;
      l.stations = rd.Strings(rd.Need(loops[i], "stations", w), w + ".stations");
      l.rotation_error_before_deg = rd.Num(rd.Need(loops[i], "rotation_error_before_deg", w), w);
      l.translation_error_before_m = rd.Num(rd.Need(loops[i], "translation_error_before_m", w), w);
      l.rotation_error_after_deg = rd.Num(rd.Need(loops[i], "rotation_error_after_deg", w), w);
      l.translation_error_after_m = rd.Num(rd.Need(loops[i], "translation_error_after_m", w), w);
      l.consistent = rd.Bool(rd.Need(loops[i], "consistent", w), w + ".consistent");
      if (loops[i].contains("rotation_tolerance_deg"))
        l.rotation_tolerance_deg = rd.Num(loops[i]["rotation_tolerance_deg"], w + ".rotation_tolerance_deg");
      if (loops[i].contains("translation_tolerance_m"))
        l.translation_tolerance_m = rd.Num(loops[i]["translation_tolerance_m"], w + ".translation_tolerance_m");
      r.loops.push_back(l);
    }
  }
  if (j.contains("options")) {
    if (!j["options"].is_object()) rd.Fail("options", "expected an object of options");
    PipelineOptions o;
    SetOptions(&o, ParseOptionsJson(j["options"].dump(), path + ": options"), path);
    r.options = o;
  }
  if (j.contains("candidates")) {
    const json& cands = j["candidates"];
    if (!cands.is_array()) rd.Fail("candidates", "expected a list");
    for (size_t i = 0; i < cands.size(); ++i) {
      const std::string w = "candidates[" + std::to_string(i) + "]";
      CandidateResult c;
      c.candidate.target = rd.Str(rd.Need(cands[i], "target", w), w + ".target");
      c.candidate.source = rd.Str(rd.Need(cands[i], "source", w), w + ".source");
      if (cands[i].contains("cues")) c.candidate.cues = rd.Strings(cands[i]["cues"], w + ".cues");
      if (cands[i].contains("score")) c.candidate.score = rd.Num(cands[i]["score"], w + ".score");
      if (cands[i].contains("round")) {
        const double round = rd.Num(cands[i]["round"], w + ".round");
        if (round != 1 && round != 2 && round != 3 && round != 4) rd.Fail(w + ".round", "expected 1, 2, 3 or 4");
        c.candidate.round = static_cast<int>(round);
      }
      if (cands[i].contains("start")) c.candidate.start = rd.Matrix(cands[i]["start"], w + ".start");
      const std::string status = rd.Str(rd.Need(cands[i], "status", w), w + ".status");
      if (status != "accepted" && status != "rejected") rd.Fail(w + ".status", "expected \"accepted\" or \"rejected\"");
      c.accepted = status == "accepted";
      if (cands[i].contains("reason")) c.reason = rd.Str(cands[i]["reason"], w + ".reason");
      r.candidates.push_back(c);
    }
  }
  return r;
}

namespace {
std::string CsvField(const std::string& s) {
  if (s.find_first_of(",\"\n\r") == std::string::npos) return s;
  std::string q = "\"";
  for (char c : s) q += c == '"' ? std::string("\"\"") : std::string(1, c);
  return q + "\"";
}
}  // namespace

std::string MatchesCsv(const ProjectResult& result) {
  // The documented columns; a project with several pairs adds `target,source` at the end of each row
  // so that every match names its pair.
  const bool name_pairs = result.pairs.size() > 1;
  std::string out = "target_image,target_x,target_y,source_image,source_x,source_y,inlier";
  out += name_pairs ? ",target,source\n" : "\n";
  char buf[160];
  for (const auto& p : result.pairs) {
    if (!p.coarse) continue;
    for (const ImageMatch& m : p.coarse->image_matches) {
      std::snprintf(buf, sizeof(buf), "%d,%.3f,%.3f,%d,%.3f,%.3f,%d", m.target_image, m.target_x, m.target_y,
                    m.source_image, m.source_x, m.source_y, m.inlier ? 1 : 0);
      out += buf;
      if (name_pairs) {
        out += ',';
        out += CsvField(p.target);
        out += ',';
        out += CsvField(p.source);
      }
      out += '\n';
    }
  }
  return out;
}

void WriteMatchesCsv(const std::string& path, const ProjectResult& result) {
  const std::string text = MatchesCsv(result);
  WriteFileAtomically(path, [&](std::ostream& out) { out << text; });
}

}  // namespace stationreg
