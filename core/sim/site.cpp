#include "core/sim/site.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "core/sim/noise.h"

namespace stationreg::sim {
namespace {

constexpr double kPi = 3.14159265358979323846;

// Ray against a box turned about z by its object's yaw. Returns the entry distance and face; a ray
// starting inside the box does not hit it (there is nothing inside a box to see).
inline bool IntersectBox(const Box& b, const SiteObject& obj, const Ray& r, double t_min, double t_max, double* t_out,
                         int* face_out) {
  const double c = obj.cos_yaw, s = obj.sin_yaw;
  const Eigen::Vector3d d = r.origin - b.centre;
  const double o[3] = {c * d.x() + s * d.y(), -s * d.x() + c * d.y(), d.z()};
  const double v[3] = {c * r.dir.x() + s * r.dir.y(), -s * r.dir.x() + c * r.dir.y(), r.dir.z()};
  double tn = -std::numeric_limits<double>::infinity(), tf = std::numeric_limits<double>::infinity();
  int axis = 0;
  for (int a = 0; a < 3; ++a) {
    const double h = b.half[a];
    if (std::abs(v[a]) < 1e-15) {
      if (std::abs(o[a]) > h) return false;
      continue;
    }
    const double inv = 1.0 / v[a];
    double t0 = (-h - o[a]) * inv, t1 = (h - o[a]) * inv;
    if (t0 > t1) std::swap(t0, t1);
    if (t0 > tn) {
      tn = t0;
      axis = a;
    }
    if (t1 < tf) tf = t1;
    if (tn > tf) return false;
  }
  if (tn <= t_min || tn >= t_max) return false;
  *t_out = tn;
  *face_out = axis * 2 + (v[axis] > 0 ? 1 : 0);
  return true;
}

inline Eigen::Vector3d FaceNormal(const SiteObject& obj, int face) {
  Eigen::Vector3d n = Eigen::Vector3d::Zero();
  n[face / 2] = (face % 2 == 0) ? 1.0 : -1.0;
  return {obj.cos_yaw * n.x() - obj.sin_yaw * n.y(), obj.sin_yaw * n.x() + obj.cos_yaw * n.y(), n.z()};
}

inline bool IntersectGround(const Site& site, const Ray& r, double t_min, double t_max, double* t) {
  const double denom = r.dir.z() - site.ground_gx * r.dir.x() - site.ground_gy * r.dir.y();
  if (denom > -1e-12) return false;  // parallel or looking up: the ground is seen from above only
  const double h = r.origin.z() - site.GroundZ(r.origin.x(), r.origin.y());
  const double tt = -h / denom;
  if (tt <= t_min || tt >= t_max) return false;
  *t = tt;
  return true;
}

}  // namespace

int Site::Build(std::vector<int>& items, int begin, int end, const std::vector<Eigen::Vector3d>& lo,
                const std::vector<Eigen::Vector3d>& hi) {
  const int index = int(nodes_.size());
  nodes_.emplace_back();
  Eigen::Vector3d blo = Eigen::Vector3d::Constant(1e30), bhi = Eigen::Vector3d::Constant(-1e30);
  Eigen::Vector3d clo = blo, chi = bhi;
  for (int i = begin; i < end; ++i) {
    blo = blo.cwiseMin(lo[items[i]]);
    bhi = bhi.cwiseMax(hi[items[i]]);
    const Eigen::Vector3d c = 0.5 * (lo[items[i]] + hi[items[i]]);
    clo = clo.cwiseMin(c);
    chi = chi.cwiseMax(c);
  }
  for (int a = 0; a < 3; ++a) {
    nodes_[index].lo[a] = float(blo[a]) - 1e-4f;
    nodes_[index].hi[a] = float(bhi[a]) + 1e-4f;
  }
  const int n = end - begin;
  int axis = 0;
  const Eigen::Vector3d ext = chi - clo;
  if (ext.y() > ext[axis]) axis = 1;
  if (ext.z() > ext[axis]) axis = 2;
  if (n <= 3 || ext[axis] < 1e-9) {
    nodes_[index].first = int(order_.size());
    nodes_[index].count = n;
    for (int i = begin; i < end; ++i) order_.push_back(items[i]);
    return index;
  }
  const int mid = begin + n / 2;
  std::nth_element(items.begin() + begin, items.begin() + mid, items.begin() + end, [&](int a, int b) {
    const double ca = lo[a][axis] + hi[a][axis], cb = lo[b][axis] + hi[b][axis];
    return ca < cb || (ca == cb && a < b);
  });
  Build(items, begin, mid, lo, hi);
  const int right = Build(items, mid, end, lo, hi);
  nodes_[index].first = right;
  nodes_[index].count = 0;
  return index;
}

void Site::Finalize() {
  for (SiteObject& o : objects) {
    o.cos_yaw = std::cos(o.yaw);
    o.sin_yaw = std::sin(o.yaw);
  }
  nodes_.clear();
  order_.clear();
  std::vector<Eigen::Vector3d> lo(boxes.size()), hi(boxes.size());
  for (size_t i = 0; i < boxes.size(); ++i) {
    const Box& b = boxes[i];
    const SiteObject& o = objects[b.object];
    const double ex = std::abs(o.cos_yaw) * b.half.x() + std::abs(o.sin_yaw) * b.half.y();
    const double ey = std::abs(o.sin_yaw) * b.half.x() + std::abs(o.cos_yaw) * b.half.y();
    const Eigen::Vector3d e(ex, ey, b.half.z());
    lo[i] = b.centre - e;
    hi[i] = b.centre + e;
  }
  std::vector<int> items(boxes.size());
  for (size_t i = 0; i < items.size(); ++i) items[i] = int(i);
  if (!items.empty()) Build(items, 0, int(items.size()), lo, hi);

  // Ground decals on a grid.
  const SiteObject& g = objects[ground_object];
  Eigen::Vector2d dlo(1e30, 1e30), dhi(-1e30, -1e30);
  for (const Decal& d : g.decals) {
    dlo = dlo.cwiseMin(Eigen::Vector2d(d.u0, d.v0));
    dhi = dhi.cwiseMax(Eigen::Vector2d(d.u1, d.v1));
  }
  decal_grid.clear();
  decal_grid_nx = decal_grid_ny = 0;
  if (!g.decals.empty()) {
    decal_grid_origin = dlo;
    decal_grid_nx = int(std::floor((dhi.x() - dlo.x()) / decal_cell)) + 1;
    decal_grid_ny = int(std::floor((dhi.y() - dlo.y()) / decal_cell)) + 1;
    decal_grid.assign(size_t(decal_grid_nx) * decal_grid_ny, {});
    for (size_t k = 0; k < g.decals.size(); ++k) {
      const Decal& d = g.decals[k];
      const int x0 = int((d.u0 - dlo.x()) / decal_cell), x1 = int((d.u1 - dlo.x()) / decal_cell);
      const int y0 = int((d.v0 - dlo.y()) / decal_cell), y1 = int((d.v1 - dlo.y()) / decal_cell);
      for (int y = y0; y <= y1; ++y)
        for (int x = x0; x <= x1; ++x) decal_grid[size_t(y) * decal_grid_nx + x].push_back(int(k));
    }
  }
}

const std::vector<int>* Site::GroundDecalsAt(double x, double y) const {
  if (decal_grid.empty()) return nullptr;
  const double fx = (x - decal_grid_origin.x()) / decal_cell, fy = (y - decal_grid_origin.y()) / decal_cell;
  if (fx < 0 || fy < 0) return nullptr;
  const int ix = int(fx), iy = int(fy);
  if (ix >= decal_grid_nx || iy >= decal_grid_ny) return nullptr;
  const auto& cell = decal_grid[size_t(iy) * decal_grid_nx + ix];
  return cell.empty() ? nullptr : &cell;
}

template <bool kAnyHit>
bool Site::Traverse(const Ray& ray, double t_min, double t_max, Hit* hit) const {
  bool found = false;
  double best = t_max;
  double tg;
  if (IntersectGround(*this, ray, t_min, best, &tg)) {
    if (kAnyHit) return true;
    best = tg;
    found = true;
    hit->t = tg;
    hit->box = -1;
    hit->face = 4;
    hit->normal = GroundNormal();
  }
  if (nodes_.empty()) return found;
  // Zero direction components get a huge finite inverse, so no slab test yields NaN.
  auto safe_inv = [](double d) { return 1.0 / (std::abs(d) < 1e-30 ? (d < 0 ? -1e-30 : 1e-30) : d); };
  const double inv[3] = {safe_inv(ray.dir.x()), safe_inv(ray.dir.y()), safe_inv(ray.dir.z())};
  const double org[3] = {ray.origin.x(), ray.origin.y(), ray.origin.z()};
  const bool neg[3] = {inv[0] < 0, inv[1] < 0, inv[2] < 0};
  int stack[64];
  int sp = 0;
  stack[sp++] = 0;
  while (sp > 0) {
    const Node& node = nodes_[stack[--sp]];
    double t0 = t_min, t1 = best;
    bool miss = false;
    for (int a = 0; a < 3; ++a) {
      const double ta = ((neg[a] ? node.hi[a] : node.lo[a]) - org[a]) * inv[a];
      const double tb = ((neg[a] ? node.lo[a] : node.hi[a]) - org[a]) * inv[a];
      t0 = ta > t0 ? ta : t0;
      t1 = tb < t1 ? tb : t1;
      if (t0 > t1) {
        miss = true;
        break;
      }
    }
    if (miss || t0 > t1) continue;
    if (node.count > 0) {
      for (int i = node.first; i < node.first + node.count; ++i) {
        const int bi = order_[i];
        const Box& b = boxes[bi];
        double t;
        int face;
        if (IntersectBox(b, objects[b.object], ray, t_min, best, &t, &face)) {
          if (kAnyHit) return true;
          best = t;
          found = true;
          hit->t = t;
          hit->box = bi;
          hit->face = face;
        }
      }
    } else {
      const int left = int(&node - nodes_.data()) + 1, right = node.first;
      // Visit the nearer child first.
      const int axis_hint = ray.dir.x() * ray.dir.x() > ray.dir.y() * ray.dir.y() ? 0 : 1;
      const bool right_first = (nodes_[right].lo[axis_hint] + nodes_[right].hi[axis_hint] <
                                nodes_[left].lo[axis_hint] + nodes_[left].hi[axis_hint]) == (ray.dir[axis_hint] > 0);
      if (sp + 2 > 64) continue;
      if (right_first) {
        stack[sp++] = left;
        stack[sp++] = right;
      } else {
        stack[sp++] = right;
        stack[sp++] = left;
      }
    }
  }
  if (found && hit->box >= 0) hit->normal = FaceNormal(objects[boxes[hit->box].object], hit->face);
  return found;
}

bool Site::Intersect(const Ray& ray, double t_min, double t_max, Hit* hit) const {
  return Traverse<false>(ray, t_min, t_max, hit);
}

bool Site::Occluded(const Ray& ray, double t_min, double t_max) const {
  Hit h;
  return Traverse<true>(ray, t_min, t_max, &h);
}

// ---------------------------------------------------------------------------------------------
// Layout.

namespace {

struct Builder {
  Site& site;
  Rng rng;

