// MakeRandomScene: objects on a table, deterministic for (seed, scan).
#include <algorithm>
#include <cmath>
#include <utility>
#include <vector>

#include "m3vs/synth/scene.h"

namespace m3vs::synth {
namespace {

constexpr double kPi = 3.14159265358979323846;

Eigen::Vector3d RandomColor(Rng& rng, double lo, double hi) {
  return Eigen::Vector3d(rng.Uniform(lo, hi), rng.Uniform(lo, hi), rng.Uniform(lo, hi));
}

Material RandomMaterial(Rng& rng, TextureType texture) {
  Material m;
  m.texture = texture;
  m.color_a = RandomColor(rng, 0.45, 0.95);
  m.color_b = m.color_a.cwiseProduct(RandomColor(rng, 0.12, 0.45));
  m.noise_seed = rng.Next();
  switch (texture) {
    case TextureType::kNoise:
    case TextureType::kNoisePatches:
      m.scale = rng.Uniform(1.5, 3.0);
      break;
    case TextureType::kStripes:
      m.scale = rng.Uniform(5.0, 10.0);
      break;
    case TextureType::kCheckers:
      m.scale = rng.Uniform(8.0, 15.0);
      break;
    case TextureType::kFlat:
      m.scale = 1.0;
      break;
  }
  Eigen::Vector3d axis(rng.Uniform(-1, 1), rng.Uniform(-1, 1), rng.Uniform(-1, 1));
  m.axis = axis.norm() > 1e-3 ? axis.normalized() : Eigen::Vector3d::UnitX();
  if (rng.Uniform() < 0.5) {
    m.specular = rng.Uniform(0.3, 0.8);
    m.shininess = rng.Uniform(20, 80);
  }
  return m;
}

// Radius of the object's footprint on the ground around (center.x, center.y).
double Footprint(const Primitive& p) {
  switch (p.type) {
    case PrimitiveType::kBox:
      return std::hypot(p.half_size.x(), p.half_size.y());
    default:
      return p.radius;
  }
}

// Radius of a sphere around `center` that bounds the object.
double Extent(const Primitive& p, const Eigen::Vector3d& center) {
  switch (p.type) {
    case PrimitiveType::kSphere:
      return (p.center - center).norm() + p.radius;
    case PrimitiveType::kBox:
      return (p.center - center).norm() + p.half_size.norm();
    case PrimitiveType::kCylinder: {
      const Eigen::Vector3d mid = p.center + Eigen::Vector3d(0, 0, 0.5 * p.height);
      return (mid - center).norm() + std::hypot(p.radius, 0.5 * p.height);
    }
    default:
      return 0.0;
  }
}

Primitive RandomShape(Rng& rng, PrimitiveType type, double shrink) {
  Primitive p;
  p.type = type;
  switch (type) {
    case PrimitiveType::kSphere:
      p.radius = rng.Uniform(30, 60) * shrink;
      p.center.z() = p.radius * rng.Uniform(0.8, 1.0);  // resting, slightly sunk into the table
      break;
    case PrimitiveType::kBox:
      p.half_size =
          Eigen::Vector3d(rng.Uniform(20, 50), rng.Uniform(20, 50), rng.Uniform(20, 60)) * shrink;
      p.center.z() = p.half_size.z();
      p.set_yaw(rng.Uniform(0, kPi));
      break;
    default:
      p.radius = rng.Uniform(18, 40) * shrink;
      p.height = rng.Uniform(40, 130) * shrink;
      p.center.z() = 0;
      break;
  }
  return p;
}

}  // namespace

Scene MakeRandomScene(uint64_t seed, int scan, const SceneOptions& options) {
  options.Check();
  Rng rng(seed * 0x2545F4914F6CDD1DULL + static_cast<uint64_t>(scan) * 0x9E3779B97F4A7C15ULL + 7);
  const int n = rng.UniformInt(options.min_objects, options.max_objects);

  // Shapes: each kind at least once (when n >= 3), then random; shuffled.
  std::vector<PrimitiveType> types = {
      PrimitiveType::kSphere, PrimitiveType::kBox, PrimitiveType::kCylinder};
  while (static_cast<int>(types.size()) < n) {
    types.push_back(static_cast<PrimitiveType>(rng.UniformInt(0, 2)));
  }
  types.resize(n);
  for (int i = n - 1; i > 0; --i) std::swap(types[i], types[rng.UniformInt(0, i)]);
  // Textures: noise, a repeated pattern and a textureless one first, then random.
  std::vector<TextureType> textures = {
      TextureType::kNoise,
      rng.Uniform() < 0.5 ? TextureType::kStripes : TextureType::kCheckers,
      TextureType::kFlat};
  while (static_cast<int>(textures.size()) < n) {
    textures.push_back(static_cast<TextureType>(rng.UniformInt(0, 4)));
  }
  textures.resize(n);

  Scene scene;
  std::vector<Primitive> objects;
  for (int i = 0; i < n; ++i) {
    double shrink = 1.0;
    bool placed = false;
    for (int attempt = 0; attempt < 400 && !placed; ++attempt) {
      if (attempt > 0 && attempt % 100 == 0) shrink *= 0.8;
      Primitive p = RandomShape(rng, types[i], shrink);
      const double foot = Footprint(p);
      const double reach = options.placement_radius - foot;
      if (reach <= 0) continue;
      const double r = reach * std::sqrt(rng.Uniform()), phi = rng.Uniform(0, 2 * kPi);
      p.center.x() = r * std::cos(phi);
      p.center.y() = r * std::sin(phi);
      bool overlaps = false;
      for (const Primitive& q : objects) {
        const double dist = std::hypot(p.center.x() - q.center.x(), p.center.y() - q.center.y());
        if (dist < foot + Footprint(q) + 5.0) overlaps = true;
      }
      if (overlaps) continue;
      p.material = RandomMaterial(rng, textures[i]);
      objects.push_back(p);
      placed = true;
    }
  }
  double top = 0;
  for (const Primitive& p : objects) {
    const double h = p.type == PrimitiveType::kSphere ? p.center.z() + p.radius
                     : p.type == PrimitiveType::kBox  ? 2 * p.half_size.z()
                                                      : p.height;
    top = std::max(top, h);
  }
  scene.look_at = Eigen::Vector3d(0, 0, 0.4 * top);
  for (const Primitive& p : objects) {
    scene.object_radius = std::max(scene.object_radius, Extent(p, scene.look_at));
  }
  scene.primitives = objects;

  Primitive ground;
  ground.type = PrimitiveType::kGround;
  ground.radius = options.ground_radius;
  ground.material = RandomMaterial(
      rng, rng.Uniform() < 0.5 ? TextureType::kNoisePatches : TextureType::kCheckers);
  if (ground.material.texture == TextureType::kCheckers) ground.material.scale *= 1.5;
  ground.material.specular = 0.0;
  scene.primitives.push_back(ground);

  Primitive backdrop;
  backdrop.type = PrimitiveType::kBackdrop;
  backdrop.radius = options.backdrop_radius;
  backdrop.material = RandomMaterial(rng, TextureType::kNoise);
  backdrop.material.scale = 40.0;
  backdrop.material.color_a *= 0.5;
  backdrop.material.color_b *= 0.5;
  backdrop.material.specular = 0.0;
  scene.primitives.push_back(backdrop);
  return scene;
}

}  // namespace m3vs::synth
