// Ray-cast rendering of synthetic scenes: anti-aliased Lambertian (+ optional Blinn-Phong) images
// under several lighting conditions at once, and exact GT z-depth at pixel centres.
#pragma once

#include <opencv2/core/mat.hpp>

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "m3vs/synth/rig.h"
#include "m3vs/synth/scene.h"

namespace m3vs::synth {

inline constexpr int kNumLightConditions = 7;  // as DTU

struct DirectionalLight {
  Eigen::Vector3d direction = Eigen::Vector3d::UnitZ();  // unit, from the surface to the light
  double intensity = 1.0;
};

struct LightingCondition {
  double ambient = 0.2;
  std::vector<DirectionalLight> lights;
};

// DTU-like lighting: conditions 0..5 a key light from six directions around the object (plus a
// weak fill), condition 6 all six at once (softer). Fixed in the world; jittered by `seed`.
std::vector<LightingCondition> MakeLightingConditions(uint64_t seed);

struct RenderOptions {
  int supersampling = 2;  // s x s samples per pixel on a regular sub-pixel grid (1 = none)
  double specular = 1.0;  // multiplier on every material's Blinn-Phong strength (0 = off)
  double gamma = 2.2;     // display gamma applied to the linear radiance
  int threads = 0;        // <= 0: every core

  void Check() const;
  std::string ToString() const;
};

// Renders `camera` at image `size` under each of `conditions` in one pass (one ray cast per
// sample). Returns conditions.size() images, each (size.height, size.width) CV_8UC3 RGB.
std::vector<cv::Mat> RenderImages(const Scene& scene,
                                  const io::MvsCamera& camera,
                                  const cv::Size& size,
                                  const std::vector<LightingCondition>& conditions,
                                  const RenderOptions& options);

struct DepthRange {
  double min = 425.0;   // mm
  double max = 931.15;  // mm (425 + 191 * 2.65: the last of DTU's 192 hypotheses)
};

struct DepthRender {
  cv::Mat depth;    // `size` CV_32FC1: z-depth of the first hit at the pixel centre, mm; 0 where
                    // the hit is the backdrop or outside `range`
  cv::Mat surface;  // `size` CV_32SC1: Hit::SurfaceId() of that hit, -1 where depth is 0
};

// Exact GT depth: one ray through each pixel centre (integer coordinates), no supersampling.
DepthRender RenderDepth(const Scene& scene,
                        const io::MvsCamera& camera,
                        const cv::Size& size,
                        const DepthRange& range,
                        int threads = 0);

}  // namespace m3vs::synth
