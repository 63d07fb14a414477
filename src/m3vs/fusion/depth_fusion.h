// Depth-map fusion: photometric + geometric filtering of per-view depth maps and back-projection
// of the surviving pixels into one coloured point cloud (docs/fusion-and-evaluation.md).
//
//   kMvsnet  (MVSNet_pytorch / M3VSNet eval.py): keep pixel (u, v) of reference view r iff
//     confidence > confidence_threshold, and at least min_consistent_views of r's pair.txt sources
//     s pass the ref -> src -> ref check: project (u, v, d_r) into s, sample d_s bilinearly
//     (cv::remap INTER_LINEAR, zero border), back-project and reproject into r, giving
//     (u', v', d'); consistent iff |(u', v') - (u, v)| < max_reproj_error and
//     |d' - d_r| / d_r < max_relative_depth_diff. The point is the back-projection of
//     d_avg = (d_r + sum of the consistent d') / (1 + #consistent).
//   kDynamic (D2HC-RMVSNet "dypcd"): a source passes level n when the reprojection error is
//     < n * dynamic_reproj_base and the relative difference < n * dynamic_relative_base; the pixel
//     is consistent iff for some n in [dynamic_min_level, min(N_src, dynamic_max_level)] at least
//     n sources pass level n. d_avg averages the d' of the sources passing the loosest level
//     (dynamic_max_level).
// Everything is computed at depth-map resolution: with the depth map's own camera where the view
// has one (FusionView::depth_camera, DEPTHS/cams/), else with K scaled by ComputeDepthScale. A
// source projection behind the source camera (z <= 0) counts as inconsistent. Duplicate points
// seen by several views are all kept (no "used pixel" suppression, as in the release).
//
// Colour: image pixel (round((u - ox) / sx), round((v - oy) / sy)) of the reference image, i.e.
// the image pixel that the depth map's intrinsics map depth pixel (u, v) to: (4u, 4v) for K/4
// (sx = fx_depth / fx, ox = cx_depth - sx cx, likewise y; 0 offsets for a guessed scale). (The
// release samples ref_img[1::4, 1::4], i.e. (4u+1, 4v+1), one full-resolution pixel off from its
// own K/4.) Normal (optional): the reference normal map at (u, v), rotated from camera to world
// frame.
#pragma once

#include <opencv2/core/mat.hpp>

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "m3vs/io/mvsnet_cam.h"
#include "m3vs/io/ply.h"

namespace m3vs::fusion {

enum class FusionMethod {
  kMvsnet,   // fixed thresholds (6.1)
  kDynamic,  // dynamic consistency, "dypcd" (6.3)
};
std::string ToString(FusionMethod method);  // "mvsnet", "dypcd"
// Parses "mvsnet" / "dypcd" (also "dynamic"); throws InvalidArgument otherwise.
FusionMethod ParseFusionMethod(const std::string& name);

struct FusionOptions {
  FusionMethod method = FusionMethod::kMvsnet;
  // Photometric mask: confidence > threshold (strict). Views without a confidence map skip it.
  double confidence_threshold = 0.8;
  // Per-scene rule (0 = off, MVSNet's fixed filter): the threshold is min(confidence_threshold,
  // the q-quantile of the confidences of every valid depth pixel of the fused views), so a scene
  // whose network is less confident (real photographs) keeps its best (1 - q) share of pixels
  // for the geometric check, while a confident one (DTU-style, synthetic) keeps
  // confidence_threshold. docs/real-scenes.md has the measurements behind the default.
  double confidence_quantile = 0.5;
  // Sources per reference view: the first num_sources of its pair.txt list (<= 0: all of them).
  int num_sources = 10;
  // kMvsnet thresholds (strict "<"), at depth-map resolution.
  double max_reproj_error = 1.0;          // pixels
  double max_relative_depth_diff = 0.01;  // |d' - d| / d
  int min_consistent_views = 3;           // ">=": at least this many consistent sources
  // kDynamic thresholds: level n allows n * base.
  double dynamic_reproj_base = 0.25;          // pixels
  double dynamic_relative_base = 1.0 / 1300;  // relative depth difference
  int dynamic_min_level = 2;
  int dynamic_max_level = 10;
  // Depth-grid scale relative to the camera/image resolution for views without a depth_camera;
  // 0 = auto (see ComputeDepthScale).
  double depth_scale = 0.0;
  // Keep the per-view photo/geo/final masks in the result (for PNG output).
  bool keep_masks = false;
  // Also run the geometric check where the photometric mask already failed (only changes the
  // geo mask and its statistics, not the cloud). Forced on by keep_masks.
  bool full_geo_mask = false;
  int threads = 0;            // <= 0: every core
  bool show_progress = true;  // progress bar on stderr

  void Check() const;
  std::string ToString() const;
};

// One view, as loaded from disk (fusion_io.h) or built in memory.
struct FusionView {
  int id = 0;            // view id used in pair.txt
  io::MvsCamera camera;  // K refers to image_size
  cv::Size image_size;   // the resolution of camera.K (and of `image` when given)
  // The depth map's camera (K at the depth map's resolution, DEPTHS/cams/); its extrinsic must
  // equal camera's. Unset: K is camera.K scaled by ComputeDepthScale (a guess from the sizes).
  std::optional<io::MvsCamera> depth_camera;
  cv::Mat depth;       // (H, W) CV_32FC1; <= 0 or non-finite = no depth
  cv::Mat confidence;  // (H, W) CV_32FC1 in [0, 1], or empty (no photometric mask)
  cv::Mat image;       // (H_img, W_img) CV_8UC3 RGB, or empty (no colour)
  cv::Mat normal;      // (H, W) CV_32FC3 camera-frame normals, or empty
};

struct ViewFusionStats {
  int id = 0;
  int64_t valid = 0;  // pixels with a depth
  int64_t photo = 0;  // passed the photometric mask
  int64_t geo = 0;    // passed the geometric check (see FusionOptions::full_geo_mask)
  int64_t fused = 0;  // points contributed (photo and geo)
  int num_sources = 0;
};

struct ViewMasks {
  int id = 0;
  cv::Mat photo, geo, final;  // (H, W) CV_8UC1, 255 = pass
};

struct FusionResult {
  io::PointCloud cloud;                // colours if every view has an image; normals likewise
  std::vector<ViewFusionStats> stats;  // one per fused (reference) view, in pair.txt order
  std::vector<ViewMasks> masks;        // same order; empty unless keep_masks
  double seconds = 0.0;                // wall time of the filtering and back-projection
  double confidence_threshold = 0.0;   // the photometric threshold used (after the scene rule)
};

// The photometric threshold of `options` for these views (see confidence_quantile).
double SceneConfidenceThreshold(const std::vector<FusionView>& views, const FusionOptions& options);

// Fuses every view listed in `pairs` (ref ids) using its listed sources. Every referenced id must
// be in `views`; depth/confidence/normal sizes must agree within a view and the sources may have
// other sizes. Throws DataError for missing views or mismatched sizes, InvalidArgument for bad
// options or types.
FusionResult FuseDepthMaps(const std::vector<FusionView>& views,
                           const io::PairFile& pairs,
                           const FusionOptions& options);

}  // namespace m3vs::fusion
