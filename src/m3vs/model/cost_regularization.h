// 3-D U-Net cost regularisation (MVSNet's CostRegNet, docs/model.md) and the depth
// regression that follows it.
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/modules/conv.h>
#include <torch/nn/pimpl.h>

#include <functional>

#include "m3vs/model/layers.h"

namespace m3vs::model {

// Parameter names are the release's (cost_regularization.conv0.conv.weight, conv7.0.weight...).
class CostRegNetImpl : public torch::nn::Module {
 public:
  CostRegNetImpl();
  // volume (B, 32, D, H, W), D, H, W multiples of 8 -> logits (B, D, H, W) (probability =
  // softmax over D of +logits). The output has the input's dtype. Taken by value: a caller that
  // moves its volume in lets it be freed after conv0 (the largest tensor of the forward).
  at::Tensor forward(at::Tensor volume);

  // Inference (eval mode, no autograd) without ever holding the whole volume: conv0 (the only
  // layer that reads the volume) runs on slabs of `slab` planes with one halo plane on each
  // side, and `planes(d0, out)` writes the volume's planes [d0, d0 + n) into out
  // (B, 32, n, H, W), a view of the slab buffer whose rows are contiguous. Every plane is built
  // once: a slab's two halo planes at its start are the previous slab's last two, moved. `sizes`
  // is the whole volume's (B, 32, D, H, W) and `options` its dtype and device. Equal to
  // forward() of the whole volume; the volume's peak memory drops from D planes to slab + 2.
  // The prob layer runs in slabs too: oneDNN pads its 8 input channels to 16 and would
  // otherwise hold twice conv0's output at once.
  using VolumePlanes = std::function<void(int64_t d0, const at::Tensor& out)>;
  at::Tensor ForwardInSlabs(const VolumePlanes& planes,
                            at::IntArrayRef sizes,
                            const at::TensorOptions& options,
                            int64_t slab);

  // Half-width, in voxels, of the U-Net's receptive field: an output voxel depends only on the
  // input voxels within this distance along each axis. In level-0 voxels: conv0 1, conv1 +1,
  // conv2 +2, conv3 +2, conv4 +4, conv5 +4, conv6 +8, then the transposed convs (each output
  // reads inputs within half a coarse voxel) conv7 +4, conv9 +2, conv11 +1, and prob +1 = 30.
  static constexpr int64_t kReceptiveRadius = 30;

 private:
  // conv1 ... prob on conv0's output; prob in depth slabs of `slab` planes when slab > 0.
  at::Tensor Decode(at::Tensor x0, int64_t slab);

  ConvBnReLU3d conv0{nullptr}, conv1{nullptr}, conv2{nullptr}, conv3{nullptr}, conv4{nullptr},
      conv5{nullptr}, conv6{nullptr};
  DeconvBnReLU3d conv7{nullptr}, conv9{nullptr}, conv11{nullptr};
  torch::nn::Conv3d prob{nullptr};
};
TORCH_MODULE(CostRegNet);

// Soft-argmin depth: sum_d softmax_prob[b, d] * depth_values[b, d].
//   prob (B, D, H, W), depth_values (B, D) -> (B, H, W).
at::Tensor SoftArgminDepth(const at::Tensor& prob, const at::Tensor& depth_values);

// Photometric confidence (MVSNet): the probability mass in the 4 depth bins [i-1, i+2] around
// i = trunc(expected index), clamped to [0, D-1]. Computed without gradient.
//   prob (B, D, H, W) -> (B, H, W) in [0, 1].
at::Tensor PhotometricConfidence(const at::Tensor& prob);

}  // namespace m3vs::model
