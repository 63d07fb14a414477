// One multi-view stereo training/inference sample and a batch of them.
//
// Conventions (docs/formats.md): view 0 is the reference; `intrinsics` refer to the
// pixel grid of `images` (H, W) with integer coordinates at pixel centres and no half-pixel
// terms; the network's 1/4 feature grid uses K with rows 0 and 1 divided by 4. The DTU training
// cams are stored for the 1/4 grid (160x128), so DtuTrainingDataset multiplies fx, fy, cx, cy by 4
// to give K for the 640x512 images. `extrinsics` are world->camera ([R | t; 0 0 0 1]).
#pragma once

#include <ATen/ATen.h>

#include <string>
#include <vector>

#include "m3vs/geometry/views.h"
#include "m3vs/io/mvsnet_cam.h"

namespace m3vs::data {

struct MvsSample {
  at::Tensor images;        // (V, 3, H, W) float32 RGB in [0, 1]; V = 1 + number of sources
  at::Tensor intrinsics;    // (V, 3, 3) float32, K for the (H, W) grid of `images`
  at::Tensor extrinsics;    // (V, 4, 4) float32, world->camera
  at::Tensor depth_values;  // (D) float32, depth_min + k * interval * interval_scale, k = 0..D-1
  at::Tensor depth_gt;      // (H/4, W/4) float32 reference depth, 0 = invalid; undefined if no GT
  at::Tensor mask;          // (H/4, W/4) float32 in {0, 1}; defined iff depth_gt is
  std::string scan;         // "scan1", a scene name or a scan folder name
  int ref_view = 0;         // view id of the reference (as in pair.txt / cam file names)
  std::vector<int> src_views;  // view ids of views 1..V-1
  int light = -1;              // DTU light index 0..6; -1 where not applicable
  // The reference cam in double: K for the (H, W) grid (intrinsics[0] before the float32 cast),
  // E and the depth range line as stored; infer writes the depth map's camera from it.
  io::MvsCamera ref_camera;

  bool has_depth_gt() const { return depth_gt.defined(); }
  int64_t num_views() const { return images.size(0); }
  int64_t height() const { return images.size(2); }
  int64_t width() const { return images.size(3); }
};

// A batch of samples: the tensors the network and the loss take, plus what names each sample.
struct MvsBatch {
  geometry::ViewBatch views;       // the samples' tensors with a leading B (geometry/views.h)
  std::vector<std::string> scans;  // (B)
  std::vector<int> ref_views;      // (B)
  std::vector<std::vector<int>> src_views;  // (B, V-1)
  std::vector<int> lights;                  // (B)
};

// The sample as a batch of one: its tensors with a leading B = 1 (views, no copy).
geometry::ViewBatch AsBatch(const MvsSample& sample);

// Stacks samples along a new leading B dimension. Throws InvalidArgument for an empty list, for
// samples whose shapes differ (V, H, W, D) or when only some samples carry depth_gt.
MvsBatch Collate(const std::vector<MvsSample>& samples);

// (D) float32: depth_min + k * interval, k = 0..D-1, computed in double and rounded once.
at::Tensor MakeDepthValues(double depth_min, double interval, int num_depths);

// Throws InvalidArgument unless the sample's tensors have the documented shapes and dtypes (checked
// as AsBatch(sample) by geometry::ViewBatch::Check) and src_views lists V - 1.
void CheckSample(const MvsSample& sample);

}  // namespace m3vs::data