  int AddObject(const Eigen::Vector3d& origin, double yaw, const Eigen::Vector3d& colour) {
    SiteObject o;
    o.origin = origin;
    o.yaw = yaw;
    o.cos_yaw = std::cos(yaw);
    o.sin_yaw = std::sin(yaw);
    o.seed = rng.Next();
    o.colour = colour;
    site.objects.push_back(o);
    return int(site.objects.size()) - 1;
  }
  // A box given by its extent in the object frame.
  void AddBox(int object, const Eigen::Vector3d& lo, const Eigen::Vector3d& hi, Material m) {
    const SiteObject& o = site.objects[object];
    const Eigen::Vector3d c = 0.5 * (lo + hi);
    Box b;
    b.centre =
        o.origin + Eigen::Vector3d(o.cos_yaw * c.x() - o.sin_yaw * c.y(), o.sin_yaw * c.x() + o.cos_yaw * c.y(), c.z());
    b.half = 0.5 * (hi - lo);
    b.object = object;
    b.material = m;
    site.boxes.push_back(b);
  }
};

// A saturated, paint-like colour (linear RGB).
Eigen::Vector3d PaintColour(Rng& rng) {
  static const double palette[][3] = {{0.55, 0.06, 0.04}, {0.05, 0.16, 0.45}, {0.06, 0.30, 0.10}, {0.70, 0.30, 0.02},
                                      {0.60, 0.55, 0.05}, {0.30, 0.30, 0.32}, {0.45, 0.12, 0.30}, {0.02, 0.35, 0.40},
                                      {0.65, 0.65, 0.62}, {0.35, 0.18, 0.08}};
  const int i = rng.Int(0, 9);
  const double k = rng.Uniform(0.8, 1.15);
  return Eigen::Vector3d(palette[i][0], palette[i][1], palette[i][2]) * k;
}

// Footprint rectangle of an object-frame box in the world xy plane (corners).
struct Footprint {
  Eigen::Vector2d c;
  double hx, hy, cy, sy;
  bool Contains(const Eigen::Vector2d& p, double margin) const {
    const Eigen::Vector2d d = p - c;
    const double lx = cy * d.x() + sy * d.y(), ly = -sy * d.x() + cy * d.y();
    return std::abs(lx) <= hx + margin && std::abs(ly) <= hy + margin;
  }
  bool CrossesSegment(const Eigen::Vector2d& a, const Eigen::Vector2d& b, double margin) const {
    for (int i = 0; i <= 40; ++i) {
      if (Contains(a + (b - a) * (i / 40.0), margin)) return true;
    }
    return false;
  }
};

}  // namespace

SiteLayout BuildSite(uint64_t seed, int station_count, SiteShape shape) {
  SiteLayout layout;
  Site& site = layout.site;
  site.seed = seed;
  Builder B{site, Rng(Hash(seed, 0x517e))};
  Rng& rng = B.rng;

  // Ground: a gentle slope, level at the building corner.
  site.ground_z0 = 0;
  site.ground_gx = rng.Uniform(0.008, 0.025);
  site.ground_gy = rng.Uniform(-0.02, 0.02);
  site.ground_object = B.AddObject(Eigen::Vector3d::Zero(), 0, Eigen::Vector3d(0.3, 0.28, 0.25));

  const double sun_az = (225.0 + rng.Uniform(-25, 25)) * kPi / 180, sun_el = rng.Uniform(35, 55) * kPi / 180;
  site.sun_dir =
      Eigen::Vector3d(std::cos(sun_el) * std::cos(sun_az), std::cos(sun_el) * std::sin(sun_az), std::sin(sun_el));

  const int n = station_count;
  std::vector<Eigen::Vector2d> station_xy;
  // kStreet: the facades as long as the walk (about 5 m a station, three fifths along facade 1), the walk
  // down the street in front of facade 1 (y < 0), round the corner and up the street in front of facade 2
  // (x < 0), a path `street_mid` metres from the facades.
  const bool street = shape == SiteShape::kStreet;
  const double walk = 5.0 * std::max(1, n - 1), street_mid = 7.5;
  const double street_len1 = std::max(24.0, 0.6 * walk + 4), street_len2 = std::max(16.0, 0.4 * walk + 4);
  const double leg1 = street_len1 - 4 + street_mid, leg2 = street_len2 - 4 + street_mid;
  // A point `s` metres along the path (before 0 and beyond its end it runs on), `d` metres from the facade.
  auto along = [&](double s, double d) -> Eigen::Vector2d {
    if (s < leg1) return {street_len1 - 4 - s, -d};
    return {-d, -street_mid + (s - leg1)};
  };
  // A random point of the street: along the path in [s0, s1], [d0, d1] metres from the facade (drawn in
  // this order).
  auto street_point = [&](double s0, double s1, double d0, double d1) {
    const double at = rng.Uniform(s0, s1);
    return along(at, rng.Uniform(d0, d1));
  };
  // A point uniform in [x0, x1] x [y0, y1]: y is drawn first, then x, in statements of their own, so that
  // every compiler makes the same site from a seed (the order of a call's arguments is unspecified).
  auto uniform_xy = [&](double x0, double x1, double y0, double y1) {
    const double y = rng.Uniform(y0, y1);
    const double x = rng.Uniform(x0, x1);
    return Eigen::Vector2d(x, y);
  };
  if (street) {
    for (int i = 0; i < n; ++i) {
      const double f = n == 1 ? 0.5 : double(i) / (n - 1);
      Eigen::Vector2d xy;
      for (int attempt = 0;; ++attempt) {
        const double d = (i % 2 == 0) ? rng.Uniform(5.0, 6.5) : rng.Uniform(8.5, 10.0);
        xy = along(f * (leg1 + leg2) + rng.Uniform(-0.8, 0.8), d);
        bool ok = true;
        for (const Eigen::Vector2d& other : station_xy) ok = ok && (xy - other).norm() >= 2.5;
        if (ok || attempt >= 200) break;
      }
      station_xy.push_back(xy);
    }
  }
  // Stations on an arc in front of the corner (the corner of the building is the world origin; the
  // facades face -y and -x), alternating near and far so neighbours stay a few metres apart.
  const double arc = std::min(64.0, 20.0 * std::max(1, n - 1));
  for (int i = 0; i < n && !street; ++i) {
    const double f = n == 1 ? 0.5 : double(i) / (n - 1);
    Eigen::Vector2d xy;
    for (int attempt = 0;; ++attempt) {
      const double phi = (225.0 - 0.5 * arc + arc * f + rng.Uniform(-3, 3)) * kPi / 180;
      const double r = (i % 2 == 0) ? rng.Uniform(7.0, 9.0) : rng.Uniform(10.5, 12.5);
      xy = Eigen::Vector2d(r * std::cos(phi), r * std::sin(phi));
      // Neighbours a few to fifteen metres apart, and no two stations on top of each other.
      bool ok = i == 0 || ((xy - station_xy.back()).norm() >= 3.5 && (xy - station_xy.back()).norm() <= 14.0);
      for (const Eigen::Vector2d& other : station_xy) ok = ok && (xy - other).norm() >= 2.5;
      if (ok || attempt >= 200) break;
    }
    station_xy.push_back(xy);
  }
  const Eigen::Vector2d corner_xy(-0.25, -0.25);
  layout.corner = Eigen::Vector3d(-0.25, -0.25, 0);

  std::vector<Footprint> placed;
  auto free_at = [&](const Footprint& f, double station_margin, bool keep_sightlines) {
    for (const Eigen::Vector2d& s : station_xy) {
      if (f.Contains(s, station_margin)) return false;
      if (keep_sightlines && f.CrossesSegment(s, corner_xy + (s - corner_xy).normalized() * 0.5, 0.4)) return false;
    }
    for (const Footprint& o : placed) {
      if ((o.c - f.c).norm() < std::hypot(o.hx, o.hy) + std::hypot(f.hx, f.hy) + 0.3) return false;
    }
    // The building occupies x > -0.3, y > -0.3 (plus scaffolding in front of facade 1).
    for (double sx : {-1.0, 1.0})
      for (double sy : {-1.0, 1.0}) {
        const Eigen::Vector2d corner =
            f.c + Eigen::Vector2d(f.cy * sx * f.hx - f.sy * sy * f.hy, f.sy * sx * f.hx + f.cy * sy * f.hy);
        if (corner.x() > -2.2 && corner.y() > -2.2) return false;
      }
    return true;
  };

  // --- The building: core, skin with openings on two facades, sills, cornice.
  const int floors = 3;
  const double floor_h = 3.2, top = floors * floor_h + 0.9, skin = 0.25, bottom = -3.0;
  const double len1 = street ? street_len1 : 24.0, len2 = street ? street_len2 : 16.0;
  const int building = B.AddObject(Eigen::Vector3d::Zero(), 0, Eigen::Vector3d(0.5, 0.5, 0.5));
  B.AddBox(building, {0, 0, bottom}, {len1, len2, top}, Material::kOpening);
  // Openings in (u, v) per facade. Facade 1: face -y (face 3), u = x. Facade 2: face -x (face 1), u = y.
  for (int facade = 0; facade < 2; ++facade) {
    const double len = facade == 0 ? len1 : len2;
    const int face = facade == 0 ? 3 : 1;
    std::vector<Opening> ops;
    const double spacing = rng.Uniform(2.7, 3.4), width = rng.Uniform(1.2, 1.7);
    const int ground_door = rng.Int(1, 3), garage = facade == 0 ? rng.Int(4, 5) : -1;
    for (int f = 0; f < floors; ++f) {
      int k = 0;
      for (double u = 1.6; u + width < len - 0.8; u += spacing, ++k) {
        Opening o;
        o.face = face;
        o.seed = rng.Next();
        if (f == 0 && k == ground_door) {
          o.kind = Opening::Kind::kDoor;
          o.u0 = u + 0.1;
          o.u1 = u + 0.1 + 1.1;
          o.v0 = 0.0;
          o.v1 = 2.25;
        } else if (f == 0 && k == garage) {
          o.kind = Opening::Kind::kGarage;
          o.u0 = u - 0.5;
          o.u1 = u + width + 0.5;
          o.v0 = 0.0;
          o.v1 = 2.9;
        } else {
          if (rng.Chance(0.12)) continue;  // a blind bay breaks the regular grid
          o.kind = Opening::Kind::kWindow;
          const double w = width * rng.Uniform(0.92, 1.0);
          o.u0 = u;
          o.u1 = u + w;
          o.v0 = f * floor_h + 0.9;
          o.v1 = f * floor_h + 0.9 + rng.Uniform(1.3, 1.6);
        }
        ops.push_back(o);
      }
    }
    // Skin: the facade rectangle minus the openings, cut into rows and runs of boxes.
    std::vector<double> ub = {facade == 0 ? -skin : 0.0, len}, vb = {bottom, 0.45, top};
    if (facade == 1) vb.push_back(floor_h);
    for (const Opening& o : ops) {
      ub.push_back(o.u0);
      ub.push_back(o.u1);
      vb.push_back(o.v0);
      vb.push_back(o.v1);
    }
    std::sort(ub.begin(), ub.end());
    ub.erase(std::unique(ub.begin(), ub.end()), ub.end());
    std::sort(vb.begin(), vb.end());
    vb.erase(std::unique(vb.begin(), vb.end()), vb.end());
    for (size_t r = 0; r + 1 < vb.size(); ++r) {
      const double v0 = vb[r], v1 = vb[r + 1], vm = 0.5 * (v0 + v1);
      Material m = Material::kBrick;
      if (vm < 0.45) m = Material::kConcrete;
      else if (facade == 1 && vm < floor_h) m = Material::kBlock;
      size_t c = 0;
      while (c + 1 < ub.size()) {
        auto open = [&](size_t ci) {
          const double um = 0.5 * (ub[ci] + ub[ci + 1]);
          for (const Opening& o : ops)
            if (um > o.u0 && um < o.u1 && vm > o.v0 && vm < o.v1) return true;
          return false;
        };
        if (open(c)) {
          ++c;
          continue;
        }
        size_t e = c;
        while (e + 1 < ub.size() - 1 && !open(e + 1)) ++e;
        const double u0 = ub[c], u1 = ub[e + 1];
        if (facade == 0) B.AddBox(building, {u0, -skin, v0}, {u1, 0, v1}, m);
        else B.AddBox(building, {-skin, u0, v0}, {0, u1, v1}, m);
        c = e + 1;
      }
    }
    // Window sills and a canopy over the door.
    for (const Opening& o : ops) {
      if (o.kind == Opening::Kind::kWindow) {
        if (facade == 0)
          B.AddBox(building, {o.u0 - 0.06, -skin - 0.07, o.v0 - 0.07}, {o.u1 + 0.06, -skin, o.v0}, Material::kConcrete);
        else
          B.AddBox(building, {-skin - 0.07, o.u0 - 0.06, o.v0 - 0.07}, {-skin, o.u1 + 0.06, o.v0}, Material::kConcrete);
      } else if (o.kind == Opening::Kind::kDoor) {
        if (facade == 0)
          B.AddBox(building, {o.u0 - 0.4, -skin - 1.0, o.v1 + 0.3}, {o.u1 + 0.4, -skin, o.v1 + 0.42},
                   Material::kPaintedMetal);
        else
          B.AddBox(building, {-skin - 1.0, o.u0 - 0.4, o.v1 + 0.3}, {-skin, o.u1 + 0.4, o.v1 + 0.42},
                   Material::kPaintedMetal);
      }
    }
    // Cornice.
    if (facade == 0)
      B.AddBox(building, {-skin - 0.12, -skin - 0.12, top - 0.35}, {len1, -skin, top}, Material::kConcrete);
    else B.AddBox(building, {-skin - 0.12, -skin, top - 0.35}, {-skin, len2, top}, Material::kConcrete);
    // Signs, posters and graffiti on the facade, clear of the openings.
    // kStreet: as many a metre of facade as on the corner's facades.
    const double per_corner_facade = street ? std::max(1.0, len / 20.0) : 1.0;
    const int decals = static_cast<int>(10 * per_corner_facade) + rng.Int(0, 5);
    for (int d = 0, tries = 0; d < decals && tries < 400 * per_corner_facade; ++tries) {
      Decal dc;
      const double pick = rng.Uniform();
      double w, h, v;
      if (pick < 0.3) {
        dc.kind = Decal::Kind::kTextSign;
        w = rng.Uniform(0.8, 3.5);
        h = rng.Uniform(0.3, 0.8);
        v = rng.Uniform(0.6, top - 1.5);
      } else if (pick < 0.5) {
        dc.kind = Decal::Kind::kWarningSign;
        w = h = rng.Uniform(0.3, 0.6);
        v = rng.Uniform(1.0, 2.5);
      } else if (pick < 0.75) {
        dc.kind = Decal::Kind::kPoster;
        w = rng.Uniform(0.6, 1.4);
        h = w * rng.Uniform(1.2, 1.5);
        v = rng.Uniform(0.5, 2.0);
      } else {
        dc.kind = Decal::Kind::kGraffiti;
        w = rng.Uniform(1.0, 3.0);
        h = rng.Uniform(0.6, 1.3);
        v = rng.Uniform(0.3, 1.2);
      }
      const double u = rng.Uniform(0.3, len - w - 0.3);
      bool clash = v + h > top - 0.4;
      for (const Opening& o : ops)
        if (u < o.u1 + 0.1 && u + w > o.u0 - 0.1 && v < o.v1 + 0.15 && v + h > o.v0 - 0.15) clash = true;
      for (const Decal& e : site.objects[building].decals)
        if (e.face == face && u < e.u1 && u + w > e.u0 && v < e.v1 && v + h > e.v0) clash = true;
      if (clash) continue;
      dc.face = face;
      dc.depth = -skin;
      dc.u0 = u;
      dc.u1 = u + w;
      dc.v0 = v;
      dc.v1 = v + h;
      dc.seed = rng.Next();
      dc.colour = PaintColour(rng);
      site.objects[building].decals.push_back(dc);
      ++d;
    }
    for (Opening& o : ops) site.objects[building].openings.push_back(o);
  }

  // --- Scaffolding in front of part of facade 1.
  {
    const double x0 = rng.Uniform(9.0, 12.0), bays = 4, bay = 2.0, lift = 2.0, height = 7.6;
    const int scaffold = B.AddObject(Eigen::Vector3d(x0, 0, 0), 0, Eigen::Vector3d(0.55, 0.55, 0.57));
    const double rows[2] = {-0.55, -1.35}, tube = 0.024;
    const double g = site.GroundZ(x0, -1.0);
    for (int i = 0; i <= bays; ++i) {
      for (double y : rows) {
        B.AddBox(scaffold, {i * bay - tube, y - tube, g - 0.1}, {i * bay + tube, y + tube, height}, Material::kMetal);
      }
    }
    for (double z = lift; z < height; z += lift) {
      for (double y : rows)
        B.AddBox(scaffold, {-0.1, y - tube, z - tube}, {bays * bay + 0.1, y + tube, z + tube}, Material::kMetal);
      // Guard rails and toe boards on the outer row.
      B.AddBox(scaffold, {-0.1, rows[1] - tube, z + 1.0 - tube}, {bays * bay + 0.1, rows[1] + tube, z + 1.0 + tube},
               Material::kMetal);
      B.AddBox(scaffold, {0, rows[1] - 0.05, z + 0.04}, {bays * bay, rows[1] - 0.02, z + 0.19}, Material::kWood);
      for (int i = 0; i <= bays; ++i)
        B.AddBox(scaffold, {i * bay - tube, rows[1] - 0.1, z - 0.06}, {i * bay + tube, rows[0] + 0.2, z - 0.01},
                 Material::kMetal);
      B.AddBox(scaffold, {0, rows[1] + 0.03, z + 0.025}, {bays * bay, rows[0] - 0.03, z + 0.065}, Material::kWood);
    }
    placed.push_back(Footprint{Eigen::Vector2d(x0 + bays, -1.0), bays + 0.3, 0.7, 1, 0});
  }

  // --- Hoardings along the site boundary behind the stations, with posters and signs.
  double min_x = 0, min_y = 0;
  for (const Eigen::Vector2d& s : station_xy) {
    min_x = std::min(min_x, s.x());
    min_y = std::min(min_y, s.y());
  }
  for (int side = 0; side < 2; ++side) {
    const double off = (side == 0 ? min_y : min_x) - rng.Uniform(6.0, 9.0);
    const double length = street ? (side == 0 ? len1 : len2) - off + 4 : 40;
    // Side 0 runs along x at y = off, facing +y; side 1 runs along y at x = off, facing +x.
    const double yaw = side == 0 ? 0.0 : kPi / 2;
    const Eigen::Vector3d origin = side == 0 ? Eigen::Vector3d(off - 2.0, off, 0) : Eigen::Vector3d(off, off - 2.0, 0);
    const int h = B.AddObject(origin, yaw, PaintColour(rng) * 0.8);
    // Turned by 90 degrees, the object's -y side faces +x (towards the stations).
    const double g =
        std::min(site.GroundZ(origin.x(), origin.y()), site.GroundZ(origin.x() + length, origin.y() + length));
    const double y0 = side == 0 ? 0.0 : -0.05, y1 = side == 0 ? 0.05 : 0.0;
    B.AddBox(h, {0, y0, g - 0.5}, {length, y1, 2.6}, Material::kHoarding);
    const int face = side == 0 ? 2 : 3;
    const double depth = side == 0 ? 0.05 : -0.05;
    for (double u = rng.Uniform(0.5, 2.0); u < length - 2.0; u += rng.Uniform(1.6, 3.6)) {
      Decal dc;
      dc.kind =
          rng.Chance(0.55) ? Decal::Kind::kPoster : (rng.Chance(0.5) ? Decal::Kind::kTextSign : Decal::Kind::kGraffiti);
      const double w = dc.kind == Decal::Kind::kTextSign ? rng.Uniform(1.2, 2.4) : rng.Uniform(0.8, 1.5);
      const double hh = dc.kind == Decal::Kind::kPoster ? std::min(2.0, w * 1.35) : rng.Uniform(0.5, 1.0);
      dc.face = face;
      dc.depth = depth;
      dc.u0 = u;
      dc.u1 = u + w;
      dc.v0 = std::max(0.2, rng.Uniform(0.3, 2.4 - hh));
      dc.v1 = dc.v0 + hh;
      dc.seed = rng.Next();
      dc.colour = PaintColour(rng);
      site.objects[h].decals.push_back(dc);
      u += w;
    }
    // Stickers and tags scattered over the hoarding, some across the posters' edges.
    for (int k = 0; k < static_cast<int>(14 * length / 40); ++k) {
      Decal dc;
      dc.kind = rng.Chance(0.5) ? Decal::Kind::kGraffiti : Decal::Kind::kWarningSign;
      const double w = dc.kind == Decal::Kind::kGraffiti ? rng.Uniform(0.6, 1.6) : rng.Uniform(0.25, 0.45);
      dc.face = face;
      dc.depth = depth;
      dc.u0 = rng.Uniform(0.2, length - w - 0.2);
      dc.u1 = dc.u0 + w;
      dc.v0 = rng.Uniform(0.3, 1.6);
      dc.v1 = dc.v0 + (dc.kind == Decal::Kind::kGraffiti ? w * rng.Uniform(0.4, 0.8) : w);
      dc.seed = rng.Next();
      dc.colour = PaintColour(rng);
      site.objects[h].decals.push_back(dc);
    }
  }

  // --- Containers and a site cabin.
  // kStreet: one container or cabin every 15 m of the walk or so, anywhere across the street.
  const double path_len = leg1 + leg2;
  const int containers = street ? std::max(4, static_cast<int>(path_len / 15)) : 4;
  for (int k = 0, tries = 0; k < containers && tries < 75 * containers; ++tries) {
    const bool cabin = street ? k % 4 == 3 : k == 3;
    const double hx = cabin ? 3.0 : 3.03, hy = cabin ? 1.25 : 1.22, hz = cabin ? 1.35 : 1.295;
    Eigen::Vector2d c;
    if (street) c = street_point(0, path_len, 3.0, 15.0);
    else c = uniform_xy(-22, 6, -22, 14);
    const double yaw = rng.Uniform(0, kPi);
    Footprint f{c, hx, hy, std::cos(yaw), std::sin(yaw)};
    if (!free_at(f, 2.5, !street)) continue;
    if (!street && c.norm() > 24) continue;
    placed.push_back(f);
    const double g = std::min({site.GroundZ(c.x() - 3, c.y() - 3), site.GroundZ(c.x() + 3, c.y() + 3),
                               site.GroundZ(c.x() - 3, c.y() + 3), site.GroundZ(c.x() + 3, c.y() - 3)});
    const int o = B.AddObject(Eigen::Vector3d(c.x(), c.y(), g), yaw,
                              cabin ? Eigen::Vector3d(0.75, 0.74, 0.70) : PaintColour(rng));
    B.AddBox(o, {-hx, -hy, -0.3}, {hx, hy, 2 * hz}, cabin ? Material::kCabin : Material::kContainer);
    SiteObject& obj = site.objects[o];
    // Logo and identification on both long sides, text on the ends.
    for (int face : {2, 3}) {
      Decal dc;
      dc.face = face;
      dc.depth = face == 2 ? hy : -hy;
      dc.seed = rng.Next();
      if (cabin) {
        for (int w = 0; w < 2; ++w) {
          Decal win = dc;
          win.kind = Decal::Kind::kPoster;
          win.u0 = -2.2 + w * 2.8;
          win.u1 = win.u0 + 1.2;
          win.v0 = 1.1;
          win.v1 = 2.1;
          win.seed = rng.Next();
          win.colour = Eigen::Vector3d(0.05, 0.06, 0.08);
          obj.decals.push_back(win);
        }
        dc.kind = Decal::Kind::kTextSign;
        dc.u0 = -0.6;
        dc.u1 = 0.5;
        dc.v0 = 1.7;
        dc.v1 = 2.2;
      } else {
        dc.kind = Decal::Kind::kLogo;
        dc.u0 = rng.Uniform(-2.6, -1.0);
        dc.u1 = dc.u0 + rng.Uniform(2.0, 3.4);
        dc.v0 = rng.Uniform(0.9, 1.4);
        dc.v1 = dc.v0 + rng.Uniform(0.5, 0.9);
      }
      dc.colour = rng.Chance(0.6) ? Eigen::Vector3d(0.85, 0.85, 0.85) : PaintColour(rng);
      obj.decals.push_back(dc);
      Decal id;
      id.kind = Decal::Kind::kTextSign;
      id.face = face;
      id.depth = dc.depth;
      id.u0 = 1.6;
      id.u1 = 2.8;
      id.v0 = 2.1;
      id.v1 = 2.45;
      id.seed = rng.Next();
      id.colour = Eigen::Vector3d(0.9, 0.9, 0.88);
      obj.decals.push_back(id);
    }
    for (int face : {0, 1}) {
      Decal dc;
      dc.kind = Decal::Kind::kWarningSign;
      dc.face = face;
      dc.depth = face == 0 ? hx : -hx;
      dc.u0 = -0.3;
      dc.u1 = 0.2;
      dc.v0 = 1.3;
      dc.v1 = 1.8;
      dc.seed = rng.Next();
      obj.decals.push_back(dc);
    }
    ++k;
  }

  // --- Columns and a slab of a structure under construction beside facade 2.
  {
    const double cx = rng.Uniform(-11.0, -8.0), cy = rng.Uniform(5.0, 7.0);
    const int frame = B.AddObject(Eigen::Vector3d(cx, cy, 0), 0, Eigen::Vector3d(0.45, 0.45, 0.44));
    const double g = site.GroundZ(cx + 3, cy);
    const double slab = g + 3.6;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 2; ++j)
        B.AddBox(frame, {i * 3.0 - 0.18, j * 4.0 - 0.18, g - 0.8}, {i * 3.0 + 0.18, j * 4.0 + 0.18, slab},
                 Material::kConcrete);
    B.AddBox(frame, {-0.6, -0.6, slab}, {6.6, 4.6, slab + 0.25}, Material::kConcrete);
    placed.push_back(Footprint{Eigen::Vector2d(cx + 3, cy + 2), 3.6, 2.6, 1, 0});
    // Lamp posts.
    const int lamps = street ? std::max(2, static_cast<int>(path_len / 25)) : 2;
    for (int k = 0, tries = 0; k < lamps && tries < 50 * lamps; ++tries) {
      const Eigen::Vector2d c = street ? street_point(0, path_len, 2.5, 14.0) : uniform_xy(-18, -2, -18, -2);
      Footprint f{c, 0.08, 0.08, 1, 0};
      if (!free_at(f, 1.5, !street)) continue;
      placed.push_back(f);
      const int o = B.AddObject(Eigen::Vector3d(c.x(), c.y(), 0), rng.Uniform(0, kPi), Eigen::Vector3d(0.5, 0.5, 0.1));
      B.AddBox(o, {-0.08, -0.08, site.GroundZ(c.x(), c.y()) - 0.5}, {0.08, 0.08, 6.0}, Material::kPaintedMetal);
      ++k;
    }
  }

