#include "m3vs/model/cost_regularization.h"

#include <ATen/ATen.h>
#include <c10/core/GradMode.h>
#include <torch/csrc/autograd/grad_mode.h>

#include <algorithm>
#include <utility>

#include "m3vs/util/errors.h"
#include "m3vs/util/tensor_checks.h"

namespace m3vs::model {

namespace nn = torch::nn;

CostRegNetImpl::CostRegNetImpl() {
  conv0 = register_module("conv0", ConvBnReLU3d(32, 8, 1));
  conv1 = register_module("conv1", ConvBnReLU3d(8, 16, 2));
  conv2 = register_module("conv2", ConvBnReLU3d(16, 16, 1));
  conv3 = register_module("conv3", ConvBnReLU3d(16, 32, 2));
  conv4 = register_module("conv4", ConvBnReLU3d(32, 32, 1));
  conv5 = register_module("conv5", ConvBnReLU3d(32, 64, 2));
  conv6 = register_module("conv6", ConvBnReLU3d(64, 64, 1));
  conv7 = register_module("conv7", DeconvBnReLU3d(64, 32));
  conv9 = register_module("conv9", DeconvBnReLU3d(32, 16));
  conv11 = register_module("conv11", DeconvBnReLU3d(16, 8));
  prob = register_module("prob", nn::Conv3d(nn::Conv3dOptions(8, 1, 3).padding(1).bias(true)));
}

at::Tensor CostRegNetImpl::forward(at::Tensor volume) {
  CheckShape(volume, {kAnyDim, 32, kAnyDim, kAnyDim, kAnyDim}, "cost volume");
  CheckArg(volume.size(2) % 8 == 0 && volume.size(3) % 8 == 0 && volume.size(4) % 8 == 0,
           "CostRegNet: D, H/4 and W/4 must be multiples of 8 (got D " +
               std::to_string(volume.size(2)) + ", " + std::to_string(volume.size(3)) + "x" +
               std::to_string(volume.size(4)) + ")");
  auto x0 = conv0(volume);
  volume = at::Tensor();  // autograd keeps its own reference where it needs one
  return Decode(std::move(x0), /*slab=*/0);
}

namespace {

// Planes [d0 - 1, d0 + n + 1) of x (B, C, D, H, W), with zero planes standing in beyond its
// ends (a k3 convolution's zero padding along D): (B, C, n + 2, H, W), a view where it can be.
at::Tensor HaloSlab(const at::Tensor& x, int64_t d0, int64_t n) {
  const int64_t depth = x.size(2);
  const int64_t lo = std::max<int64_t>(0, d0 - 1), hi = std::min(depth, d0 + n + 1);
  auto v = x.narrow(2, lo, hi - lo);
  const int64_t front = d0 == lo ? 1 : 0, back = hi == d0 + n ? 1 : 0;
  if (front || back) v = at::constant_pad_nd(v, {0, 0, 0, 0, front, back});
  return v;
}

}  // namespace

at::Tensor CostRegNetImpl::ForwardInSlabs(const VolumePlanes& planes,
                                          at::IntArrayRef sizes,
                                          const at::TensorOptions& options,
                                          int64_t slab) {
  CheckArg(sizes.size() == 5 && sizes[1] == 32,
           "CostRegNet::ForwardInSlabs: sizes (B, 32, D, H, W)");
  const int64_t depth = sizes[2];
  CheckArg(depth > 0 && depth % 8 == 0, "CostRegNet: D must be a positive multiple of 8");
  CheckArg(slab > 0, "CostRegNet::ForwardInSlabs: slab must be > 0");
  slab = std::min(slab, depth);
  // Plane i of a slab starting at d0 is volume plane d0 - 1 + i.
  auto buffer = at::empty({sizes[0], 32, slab + 2, sizes[3], sizes[4]}, options);
  at::Tensor x0;  // (B, 8, D, H, W)
  for (int64_t d0 = 0; d0 < depth; d0 += slab) {
    const int64_t n = std::min(slab, depth - d0);
    // Built planes: [1, n + 2) of the first slab, [2, n + 2) of later ones (0 and 1 are moved
    // from the previous slab's slab and slab + 1: every slab but the last is full), fewer where
    // the volume ends.
    const int64_t first = d0 == 0 ? 1 : 2;
    const int64_t built = std::min(n + 2, depth - d0 + 1) - first;
    if (d0 == 0) {
      buffer.narrow(2, 0, 1).zero_();
    } else {
      auto tail = buffer.narrow(2, slab, 2);
      buffer.narrow(2, 0, 2).copy_(slab >= 2 ? tail : tail.clone());  // slab 1: they overlap
    }
    if (built > 0) planes(d0 - 1 + first, buffer.narrow(2, first, built));
    if (first + built < n + 2) buffer.narrow(2, first + built, n + 2 - first - built).zero_();
    auto y = conv0->ForwardDepthSlab(buffer.narrow(2, 0, n + 2));  // (B, 8, n, H, W)
    if (!x0.defined())
      x0 = at::empty({y.size(0), y.size(1), depth, y.size(3), y.size(4)}, y.options());
    x0.narrow(2, d0, n).copy_(y);
  }
  buffer = at::Tensor();  // not held through the decoder
  return Decode(std::move(x0), slab);
}

at::Tensor CostRegNetImpl::Decode(at::Tensor x0, int64_t slab) {
  CheckArg(x0.size(3) % 8 == 0 && x0.size(4) % 8 == 0,
           "CostRegNet: H/4 and W/4 must be multiples of 8");
  auto x2 = conv2(conv1(x0));
  auto x4 = conv4(conv3(x2));
  auto x = conv6(conv5(x4));
  // Skip connections. In inference each deconvolution adds into its skip tensor parity by
  // parity (no third full-size tensor); under autograd out of place.
  auto skip = [](DeconvBnReLU3d& up, const at::Tensor& in, at::Tensor& down) {
    at::Tensor sum;
    if (Inference(*up)) {
      up->ForwardAddInPlace(in, down);
      sum = down;
    } else {
      sum = down + up(in);
    }
    down = at::Tensor();
    return sum;
  };
  x = skip(conv7, x, x4);
  x = skip(conv9, x, x2);
  x = skip(conv11, x, x0);
  const int64_t depth = x.size(2);
  const bool slabs = slab > 0 && slab < depth && Inference(*this);
  const auto w = prob->weight.to(x.scalar_type()), b = prob->bias.to(x.scalar_type());
  if (!slabs) return Conv3d(x, w, b, /*stride=*/1, {1, 1, 1}).squeeze(1);
  auto out = at::empty({x.size(0), 1, depth, x.size(3), x.size(4)}, x.options());
  for (int64_t d0 = 0; d0 < depth; d0 += slab) {
    const int64_t n = std::min(slab, depth - d0);
    out.narrow(2, d0, n).copy_(Conv3dDepthSlab(HaloSlab(x, d0, n), w, b));
  }
  return out.squeeze(1);
}

at::Tensor SoftArgminDepth(const at::Tensor& prob, const at::Tensor& depth_values) {
  CheckShape(prob, {kAnyDim, kAnyDim, kAnyDim, kAnyDim}, "prob");
  CheckShape(depth_values, {prob.size(0), prob.size(1)}, "depth_values");
  return (prob * depth_values.to(prob.scalar_type()).unsqueeze(-1).unsqueeze(-1)).sum(1);
}

at::Tensor PhotometricConfidence(const at::Tensor& prob) {
  CheckShape(prob, {kAnyDim, kAnyDim, kAnyDim, kAnyDim}, "prob");
  torch::NoGradGuard no_grad;
  const int64_t d = prob.size(1);
  auto p = prob.detach();
  // sum4[i] = p[i-1] + p[i] + p[i+1] + p[i+2] (zero outside [0, D-1]).
  auto padded = at::constant_pad_nd(p, {0, 0, 0, 0, 1, 2});  // (B, D+3, H, W)
  auto sum4 = padded.narrow(1, 0, d) + padded.narrow(1, 1, d) + padded.narrow(1, 2, d) +
              padded.narrow(1, 3, d);
  auto index = at::arange(d, p.options()).view({1, d, 1, 1});
  auto expected = (p * index).sum(1, /*keepdim=*/true);
  auto idx = expected.to(at::kLong).clamp(0, d - 1);  // truncation, as the release's .long()
  return sum4.gather(1, idx).squeeze(1);
}

}  // namespace m3vs::model
