#include "m3vs/synth/render.h"

#include <opencv2/core.hpp>

#include <Eigen/LU>
#include <algorithm>
#include <array>
#include <cmath>
#include <sstream>

#include "m3vs/util/errors.h"
#include "m3vs/util/parallel.h"

namespace m3vs::synth {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr int kLutSize = 4096;

Eigen::Vector3d FromAngles(double azimuth_deg, double elevation_deg) {
  const double az = azimuth_deg * kPi / 180, el = elevation_deg * kPi / 180;
  return Eigen::Vector3d(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
}

// Per-pixel ray setup: direction(u, v) = base + u * du + v * dv (exact for a pinhole camera).
struct RayGen {
  Eigen::Vector3d origin, base, du, dv;
  explicit RayGen(const io::MvsCamera& camera) {
    const Eigen::Matrix3d Kinv = camera.K.inverse();
    const Eigen::Matrix3d R = camera.cam_from_world.topLeftCorner<3, 3>();
    const Eigen::Matrix3d Rt = R.transpose();
    // K^-1 has last row (0, 0, 1) for a pinhole K, so the camera z of K^-1 [u, v, 1] is 1.
    base = Rt * Kinv.col(2);
    du = Rt * Kinv.col(0);
    dv = Rt * Kinv.col(1);
    origin = camera.Center();
  }
  Eigen::Vector3d Dir(double u, double v) const { return base + u * du + v * dv; }
};

}  // namespace

std::vector<LightingCondition> MakeLightingConditions(uint64_t seed) {
  Rng rng(seed * 0x9E3779B97F4A7C15ULL + 0x1234567ULL);
  std::array<DirectionalLight, 6> keys;
  for (int i = 0; i < 6; ++i) {
    const double az = -90 + (i - 2.5) * 40 + rng.Uniform(-8, 8);
    const double el = (i % 2 == 0 ? 60 : 38) + rng.Uniform(-6, 6);
    keys[i].direction = FromAngles(az, el);
    keys[i].intensity = rng.Uniform(0.75, 0.95);
  }
  std::vector<LightingCondition> conditions;
  for (int i = 0; i < 6; ++i) {
    LightingCondition c;
    c.ambient = 0.12 + 0.02 * i;
    c.lights.push_back(keys[i]);
    DirectionalLight fill = keys[(i + 3) % 6];
    fill.intensity = 0.2;
    c.lights.push_back(fill);
    conditions.push_back(c);
  }
  LightingCondition all;
  all.ambient = 0.2;
  for (DirectionalLight l : keys) {
    l.intensity *= 0.22;
    all.lights.push_back(l);
  }
  conditions.push_back(all);
  return conditions;
}

void RenderOptions::Check() const {
  CheckArg(supersampling >= 1 && supersampling <= 8, "render: supersampling must be in [1, 8]");
  CheckArg(specular >= 0 && specular <= 10, "render: specular must be in [0, 10]");
  CheckArg(gamma > 0.1 && gamma < 10, "render: gamma must be in (0.1, 10)");
}

std::string RenderOptions::ToString() const {
  std::ostringstream s;
  s << "supersampling=" << supersampling << "x" << supersampling << " specular=" << specular
    << " gamma=" << gamma << " threads=" << threads;
  return s.str();
}

std::vector<cv::Mat> RenderImages(const Scene& scene,
                                  const io::MvsCamera& camera,
                                  const cv::Size& size,
                                  const std::vector<LightingCondition>& conditions,
                                  const RenderOptions& options) {
  options.Check();
  CheckArg(size.width > 0 && size.height > 0, "render: image size must be positive");
  CheckArg(!conditions.empty(), "render: need at least one lighting condition");
  const int W = size.width, H = size.height, C = static_cast<int>(conditions.size());
  std::vector<cv::Mat> images;
  for (int c = 0; c < C; ++c) images.emplace_back(H, W, CV_8UC3);
  std::array<uint8_t, kLutSize + 1> lut;
  for (int i = 0; i <= kLutSize; ++i) {
    lut[i] = static_cast<uint8_t>(
        std::lround(255.0 * std::pow(static_cast<double>(i) / kLutSize, 1.0 / options.gamma)));
  }
  const RayGen gen(camera);
  const int s = options.supersampling;
  const double inv_samples = 1.0 / (s * s);
  ParallelForDynamic(H, options.threads, [&](int64_t row) {
    const int y = static_cast<int>(row);
    std::vector<Eigen::Vector3d> acc(static_cast<size_t>(C));
    for (int x = 0; x < W; ++x) {
      for (auto& a : acc) a.setZero();
      for (int sy = 0; sy < s; ++sy) {
        for (int sx = 0; sx < s; ++sx) {
          const double u = x + (sx + 0.5) / s - 0.5, v = y + (sy + 0.5) / s - 0.5;
          const Eigen::Vector3d d = gen.Dir(u, v);
          const Hit hit = scene.Intersect(gen.origin, d);
          if (!hit.valid()) continue;
          const Primitive& prim = scene.primitives[hit.primitive];
          const Eigen::Vector3d p = gen.origin + hit.t * d;
          const Eigen::Vector3d view = -d.normalized();
          Eigen::Vector3d n = hit.normal;
          if (n.dot(view) < 0) n = -n;
          const Eigen::Vector3d albedo = Albedo(prim.material, p);
          const double ks = prim.material.specular * options.specular;
          for (int c = 0; c < C; ++c) {
            const LightingCondition& cond = conditions[c];
            double diffuse = cond.ambient, spec = 0.0;
            for (const DirectionalLight& l : cond.lights) {
              const double nl = n.dot(l.direction);
              if (nl <= 0) continue;
              diffuse += l.intensity * nl;
              if (ks > 0) {
                const double nh = n.dot((l.direction + view).normalized());
                if (nh > 0) spec += l.intensity * std::pow(nh, prim.material.shininess);
              }
            }
            acc[c] += albedo * diffuse + Eigen::Vector3d::Constant(ks * spec);
          }
        }
      }
      for (int c = 0; c < C; ++c) {
        uint8_t* px = images[c].ptr<uint8_t>(y) + 3 * x;
        for (int k = 0; k < 3; ++k) {
          const double value = std::clamp(acc[c][k] * inv_samples, 0.0, 1.0);
          px[k] = lut[static_cast<int>(value * kLutSize + 0.5)];
        }
      }
    }
  });
  return images;
}

DepthRender RenderDepth(const Scene& scene,
                        const io::MvsCamera& camera,
                        const cv::Size& size,
                        const DepthRange& range,
                        int threads) {
  CheckArg(size.width > 0 && size.height > 0, "render: image size must be positive");
  CheckArg(range.min > 0 && range.max > range.min, "render: need 0 < depth min < depth max");
  DepthRender out;
  out.depth = cv::Mat(size, CV_32FC1);
  out.surface = cv::Mat(size, CV_32SC1);
  const RayGen gen(camera);
  ParallelForDynamic(size.height, threads, [&](int64_t row) {
    const int y = static_cast<int>(row);
    float* depth = out.depth.ptr<float>(y);
    int32_t* surface = out.surface.ptr<int32_t>(y);
    for (int x = 0; x < size.width; ++x) {
      const Hit hit = scene.Intersect(gen.origin, gen.Dir(x, y));
      const bool ok = hit.valid() &&
                      scene.primitives[hit.primitive].type != PrimitiveType::kBackdrop &&
                      hit.t >= range.min && hit.t <= range.max;
      depth[x] = ok ? static_cast<float>(hit.t) : 0.0f;
      surface[x] = ok ? hit.SurfaceId() : -1;
    }
  });
  return out;
}

}  // namespace m3vs::synth
