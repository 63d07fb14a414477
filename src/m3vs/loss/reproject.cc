#include "m3vs/loss/reproject.h"

#include <ATen/ATen.h>

#include "m3vs/loss/pixel_sampler.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/tensor_checks.h"

namespace m3vs::loss {
namespace {

// (B, h, w, 2) grid for grid_sample (align_corners = true) from pixel positions (B, h, w), as
// x * (2 / (w - 1)) - 1, not geometry::NormalizePixels's x / ((w - 1) / 2) - 1: the float
// rounding the models were trained with (the two differ in the last bit).
at::Tensor AlignedGrid(const at::Tensor& x, const at::Tensor& y, int64_t height, int64_t width) {
  CheckArg(height >= 2 && width >= 2, "loss: maps must be at least 2 x 2 pixels to be sampled");
  return at::stack({x * (2.0 / (width - 1)) - 1.0, y * (2.0 / (height - 1)) - 1.0}, -1);
}

}  // namespace

at::Tensor SampleWarped(const at::Tensor& source, const geometry::DepthWarp& warp) {
  CheckShape(source, {kAnyDim, kAnyDim, kAnyDim, kAnyDim}, "source");
  const auto x = warp.pixels.select(-1, 0), y = warp.pixels.select(-1, 1);
  if (PixelSamplerSupports(source)) return SampleAtPixelsCpu(source, x, y);
  const auto grid =
      AlignedGrid(x.to(source.dtype()), y.to(source.dtype()), source.size(2), source.size(3));
  return geometry::SampleBilinear(source, grid);
}

at::Tensor ResampleAligned(const at::Tensor& map, int64_t out_h, int64_t out_w, double step) {
  CheckShape(map, {kAnyDim, kAnyDim, kAnyDim, kAnyDim}, "map");
  const auto opts = map.options().requires_grad(false);
  const auto xs = (at::arange(out_w, opts) * step).view({1, out_w}).expand({out_h, out_w});
  const auto ys = (at::arange(out_h, opts) * step).view({out_h, 1}).expand({out_h, out_w});
  const auto grid = AlignedGrid(xs, ys, map.size(2), map.size(3))
                        .unsqueeze(0)
                        .expand({map.size(0), out_h, out_w, 2});
  return geometry::SampleBilinear(map, grid, geometry::Padding::kBorder);
}

}  // namespace m3vs::loss
