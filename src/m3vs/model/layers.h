// Conv + BatchNorm (+ ReLU) blocks with the parameter names of the release's models/module.py
// (submodules "conv" and "bn"), 2-D and 3-D.
//
// forward() accepts inputs of a different floating dtype than the parameters (bf16 inference with
// float32 weights): the parameters are then cast to the input's dtype for the call. In inference
// (eval mode, no autograd) the BatchNorm is folded into the convolution's weight and bias, which
// saves a pass over every activation.
#pragma once

#include <ATen/core/Tensor.h>
#include <torch/nn/module.h>
#include <torch/nn/modules/batchnorm.h>
#include <torch/nn/modules/conv.h>
#include <torch/nn/pimpl.h>

namespace m3vs::model {

// Inference: eval mode and no autograd recording (NoGrad or InferenceMode). Only then are
// BatchNorm folded, depth slabs, tiles and depth chunks used.
bool Inference(const torch::nn::Module& module);

// conv_transpose3d(x, weight, bias, stride 2, padding 1, output_padding 1) computed as 8 ordinary
// stride-1 convolutions, one per output parity: along each axis even outputs take tap 1 of x[m],
// odd outputs taps 2 and 0 of x[m] and x[m + 1]. ATen's CPU transposed conv3d runs at a few
// GFLOP/s and rejects bf16; ordinary conv3d goes through oneDNN (AMX/AVX-512 in bf16). Exact:
// the same 27 taps, no zero-insertion. Differentiable. On CUDA it calls conv_transpose3d.
//   x (B, Cin, D, H, W), weight (Cin, Cout, 3, 3, 3), bias (Cout) or undefined
//   -> (B, Cout, 2D, 2H, 2W) in x's dtype (weight and bias are cast to it).
at::Tensor ConvTranspose3dStride2(const at::Tensor& x,
                                  const at::Tensor& weight,
                                  const at::Tensor& bias = {});
// sum += relu(ConvTranspose3dStride2(x, weight, bias)), one parity at a time, so the full
// transposed-convolution output is never held. Inference only (no autograd).
//   sum (B, Cout, 2D, 2H, 2W), contiguous, in x's dtype
void ConvTranspose3dStride2ReluAdd(const at::Tensor& x,
                                   const at::Tensor& weight,
                                   const at::Tensor& bias,
                                   at::Tensor& sum);

// at::conv3d(x, weight, bias, stride, padding) that keeps CPU work in oneDNN. ATen (1.13 and 2.x)
// sends a 5-D fp32 CPU convolution to oneDNN only when B > 1 or B * Cin * D * H > 20480;
// otherwise it runs its reference slow_conv3d, forward and backward, 3-7x slower here (the
// U-Net's small levels and prob in training, thin depth slabs in inference). Without autograd
// this calls oneDNN directly. Under autograd such a convolution runs as two input-channel groups
// whose outputs are summed, which ATen always sends to oneDNN: the same products, summed in
// another order. Other devices and dtypes call at::conv3d. On the CPU, with the m3vs kernels
// selected: few output channels go to the direct kernel (with its own gradients under
// autograd), 8 output channels from 16 or more in depth pairs (Conv3dUsesDepthPairs), and a
// stride-2 convolution of at most 8 input channels under autograd gets direct gradients
// (docs/model.md, "The U-Net under autograd").
//   x (B, Cin, D, H, W), weight (Cout, Cin, kD, kH, kW), bias (Cout) or undefined, padding 3
//   values -> (B, Cout, D', H', W')
at::Tensor Conv3d(const at::Tensor& x,
                  const at::Tensor& weight,
                  const at::Tensor& bias,
                  int64_t stride,
                  at::IntArrayRef padding);

// Whether Conv3d computes this call in depth pairs (layers.cc): a CPU float32 or bf16
// convolution with 8 output channels, at least 16 input channels, stride 1, 3 taps and padding
// 0 or 1 along D, an even output depth, and the m3vs kernels selected (not M3VS_CONV3D=aten).
bool Conv3dUsesDepthPairs(const at::Tensor& x,
                          const at::Tensor& weight,
                          int64_t stride,
                          at::IntArrayRef padding);

// A k3 stride-1 convolution of a depth slab that carries its own halo planes: no padding along D,
// 1 along H and W. x (B, Cin, n + 2, H, W), weight (Cout, Cin, 3, 3, 3) -> (B, Cout, n, H, W).
// A thin slab of few channels misses ATen's oneDNN rule although the whole tensor meets it (6x
// slower for prob's 8 -> 1 channels at 640x512): this is Conv3d with padding (0, 1, 1).
at::Tensor Conv3dDepthSlab(const at::Tensor& x, const at::Tensor& weight, const at::Tensor& bias);

// at::conv2d(x, weight, {}, stride, padding), differentiable: the training path of ConvBnReLU2d
// (no bias: a BatchNorm follows). Under autograd a 3x3 stride-1 CPU float32 convolution with
// padding 1, at most 32 input and 16 output channels runs in DirectConv3dWithGrad on one-plane
// views (the release net's conv1, 8 -> 8 at 640x512: forward + backward 40.5 -> 9.7 ms; its
// 32 -> 32 layers were faster on oneDNN).
at::Tensor Conv2dTraining(const at::Tensor& x,
                          const at::Tensor& weight,
                          int64_t stride,
                          int64_t padding);

// at::conv2d(x, weight, bias, stride, padding), then ReLU if asked, without autograd. A 3x3
// stride-1 CPU convolution with padding 1 and at most 32 input and 32 output channels runs in
// the direct kernel on (B, C, 1, H, W) views: the feature nets' full-resolution layers, where
// oneDNN runs 3 -> 8 at 60 GFLOP/s and the direct kernel at 280-340 (BENCHMARKS.md, "Feature
// net in the direct kernel").
//   x (B, Cin, H, W), weight (Cout, Cin, kH, kW), bias (Cout) or undefined -> (B, Cout, H', W')
at::Tensor Conv2dInference(const at::Tensor& x,
                           const at::Tensor& weight,
                           const at::Tensor& bias,
                           int64_t stride,
                           int64_t padding,
                           bool relu);

// Conv2d(bias=false) -> BatchNorm2d -> ReLU (or no ReLU when relu = false).
class ConvBnReLU2dImpl : public torch::nn::Module {
 public:
  ConvBnReLU2dImpl(int64_t in_channels,
                   int64_t out_channels,
                   int64_t kernel,
                   int64_t stride,
                   int64_t padding,
                   bool relu = true);
  // x (B, Cin, H, W) -> (B, Cout, H', W'). With views > 1, x holds `views` equal groups of images
  // along B (view-major) that are convolved together but batch-normalised group by group in
  // training: the release's per-view BatchNorm statistics, one running-statistics update per
  // view in view order.
  at::Tensor forward(const at::Tensor& x, int64_t views = 1);