  // --- Pallet stacks with bags, and clutter on the ground.
  const int pallet_stacks = street ? std::max(6, static_cast<int>(path_len / 8)) : 6;
  for (int k = 0, tries = 0; k < pallet_stacks && tries < 50 * pallet_stacks; ++tries) {
    const Eigen::Vector2d c = street ? street_point(0, path_len, 2.5, 15.0) : uniform_xy(-20, 4, -20, 4);
    const double yaw = rng.Uniform(0, kPi);
    Footprint f{c, 0.6, 0.4, std::cos(yaw), std::sin(yaw)};
    if (!free_at(f, 1.8, !street)) continue;
    placed.push_back(f);
    const double g = site.GroundZ(c.x(), c.y()) - 0.03;
    const int o = B.AddObject(Eigen::Vector3d(c.x(), c.y(), g), yaw, Eigen::Vector3d(0.45, 0.33, 0.2));
    const int pallets = rng.Int(1, 5);
    for (int p = 0; p < pallets; ++p)
      B.AddBox(o, {-0.6, -0.4, p * 0.144}, {0.6, 0.4, (p + 1) * 0.144}, Material::kWood);
    if (rng.Chance(0.6)) {
      const int bags = rng.Int(2, 6);
      for (int b = 0; b < bags; ++b) {
        const double bx = -0.55 + (b % 2) * 0.56, by = -0.35 + (b / 2 % 2) * 0.36,
                     bz = pallets * 0.144 + (b / 4) * 0.14;
        B.AddBox(o, {bx, by, bz}, {bx + 0.52, by + 0.34, bz + 0.13}, Material::kTarp);
      }
    }
  }
  const int clutter = street ? std::max(45, static_cast<int>(path_len * 1.2)) : 45;
  for (int k = 0, tries = 0; k < clutter && tries < (street ? 45 * clutter : 2000); ++tries) {
    const Eigen::Vector2d c = street ? street_point(-4, path_len + 4, 0.5, 16.0) : uniform_xy(-26, 8, -26, 8);
    const double hx = rng.Uniform(0.05, 0.45), hy = rng.Uniform(0.05, 0.35), hz = rng.Uniform(0.04, 0.35);
    const double yaw = rng.Uniform(0, kPi);
    Footprint f{c, hx, hy, std::cos(yaw), std::sin(yaw)};
    if (!free_at(f, 1.2, false)) continue;
    placed.push_back(f);
    const double g = site.GroundZ(c.x(), c.y()) - 0.05;
    const int o = B.AddObject(Eigen::Vector3d(c.x(), c.y(), g), yaw, PaintColour(rng));
    static const Material kinds[] = {Material::kConcrete, Material::kWood,  Material::kTarp, Material::kPaintedMetal,
                                     Material::kBrick,    Material::kBlock, Material::kMetal};
    B.AddBox(o, {-hx, -hy, 0}, {hx, hy, 2 * hz + 0.05}, kinds[rng.Int(0, 6)]);
    ++k;
  }

