// Training BatchNorm and the ReLU after it as one autograd node (docs/model.md, "BatchNorm and
// ReLU in training").
#pragma once

#include <ATen/core/Tensor.h>

namespace m3vs::model {

// Where BatchNormReluTraining runs: x (B, C, *) on the CPU, float32 or bfloat16, with more than
// one value per channel; weight, bias, running_mean and running_var (C) float32 on the CPU.
bool BatchNormReluApplies(const at::Tensor& x,
                          const at::Tensor& weight,
                          const at::Tensor& bias,
                          const at::Tensor& running_mean,
                          const at::Tensor& running_var);

// at::batch_norm(x, weight, bias, running_mean, running_var, training = true, momentum, eps),
// then max(0, .) where `relu`, differentiable in x, weight and bias.
// - x (B, C, *) float32 or bfloat16; the result has x's shape and dtype.
// - The statistics are float32 sums of blocks, combined in double; the variance is biased in the
//   normalisation, unbiased in running_var. running_mean and running_var (C) are updated in place:
//   r = float(double(r) (1 - momentum) + double(s) momentum), s the statistic in float32 (so
//   momentum 1 returns s).
// - Two passes over x forward (statistics; normalise with the ReLU) and two over x and the
//   upstream gradient backward, where ATen's batch norm and ReLU take five and eight. The ReLU's
//   mask is recomputed from x, so nothing beyond x and four (C) vectors is saved.
// Throws InvalidArgument where !BatchNormReluApplies.
at::Tensor BatchNormReluTraining(const at::Tensor& x,
                                 const at::Tensor& weight,
                                 const at::Tensor& bias,
                                 const at::Tensor& running_mean,
                                 const at::Tensor& running_var,
                                 double momentum,
                                 double eps,
                                 bool relu);

}  // namespace m3vs::model
