// DirectConv3d under autograd, for training: the values, the input gradient and the weight
// gradient come from the direct kernel (DirectConv3d, DirectConv3dWeightGrad), the bias gradient
// from a sum; float32, or bf16 where the CPU has AVX512-BF16 (conv0 in bf16 training). oneDNN's
// backward for so few channels runs a reference weight gradient (prob's 8 -> 1: 7 GFLOP/s);
// prob's backward goes 466 -> 65 ms at 640x512 (BENCHMARKS.md "The U-Net in training, and conv0
// in depth pairs"), conv0's bf16 one 697 -> 486 ms ("Fused feature term ...").
#pragma once

#include <ATen/core/Tensor.h>

#include <array>

#include "m3vs/model/direct_conv3d.h"

namespace m3vs::model {

// Whether DirectConv3dWithGrad computes this call: DirectConv3dApplies ignoring autograd, no
// fused ReLU, and a transposed call the direct kernel computes too (front padding k - 1 - p in
// [0, 2], at most 32 input channels, out_size at least the natural size). A bf16 x also needs
// DirectConv3dTakesBf16, kW = 3 with W padding 1 (the bf16 weight gradient's rows) and an even
// Cout (the input gradient's bf16 call pairs its channels).
bool DirectConv3dGradApplies(const at::Tensor& x,
                             const at::Tensor& weight,
                             const DirectConv3dOptions& options);

// DirectConv3d's y, differentiable in x, weight and bias (shapes as DirectConv3d). The input
// gradient is the stride-1 correlation of the upstream gradient with the weight flipped along
// D, H, W and its channel axes swapped, front padding k - 1 - p, x's size: a DirectConv3d.
// Throws InvalidArgument where DirectConv3dGradApplies is false.
at::Tensor DirectConv3dWithGrad(const at::Tensor& x,
                                const at::Tensor& weight,
                                const at::Tensor& bias,
                                const DirectConv3dOptions& options);

// DirectConv3d's input gradient for an upstream gradient g (B, Cout, D', H', W') of a call with
// this padding: the stride-1 correlation of g with the weight flipped along D, H, W and its
// channel axes swapped, front padding k - 1 - p, x's size (B, Cin, D, H, W). In x's dtype
// (float32, or bf16 where DirectConv3dTakesBf16); no autograd recording.
at::Tensor DirectConv3dInputGrad(const at::Tensor& g,
                                 const at::Tensor& x,
                                 const at::Tensor& weight,
                                 std::array<int64_t, 3> padding);

}  // namespace m3vs::model