  // --- Painted marks on the ground.
  {
    SiteObject& g = site.objects[site.ground_object];
    const int marks = street ? std::max(140, static_cast<int>(path_len * 3)) : 140;
    for (int k = 0; k < marks; ++k) {
      Decal dc;
      dc.kind = rng.Chance(0.7) ? Decal::Kind::kSprayMark : Decal::Kind::kGraffiti;
      const double s = dc.kind == Decal::Kind::kSprayMark ? rng.Uniform(0.3, 1.2) : rng.Uniform(0.6, 1.6);
      Eigen::Vector2d xy;
      if (street) {
        xy = street_point(-4, path_len + 4, 0.5, 16.0);
      } else {
        const double x0 = rng.Uniform(-24, 6), y0 = rng.Uniform(-24, 6);  // in this order
        xy = Eigen::Vector2d(x0, y0);
      }
      const double x = xy.x(), y = xy.y();
      if (x > -0.5 && y > -0.5) continue;
      dc.face = 4;
      dc.u0 = x;
      dc.u1 = x + s;
      dc.v0 = y;
      dc.v1 = y + s * rng.Uniform(0.6, 1.0);
      dc.seed = rng.Next();
      static const double fluo[][3] = {{0.9, 0.25, 0.02}, {0.85, 0.05, 0.35}, {0.2, 0.8, 0.05},
                                       {0.9, 0.9, 0.9},   {0.9, 0.75, 0.02},  {0.05, 0.25, 0.8}};
      const int ci = rng.Int(0, 5);
      dc.colour = Eigen::Vector3d(fluo[ci][0], fluo[ci][1], fluo[ci][2]);
      g.decals.push_back(dc);
    }
  }

