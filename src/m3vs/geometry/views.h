// The multi-view batch every layer above passes around (data collates it, model, loss and train
// consume it): one type with its shapes, its checks and its one device move (docs/architecture.md,
// "The path of a batch").
//
// Conventions (geometry/camera.h, docs/formats.md): view 0 is the reference; `intrinsics` are for
// the pixel grid of `images` (H, W), integer coordinates at pixel centres; the network's 1/4 grid
// (H/4, W/4) uses K with rows 0 and 1 divided by 4. `extrinsics` are world->camera.
#pragma once

#include <ATen/core/Tensor.h>
#include <c10/core/Device.h>

#include <cstdint>
#include <string>

namespace m3vs::geometry {

// The size of a multi-view problem: the one declaration behind data::ViewOptions and train's
// DataOptions, AdaptOptions and ProfileOptions (their config keys and flags keep their names:
// docs/configuration.md). The owners add their own limits in their Check().
struct ViewOptions {
  int num_views = 3;             // V: the reference plus V - 1 sources (paper: 3)
  int num_depth = 192;           // D depth hypotheses
  double interval_scale = 1.06;  // hypothesis spacing = the cams' interval * this (release: 1.06)

  void Check() const;  // InvalidArgument unless V >= 1, D >= 2 and interval_scale > 0
  // "num_views=3, num_depth=192, interval_scale=1.06"
  std::string ToString() const;
};

struct ViewBatch {
  at::Tensor images;        // (B, V, 3, H, W) float32 RGB in [0, 1], view 0 = reference
  at::Tensor intrinsics;    // (B, V, 3, 3) float32, K for the (H, W) grid of `images`
  at::Tensor extrinsics;    // (B, V, 4, 4) float32, world -> camera ([R | t; 0 0 0 1])
  at::Tensor depth_values;  // (B, D) float32 reference depth hypotheses
  at::Tensor depth_gt;      // (B, H/4, W/4) float32, 0 = invalid; optional (supervised, validation)
  at::Tensor mask;          // (B, H/4, W/4) float32 in {0, 1}; defined iff depth_gt is

  int64_t size() const { return images.defined() ? images.size(0) : 0; }  // B
  // V, D, H, W of a batch that passes Check().
  int64_t num_views() const { return images.size(1); }
  int64_t num_depth() const { return depth_values.size(1); }
  int64_t height() const { return images.size(3); }
  int64_t width() const { return images.size(4); }
  bool has_depth_gt() const { return depth_gt.defined(); }

  // Throws InvalidArgument, naming the tensor and its shape or dtype, unless every tensor has the
  // shape and dtype above and lies on the device of `images`.
  void Check() const;
  // "B=1 V=3 H=512 W=640 D=192 depth_gt=1 device=cpu" (for logs and error messages).
  std::string ToString() const;
  // A copy with every defined tensor on `device`. With non_blocking, a copy from pinned memory
  // (the loader's) does not wait for the transfer; unpinned sources always copy synchronously.
  ViewBatch To(const c10::Device& device, bool non_blocking = true) const;
};

}  // namespace m3vs::geometry