  torch::nn::Conv2d conv{nullptr};
  torch::nn::BatchNorm2d bn{nullptr};

 private:
  int64_t stride_, padding_;
  bool relu_;
};
TORCH_MODULE(ConvBnReLU2d);

// Conv3d(k3, bias=false) -> BatchNorm3d -> ReLU.
class ConvBnReLU3dImpl : public torch::nn::Module {
 public:
  ConvBnReLU3dImpl(int64_t in_channels, int64_t out_channels, int64_t stride);
  // x (B, Cin, D, H, W) -> (B, Cout, D', H', W')
  at::Tensor forward(const at::Tensor& x);
  // Inference on a depth slab that carries its own halo planes (no zero padding along D):
  // x (B, Cin, n + 2, H, W) -> (B, Cout, n, H', W'); stride 1 only.
  at::Tensor ForwardDepthSlab(const at::Tensor& x);

  torch::nn::Conv3d conv{nullptr};
  torch::nn::BatchNorm3d bn{nullptr};

 private:
  int64_t stride_;
};
TORCH_MODULE(ConvBnReLU3d);

// ConvTranspose3d(k3, s2, p1, output_padding 1, bias=false) -> BatchNorm3d -> ReLU, registered as
// "0" and "1" (the release's nn.Sequential) so the keys are conv7.0.weight, conv7.1.bias...
class DeconvBnReLU3dImpl : public torch::nn::Module {
 public:
  DeconvBnReLU3dImpl(int64_t in_channels, int64_t out_channels);
  // x (B, Cin, D, H, W) -> (B, Cout, 2D, 2H, 2W)
  at::Tensor forward(const at::Tensor& x);
  // Inference: skip += forward(x) without holding forward(x) whole (the U-Net's skip sums).
  //   skip (B, Cout, 2D, 2H, 2W)
  void ForwardAddInPlace(const at::Tensor& x, at::Tensor& skip);

  torch::nn::ConvTranspose3d deconv{nullptr};
  torch::nn::BatchNorm3d bn{nullptr};
};
TORCH_MODULE(DeconvBnReLU3d);

}  // namespace m3vs::model