  site.Finalize();

  // --- Station poses: any heading, small roll and pitch, the tripod head 1.3 to 1.7 m up.
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector2d& p = station_xy[i];
    const double heading = rng.Uniform(-kPi, kPi);
    const double roll = std::clamp(rng.Gaussian() * 1.2, -3.0, 3.0) * kPi / 180;
    const double pitch = std::clamp(rng.Gaussian() * 1.2, -3.0, 3.0) * kPi / 180;
    const double z = site.GroundZ(p.x(), p.y()) + rng.Uniform(1.3, 1.7);
    Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
    T.topLeftCorner<3, 3>() =
        (Eigen::AngleAxisd(heading, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY()) *
         Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitX()))
            .toRotationMatrix();
    T.block<3, 1>(0, 3) = Eigen::Vector3d(p.x(), p.y(), z);
    layout.stations.push_back({T});
  }
  return layout;
}

// ---------------------------------------------------------------------------------------------
// Change between set-ups.

namespace {

// World-frame bounds of an object's boxes.
void BoundsOf(const SiteObject& o, const std::vector<Box>& boxes, Eigen::Vector3d* lo, Eigen::Vector3d* hi) {
  *lo = Eigen::Vector3d::Constant(1e30);
  *hi = -*lo;
  for (const Box& b : boxes) {
    for (int sx : {-1, 1})
      for (int sy : {-1, 1})
        for (int sz : {-1, 1}) {
          const Eigen::Vector3d d(sx * b.half.x(), sy * b.half.y(), sz * b.half.z());
          const Eigen::Vector3d w = b.centre + Eigen::Vector3d(o.cos_yaw * d.x() - o.sin_yaw * d.y(),
                                                               o.sin_yaw * d.x() + o.cos_yaw * d.y(), d.z());
          *lo = lo->cwiseMin(w);
          *hi = hi->cwiseMax(w);
        }
  }
}

}  // namespace

