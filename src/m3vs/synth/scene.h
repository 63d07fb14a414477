// Analytic synthetic scenes: a few primitives (spheres, boxes, vertical cylinders) resting on a
// finite ground plane (a round table) inside a backdrop sphere, with procedural solid textures.
// World units are millimetres, world +z is up and the ground is the plane z = 0.
//
// Rays are r(t) = origin + t * direction with an UNNORMALISED direction; when the direction's
// camera-z component is 1 (direction = R^T K^-1 [u, v, 1]), t is the z-depth of the hit.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

namespace m3vs::synth {

enum class PrimitiveType { kSphere, kBox, kCylinder, kGround, kBackdrop };
enum class TextureType {
  kNoise,         // fine random texture (value-noise fBm, features of a few mm)
  kStripes,       // repeated pattern: parallel stripes
  kCheckers,      // repeated pattern: 3-D checkerboard
  kFlat,          // textureless: one colour
  kNoisePatches,  // fine noise with large textureless patches
};

struct Material {
  TextureType texture = TextureType::kFlat;
  Eigen::Vector3d color_a = Eigen::Vector3d::Constant(0.7);  // linear RGB albedo in [0, 1]
  Eigen::Vector3d color_b = Eigen::Vector3d::Constant(0.3);  // second colour of the pattern
  double scale = 4.0;  // feature size / stripe period / checker cell, mm
  Eigen::Vector3d axis = Eigen::Vector3d::UnitX();  // stripe normal direction (unit)
  double specular = 0.0;    // Blinn-Phong strength (before the global multiplier)
  double shininess = 40.0;  // Blinn-Phong exponent
  uint64_t noise_seed = 0;  // lattice hash seed of the noise textures
};

// One primitive. Which fields matter depends on `type`:
//   kSphere:   center, radius
//   kBox:      center, half_size (local x, y, z), yaw() (rotation about +z, radians)
//   kCylinder: center (centre of the BOTTOM cap), radius, height; axis +z
//   kGround:   plane z = center.z, disc of `radius` around (center.x, center.y)
//   kBackdrop: sphere of `radius` around center, seen from inside
struct Primitive {
  PrimitiveType type = PrimitiveType::kSphere;
  Eigen::Vector3d center = Eigen::Vector3d::Zero();
  Eigen::Vector3d half_size = Eigen::Vector3d::Ones();
  double radius = 1.0;
  double height = 1.0;
  Material material;

  // Objects of interest: spheres, boxes and cylinders (they make the GT point cloud).
  bool IsObject() const;
  // Surface area of the object (objects only; 0 for ground and backdrop).
  double Area() const;
  // Signed distance of `p` to the surface (negative inside). Exact for sphere, box, cylinder;
  // for the ground the distance to the plane z = center.z, for the backdrop radius - |p - c|.
  double SignedDistance(const Eigen::Vector3d& p) const;
  std::string ToString() const;
  // The box yaw (radians) with its cosine and sine, kept together (every ray needs them).
  double yaw() const { return yaw_; }
  double cos_yaw() const { return cos_yaw_; }
  double sin_yaw() const { return sin_yaw_; }
  void set_yaw(double yaw);

 private:
  double yaw_ = 0.0, cos_yaw_ = 1.0, sin_yaw_ = 0.0;
};

// Number of face ids per primitive: surface id = primitive index * kFacesPerPrimitive + face.
// Faces: sphere/ground/backdrop 0; box 0..5 (+x -x +y -y +z -z); cylinder 0 side, 1 top, 2 bottom.
inline constexpr int kFacesPerPrimitive = 8;

struct Hit {
  double t = 0.0;      // ray parameter (z-depth for camera rays)
  int primitive = -1;  // index into Scene::primitives, -1 = miss
  int face = 0;
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();  // unit, outward (inward for the backdrop)

  bool valid() const { return primitive >= 0; }
  int SurfaceId() const { return primitive < 0 ? -1 : primitive * kFacesPerPrimitive + face; }
};

struct Scene {
  std::vector<Primitive> primitives;
  Eigen::Vector3d look_at = Eigen::Vector3d::Zero();  // where the cameras look (object centre)
  double object_radius = 0.0;                         // objects lie within this of look_at

  // The nearest hit with t in (t_min, t_max), or an invalid Hit.
  Hit Intersect(const Eigen::Vector3d& origin,
                const Eigen::Vector3d& direction,
                double t_min = 1e-6,
                double t_max = 1e30) const;
  // True when the segment origin -> origin + t_max * direction hits anything with t < t_max.
  bool Occluded(const Eigen::Vector3d& origin,
                const Eigen::Vector3d& direction,
                double t_max) const;
  std::string ToString() const;
};

// Intersection of one primitive (exposed for tests).
Hit IntersectPrimitive(const Primitive& primitive,
                       const Eigen::Vector3d& origin,
                       const Eigen::Vector3d& direction,
                       double t_min,
                       double t_max);

struct SceneOptions {
  int min_objects = 4;  // number of objects, drawn in [min_objects, max_objects]
  int max_objects = 6;
  double placement_radius = 130;  // object footprints lie within this disc around the origin, mm
  double ground_radius = 600;     // the table (ground disc), mm
  double backdrop_radius = 2500;  // the backdrop sphere, mm (beyond every depth range)

  void Check() const;
  std::string ToString() const;
};

// A random scene, deterministic for (seed, scan). Every scene has at least one object with fine
// noise, one with stripes or checkers and one textureless object; the ground has noise with
// textureless patches or checkers.
Scene MakeRandomScene(uint64_t seed, int scan, const SceneOptions& options = {});

// The albedo (linear RGB, [0, 1]) of `material` at world point `p`.
Eigen::Vector3d Albedo(const Material& material, const Eigen::Vector3d& p);

// Deterministic value-noise fBm in [0, 1] (3 octaves) at `p` (in units of the feature size).
double ValueNoise(const Eigen::Vector3d& p, uint64_t seed);

// A small deterministic RNG (SplitMix64) so scenes do not depend on the standard library's
// distribution implementations.
class Rng {
 public:
  explicit Rng(uint64_t seed) : state_(seed) {}
  uint64_t Next();
  double Uniform();                      // [0, 1)
  double Uniform(double lo, double hi);  // [lo, hi)
  int UniformInt(int lo, int hi);        // [lo, hi]

 private:
  uint64_t state_;
};

}  // namespace m3vs::synth
