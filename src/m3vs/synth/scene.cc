#include "m3vs/synth/scene.h"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <utility>

#include "m3vs/util/errors.h"

namespace m3vs::synth {
namespace {

constexpr double kPi = 3.14159265358979323846;

uint64_t Mix64(uint64_t z) {
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

const char* TypeName(PrimitiveType type) {
  switch (type) {
    case PrimitiveType::kSphere:
      return "sphere";
    case PrimitiveType::kBox:
      return "box";
    case PrimitiveType::kCylinder:
      return "cylinder";
    case PrimitiveType::kGround:
      return "ground";
    case PrimitiveType::kBackdrop:
      return "backdrop";
  }
  return "?";
}

const char* TextureName(TextureType type) {
  switch (type) {
    case TextureType::kNoise:
      return "noise";
    case TextureType::kStripes:
      return "stripes";
    case TextureType::kCheckers:
      return "checkers";
    case TextureType::kFlat:
      return "flat";
    case TextureType::kNoisePatches:
      return "noise+flat-patches";
  }
  return "?";
}

// Sphere hit (inside = the backdrop, which keeps the far root and an inward normal).
Hit IntersectSphere(const Eigen::Vector3d& c,
                    double r,
                    bool inside,
                    const Eigen::Vector3d& o,
                    const Eigen::Vector3d& d,
                    double t_min,
                    double t_max) {
  Hit hit;
  const Eigen::Vector3d oc = o - c;
  const double a = d.squaredNorm();
  const double b = oc.dot(d);
  const double cc = oc.squaredNorm() - r * r;
  const double disc = b * b - a * cc;
  if (disc < 0) return hit;
  const double sq = std::sqrt(disc);
  // Numerically stable roots: q = -(b + sign(b) sq); t = q / a and cc / q.
  const double q = b > 0 ? -(b + sq) : -(b - sq);
  double t0 = q / a, t1 = q != 0 ? cc / q : t0;
  if (t0 > t1) std::swap(t0, t1);
  double t = -1;
  if (!inside && t0 > t_min && t0 < t_max) {
    t = t0;
  } else if (t1 > t_min && t1 < t_max) {
    t = t1;
  }
  if (t < 0) return hit;
  hit.t = t;
  hit.primitive = 0;
  hit.normal = (o + t * d - c) / r;
  if (inside) hit.normal = -hit.normal;
  return hit;
}

Hit IntersectBox(const Primitive& p,
                 const Eigen::Vector3d& o,
                 const Eigen::Vector3d& d,
                 double t_min,
                 double t_max) {
  Hit hit;
  const double cs = p.cos_yaw(), sn = p.sin_yaw();
  const Eigen::Vector3d w = o - p.center;
  // Local = Rz(-yaw) * world.
  const Eigen::Vector3d lo(cs * w.x() + sn * w.y(), -sn * w.x() + cs * w.y(), w.z());
  const Eigen::Vector3d ld(cs * d.x() + sn * d.y(), -sn * d.x() + cs * d.y(), d.z());
  double t_near = -1e300, t_far = 1e300;
  int near_axis = -1, far_axis = -1;
  bool near_neg = false, far_neg = false;
  for (int i = 0; i < 3; ++i) {
    const double h = p.half_size[i];
    if (std::abs(ld[i]) < 1e-300) {
      if (std::abs(lo[i]) > h) return hit;
      continue;
    }
    double ta = (-h - lo[i]) / ld[i], tb = (h - lo[i]) / ld[i];
    // Entering through -h when the ray goes towards +; the face normal is then -e_i.
    bool a_neg = true;
    if (ta > tb) {
      std::swap(ta, tb);
      a_neg = false;
    }
    if (ta > t_near) {
      t_near = ta;
      near_axis = i;
      near_neg = a_neg;
    }
    if (tb < t_far) {
      t_far = tb;
      far_axis = i;
      far_neg = !a_neg;
    }
    if (t_near > t_far) return hit;
  }
  int axis;
  bool neg;
  if (t_near > t_min && t_near < t_max && near_axis >= 0) {
    hit.t = t_near;
    axis = near_axis;
    neg = near_neg;
  } else if (t_far > t_min && t_far < t_max && far_axis >= 0) {
    hit.t = t_far;
    axis = far_axis;
    neg = far_neg;
  } else {
    return hit;
  }
  hit.primitive = 0;
  hit.face = axis * 2 + (neg ? 1 : 0);
  Eigen::Vector3d ln = Eigen::Vector3d::Zero();
  ln[axis] = neg ? -1.0 : 1.0;
  hit.normal = Eigen::Vector3d(cs * ln.x() - sn * ln.y(), sn * ln.x() + cs * ln.y(), ln.z());
  return hit;
}

Hit IntersectCylinder(const Primitive& p,
                      const Eigen::Vector3d& o,
                      const Eigen::Vector3d& d,
                      double t_min,
                      double t_max) {
  Hit best;
  best.t = t_max;
  const double ox = o.x() - p.center.x(), oy = o.y() - p.center.y();
  const double z0 = p.center.z(), z1 = p.center.z() + p.height;
  const double r2 = p.radius * p.radius;
  const double a = d.x() * d.x() + d.y() * d.y();
  if (a > 1e-300) {
    const double b = ox * d.x() + oy * d.y();
    const double c = ox * ox + oy * oy - r2;
    const double disc = b * b - a * c;
    if (disc >= 0) {
      const double sq = std::sqrt(disc);
      const double q = b > 0 ? -(b + sq) : -(b - sq);
      double roots[2] = {q / a, q != 0 ? c / q : q / a};
      if (roots[0] > roots[1]) std::swap(roots[0], roots[1]);
      for (double t : roots) {
        if (t <= t_min || t >= best.t) continue;
        const double z = o.z() + t * d.z();
        if (z < z0 || z > z1) continue;
        best.t = t;
        best.primitive = 0;
        best.face = 0;
        best.normal = Eigen::Vector3d((ox + t * d.x()) / p.radius, (oy + t * d.y()) / p.radius, 0);
        break;
      }
    }
  }
  if (std::abs(d.z()) > 1e-300) {
    for (int cap = 1; cap <= 2; ++cap) {
      const double zc = cap == 1 ? z1 : z0;
      const double t = (zc - o.z()) / d.z();
      if (t <= t_min || t >= best.t) continue;
      const double x = ox + t * d.x(), y = oy + t * d.y();
      if (x * x + y * y > r2) continue;
      best.t = t;
      best.primitive = 0;
      best.face = cap;
      best.normal = Eigen::Vector3d(0, 0, cap == 1 ? 1.0 : -1.0);
    }
  }
  if (best.primitive < 0) return Hit();
  return best;
}

Hit IntersectGround(const Primitive& p,
                    const Eigen::Vector3d& o,
                    const Eigen::Vector3d& d,
                    double t_min,
                    double t_max) {
  Hit hit;
  if (std::abs(d.z()) < 1e-300) return hit;
  const double t = (p.center.z() - o.z()) / d.z();
  if (t <= t_min || t >= t_max) return hit;
  const double x = o.x() + t * d.x() - p.center.x(), y = o.y() + t * d.y() - p.center.y();
  if (x * x + y * y > p.radius * p.radius) return hit;
  hit.t = t;
  hit.primitive = 0;
  hit.normal = Eigen::Vector3d::UnitZ();
  return hit;
}

double Fade(double t) { return t * t * t * (t * (t * 6 - 15) + 10); }

// floor() without a libm call (x86-64's baseline has no SSE4.1 round instruction).
inline int64_t FastFloor(double x) {
  const int64_t i = static_cast<int64_t>(x);
  return i - (x < static_cast<double>(i));
}

// Value noise on the integer lattice with a cheap 32-bit hash (the renderer evaluates 24 lattice
// values per noise sample): h = finalise(x * P1 ^ y * P2 ^ z * P3 ^ seed).
inline uint32_t Finalize32(uint32_t h) {
  h ^= h >> 16;
  h *= 0x7feb352du;
  h ^= h >> 15;
  h *= 0x846ca68bu;
  h ^= h >> 16;
  return h;
}

double ValueNoiseOctave(const Eigen::Vector3d& p, uint64_t seed64) {
  const uint32_t seed = static_cast<uint32_t>(seed64 ^ (seed64 >> 32));
  const int64_t ix = FastFloor(p.x()), iy = FastFloor(p.y()), iz = FastFloor(p.z());
  const double u = Fade(p.x() - ix), v = Fade(p.y() - iy), w = Fade(p.z() - iz);
  const uint32_t hx[2] = {static_cast<uint32_t>(ix) * 73856093u,
                          static_cast<uint32_t>(ix + 1) * 73856093u};
  const uint32_t hy[2] = {static_cast<uint32_t>(iy) * 19349663u,
                          static_cast<uint32_t>(iy + 1) * 19349663u};
  const uint32_t hz[2] = {static_cast<uint32_t>(iz) * 83492791u ^ seed,
                          static_cast<uint32_t>(iz + 1) * 83492791u ^ seed};
  constexpr double kScale = 1.0 / 4294967296.0;
  auto value = [&](int dx, int dy, int dz) {
    return static_cast<double>(Finalize32(hx[dx] ^ hy[dy] ^ hz[dz])) * kScale;
  };
  auto lerp = [](double a, double b, double t) { return a + (b - a) * t; };
  const double y0 =
      lerp(lerp(value(0, 0, 0), value(1, 0, 0), u), lerp(value(0, 1, 0), value(1, 1, 0), u), v);
  const double y1 =
      lerp(lerp(value(0, 0, 1), value(1, 0, 1), u), lerp(value(0, 1, 1), value(1, 1, 1), u), v);
  return lerp(y0, y1, w);
}

}  // namespace

uint64_t Rng::Next() {
  state_ += 0x9E3779B97F4A7C15ULL;
  return Mix64(state_);
}
double Rng::Uniform() { return static_cast<double>(Next() >> 11) * (1.0 / 9007199254740992.0); }
double Rng::Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }
int Rng::UniformInt(int lo, int hi) {
  return lo + static_cast<int>(Next() % static_cast<uint64_t>(hi - lo + 1));
}

void Primitive::set_yaw(double yaw) {
  yaw_ = yaw;
  cos_yaw_ = std::cos(yaw);
  sin_yaw_ = std::sin(yaw);
}

bool Primitive::IsObject() const {
  return type == PrimitiveType::kSphere || type == PrimitiveType::kBox ||
         type == PrimitiveType::kCylinder;
}

double Primitive::Area() const {
  switch (type) {
    case PrimitiveType::kSphere:
      return 4 * kPi * radius * radius;
    case PrimitiveType::kBox: {
      const Eigen::Vector3d& h = half_size;
      return 8 * (h.x() * h.y() + h.y() * h.z() + h.z() * h.x());
    }
    case PrimitiveType::kCylinder:
      return 2 * kPi * radius * height + 2 * kPi * radius * radius;
    default:
      return 0.0;
  }
}

double Primitive::SignedDistance(const Eigen::Vector3d& p) const {
  switch (type) {
    case PrimitiveType::kSphere:
      return (p - center).norm() - radius;
    case PrimitiveType::kBox: {
      const double cs = cos_yaw_, sn = sin_yaw_;
      const Eigen::Vector3d w = p - center;
      const Eigen::Vector3d l(cs * w.x() + sn * w.y(), -sn * w.x() + cs * w.y(), w.z());
      const Eigen::Vector3d q = l.cwiseAbs() - half_size;
      return q.cwiseMax(0.0).norm() + std::min(q.maxCoeff(), 0.0);
    }
    case PrimitiveType::kCylinder: {
      const double dx = std::hypot(p.x() - center.x(), p.y() - center.y()) - radius;
      const double dz = std::abs(p.z() - (center.z() + 0.5 * height)) - 0.5 * height;
      return std::min(std::max(dx, dz), 0.0) + std::hypot(std::max(dx, 0.0), std::max(dz, 0.0));
    }
    case PrimitiveType::kGround:
      return p.z() - center.z();
    case PrimitiveType::kBackdrop:
      return radius - (p - center).norm();
  }
  return 0.0;
}

std::string Primitive::ToString() const {
  std::ostringstream s;
  s << TypeName(type) << " center=(" << center.x() << ", " << center.y() << ", " << center.z()
    << ")";
  if (type == PrimitiveType::kBox) {
    s << " half_size=(" << half_size.x() << ", " << half_size.y() << ", " << half_size.z()
      << ") yaw=" << yaw_;
  } else {
    s << " radius=" << radius;
  }
  if (type == PrimitiveType::kCylinder) s << " height=" << height;
  s << " texture=" << TextureName(material.texture) << " scale=" << material.scale
    << " specular=" << material.specular;
  return s.str();
}

Hit IntersectPrimitive(const Primitive& p,
                       const Eigen::Vector3d& o,
                       const Eigen::Vector3d& d,
                       double t_min,
                       double t_max) {
  switch (p.type) {
    case PrimitiveType::kSphere:
      return IntersectSphere(p.center, p.radius, false, o, d, t_min, t_max);
    case PrimitiveType::kBackdrop:
      return IntersectSphere(p.center, p.radius, true, o, d, t_min, t_max);
    case PrimitiveType::kBox:
      return IntersectBox(p, o, d, t_min, t_max);
    case PrimitiveType::kCylinder:
      return IntersectCylinder(p, o, d, t_min, t_max);
    case PrimitiveType::kGround:
      return IntersectGround(p, o, d, t_min, t_max);
  }
  return Hit();
}

Hit Scene::Intersect(const Eigen::Vector3d& origin,
                     const Eigen::Vector3d& direction,
                     double t_min,
                     double t_max) const {
  Hit best;
  double limit = t_max;
  for (size_t i = 0; i < primitives.size(); ++i) {
    Hit h = IntersectPrimitive(primitives[i], origin, direction, t_min, limit);
    if (h.valid() && h.t < limit) {
      limit = h.t;
      best = h;
      best.primitive = static_cast<int>(i);
    }
  }
  return best;
}

bool Scene::Occluded(const Eigen::Vector3d& origin,
                     const Eigen::Vector3d& direction,
                     double t_max) const {
  for (const Primitive& p : primitives) {
    if (p.type == PrimitiveType::kBackdrop) continue;
    if (IntersectPrimitive(p, origin, direction, 1e-9, t_max).valid()) return true;
  }
  return false;
}

std::string Scene::ToString() const {
  std::ostringstream s;
  s << "look_at=(" << look_at.x() << ", " << look_at.y() << ", " << look_at.z()
    << ") object_radius=" << object_radius << "\n";
  for (const Primitive& p : primitives) s << "  " << p.ToString() << "\n";
  return s.str();
}

void SceneOptions::Check() const {
  CheckArg(min_objects >= 1 && max_objects >= min_objects && max_objects <= 32,
           "scene: need 1 <= min_objects <= max_objects <= 32");
  CheckArg(placement_radius >= 40 && placement_radius <= 300,
           "scene: placement_radius must be in [40, 300] mm");
  CheckArg(ground_radius > placement_radius, "scene: ground_radius must exceed placement_radius");
  CheckArg(backdrop_radius > 2 * ground_radius, "scene: backdrop_radius must exceed 2*ground");
}

std::string SceneOptions::ToString() const {
  std::ostringstream s;
  s << "objects=[" << min_objects << ", " << max_objects
    << "] placement_radius=" << placement_radius << " ground_radius=" << ground_radius
    << " backdrop_radius=" << backdrop_radius;
  return s.str();
}

double ValueNoise(const Eigen::Vector3d& p, uint64_t seed) {
  double sum = 0, amp = 1, norm = 0;
  Eigen::Vector3d q = p;
  for (int octave = 0; octave < 3; ++octave) {
    sum += amp * ValueNoiseOctave(q, seed + octave * 0x51ED27ULL);
    norm += amp;
    amp *= 0.5;
    q = q * 2.03 + Eigen::Vector3d(17.1, 5.3, 11.7);
  }
  return sum / norm;
}

Eigen::Vector3d Albedo(const Material& m, const Eigen::Vector3d& p) {
  auto mix = [&](double t) { return (m.color_a + (m.color_b - m.color_a) * t).eval(); };
  auto noise = [&]() {
    const double n = ValueNoise(p / m.scale, m.noise_seed);
    return mix(std::clamp((n - 0.5) * 2.5 + 0.5, 0.0, 1.0));
  };
  switch (m.texture) {
    case TextureType::kFlat:
      return m.color_a;
    case TextureType::kNoise:
      return noise();
    case TextureType::kStripes: {
      const double s = std::sin(2 * kPi * p.dot(m.axis) / m.scale);
      return mix(std::clamp(0.5 + 2.0 * s, 0.0, 1.0));
    }
    case TextureType::kCheckers: {
      const int64_t ix = FastFloor(p.x() / m.scale + 0.25);
      const int64_t iy = FastFloor(p.y() / m.scale + 0.25);
      const int64_t iz = FastFloor(p.z() / m.scale + 0.25);
      return ((ix + iy + iz) & 1) ? m.color_b : m.color_a;
    }
    case TextureType::kNoisePatches: {
      const double patch = ValueNoiseOctave(p / (m.scale * 15), m.noise_seed ^ 0xABCDEFULL);
      const double w = std::clamp((patch - 0.5) * 8.0, 0.0, 1.0);
      const Eigen::Vector3d flat = 0.5 * (m.color_a + m.color_b);
      if (w >= 1.0) return flat;
      return noise() * (1 - w) + flat * w;
    }
  }
  return m.color_a;
}

}  // namespace m3vs::synth