void AddSiteChanges(SiteLayout* layout, uint64_t seed) {
  Site& site = layout->site;
  const int n = static_cast<int>(layout->stations.size());
  Rng rng(Hash(seed, 0xC4A9));
  std::vector<Eigen::Vector2d> st;
  for (const auto& p : layout->stations) st.emplace_back(p.world_from_station(0, 3), p.world_from_station(1, 3));
  const Eigen::Vector2d corner(layout->corner.x(), layout->corner.y());
  std::vector<Footprint> placed;
  // Clear of the stations (4 m), of their sight lines to the corner, of the building, of what the site
  // already holds there (a vertical ray from above meets the ground first) and of the other changes.
  auto free_at = [&](const Footprint& f) {
    for (const Eigen::Vector2d& s : st) {
      if (f.Contains(s, 4.0)) return false;
      if (f.CrossesSegment(s, corner + (s - corner).normalized() * 0.5, 1.0)) return false;
    }
    for (const Footprint& o : placed)
      if ((o.c - f.c).norm() < std::hypot(o.hx, o.hy) + std::hypot(f.hx, f.hy) + 0.5) return false;
    for (int i = 0; i <= 4; ++i)
      for (int j = 0; j <= 4; ++j) {
        const double lx = f.hx * (i / 2.0 - 1) * 1.2, ly = f.hy * (j / 2.0 - 1) * 1.2;
        const Eigen::Vector2d q = f.c + Eigen::Vector2d(f.cy * lx - f.sy * ly, f.sy * lx + f.cy * ly);
        if (q.x() > -2.5 && q.y() > -2.5) return false;
        Hit h;
        const double gz = site.GroundZ(q.x(), q.y());
        if (site.Intersect({Eigen::Vector3d(q.x(), q.y(), gz + 30), Eigen::Vector3d(0, 0, -1)}, 0, 31, &h) &&
            h.box >= 0)
          return false;
      }
    return true;
  };
  // A place for an object of half extents (hx, hy) within `radius` of the stations' centre.
  Eigen::Vector2d centre = Eigen::Vector2d::Zero();
  for (const auto& s : st) centre += s / std::max(1, n);
  auto find_place = [&](double hx, double hy, double radius, Footprint* out) {
    for (int tries = 0; tries < 400; ++tries) {
      const double a = rng.Uniform(0, 2 * kPi), r = radius * std::sqrt(rng.Uniform());
      const double yaw = rng.Uniform(0, kPi);
      Footprint f{centre + r * Eigen::Vector2d(std::cos(a), std::sin(a)), hx, hy, std::cos(yaw), std::sin(yaw)};
      if (!free_at(f)) continue;
      *out = f;
      return true;
    }
    return false;
  };
  auto make = [&](const std::string& what, const Footprint& f, const Eigen::Vector3d& colour) {
    SiteChange c;
    c.what = what;
    c.object.origin = Eigen::Vector3d(f.c.x(), f.c.y(), site.GroundZ(f.c.x(), f.c.y()));
    c.object.yaw = std::atan2(f.sy, f.cy);
    c.object.cos_yaw = f.cy;
    c.object.sin_yaw = f.sy;
    c.object.seed = rng.Next();
    c.object.colour = colour;
    c.present.assign(n, false);
    return c;
  };
  auto add_box = [](SiteChange& c, const Eigen::Vector3d& lo, const Eigen::Vector3d& hi, Material m) {
    const Eigen::Vector3d mid = 0.5 * (lo + hi);
    Box b;
    b.centre = c.object.origin + Eigen::Vector3d(c.object.cos_yaw * mid.x() - c.object.sin_yaw * mid.y(),
                                                 c.object.sin_yaw * mid.x() + c.object.cos_yaw * mid.y(), mid.z());
    b.half = 0.5 * (hi - lo);
    b.material = m;
    c.boxes.push_back(b);
  };
  auto finish = [&](SiteChange c, const Footprint& f) {
    placed.push_back(f);
    BoundsOf(c.object, c.boxes, &c.box_min, &c.box_max);
    layout->changes.push_back(std::move(c));
  };

  // Vegetation, the same at every set-up: a few shrubs and one tree crown on a trunk.
  for (int k = 0; k < 4; ++k) {
    Footprint f;
    const bool tree = k == 0;
    const double h = tree ? 1.6 : rng.Uniform(0.4, 0.8);
    if (!find_place(h, h * rng.Uniform(0.6, 1.0), 16, &f)) continue;
    placed.push_back(f);
    Builder B{site, Rng(rng.Next())};
    const double g = site.GroundZ(f.c.x(), f.c.y());
    const int o =
        B.AddObject(Eigen::Vector3d(f.c.x(), f.c.y(), g), std::atan2(f.sy, f.cy), Eigen::Vector3d(0.1, 0.2, 0.05));
    if (tree) {
      B.AddBox(o, {-0.12, -0.12, -0.3}, {0.12, 0.12, 2.6}, Material::kWood);
      B.AddBox(o, {-f.hx, -f.hy, 2.2}, {f.hx, f.hy, 4.6}, Material::kFoliage);
    } else {
      B.AddBox(o, {-f.hx, -f.hy, -0.1}, {f.hx, f.hy, 2 * f.hx}, Material::kFoliage);
    }
  }
  site.Finalize();
  if (n < 2) return;

  // A van parked for the first set-up and moved for the others; a container likewise.
  for (const char* what : {"vehicle", "container"}) {
    const bool van = std::string(what) == "vehicle";
    const double hx = van ? 2.5 : 3.03, hy = van ? 1.0 : 1.22;
    const Eigen::Vector3d colour = van ? Eigen::Vector3d(0.7, 0.7, 0.72) : PaintColour(rng);
    for (int where = 0; where < 2; ++where) {
      Footprint f;
      if (!find_place(hx, hy, 14, &f)) break;
      SiteChange c = make(what, f, colour);
      if (van) {
        add_box(c, {-hx, -hy, 0.35}, {hx, hy, 1.3}, Material::kPaintedMetal);
        add_box(c, {-hx, -hy + 0.05, 1.3}, {hx - 1.0, hy - 0.05, 2.1}, Material::kPaintedMetal);
        for (double wx : {-hx + 0.7, hx - 0.8})
          for (double wy : {-hy + 0.12, hy - 0.12})
            add_box(c, {wx - 0.33, wy - 0.11, 0.0}, {wx + 0.33, wy + 0.11, 0.66}, Material::kMetal);
      } else {
        add_box(c, {-hx, -hy, -0.3}, {hx, hy, 2.59}, Material::kContainer);
      }
      for (int i = 0; i < n; ++i) c.present[i] = (i == 0) == (where == 0);
      finish(std::move(c), f);
    }
  }
  // People at the first set-up only.
  for (int k = 0; k < 3; ++k) {
    Footprint f;
    if (!find_place(0.25, 0.16, 10, &f)) continue;
    SiteChange c = make("person", f, PaintColour(rng));
    const double h = rng.Uniform(1.6, 1.9);
    add_box(c, {-0.22, -0.14, 0.0}, {0.22, 0.14, h - 0.28}, Material::kTarp);
    add_box(c, {-0.11, -0.11, h - 0.28}, {0.11, 0.11, h}, Material::kTarp);
    c.present[0] = true;
    finish(std::move(c), f);
  }
  // A stack of materials delivered after the first set-up.
  {
    Footprint f;
    if (find_place(1.2, 0.8, 12, &f)) {
      SiteChange c = make("materials", f, PaintColour(rng));
      for (int layer = 0; layer < 3; ++layer) {
        add_box(c, {-1.2, -0.8, layer * 0.45}, {1.2, 0.8, layer * 0.45 + 0.12}, Material::kWood);
        add_box(c, {-1.15, -0.75, layer * 0.45 + 0.12}, {1.15, 0.75, layer * 0.45 + 0.45}, Material::kTarp);
      }
      for (int i = 1; i < n; ++i) c.present[i] = true;
      finish(std::move(c), f);
    }
  }
}

Site StationSite(const SiteLayout& layout, int index) {
  Site site = layout.site;
  bool changed = false;
  for (const SiteChange& c : layout.changes) {
    if (index < 0 || index >= static_cast<int>(c.present.size()) || !c.present[index]) continue;
    site.objects.push_back(c.object);
    const int o = static_cast<int>(site.objects.size()) - 1;
    for (Box b : c.boxes) {
      b.object = o;
      site.boxes.push_back(b);
    }
    changed = true;
  }
  if (changed) site.Finalize();
  return site;
}

}  // namespace stationreg::sim
