// 2-D feature extraction at 1/4 resolution: M3VSNet's pyramid feature aggregation
// (released-code-notes §1) and MVSNet's plain 8-layer network (the "without pyramid" ablation).
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/modules/conv.h>
#include <torch/nn/pimpl.h>

#include <string>

#include "m3vs/model/layers.h"

namespace m3vs::model {

enum class FeatureNetKind {
  kPyramid,  // M3VSNet: conv0..conv14, output c5 + up(conv13(up(conv12(c11)) + c8)) +
             // down(conv14(c2))
  kPlain,    // MVSNet: conv0..conv6 + a final 3x3 conv "feature" (bias, no BN)
};
std::string ToString(FeatureNetKind kind);
// "pyramid" / "plain"; throws InvalidArgument otherwise.
FeatureNetKind ParseFeatureNetKind(const std::string& name);

// Number of output channels of both feature networks.
constexpr int64_t kFeatureChannels = 32;

// The M3VSNet pyramid feature aggregation. Parameter names are the release's (feature.convN...).
class PyramidFeatureNetImpl : public torch::nn::Module {
 public:
  PyramidFeatureNetImpl();
  // x (B, 3, H, W) float in [0, 1], H and W multiples of 16 -> (B, 32, H/4, W/4). The sum has no
  // activation after it, so features can be negative. `views`: x holds that many view groups
  // along B, batch-normalised per view (ConvBnReLU2d).
  at::Tensor forward(const at::Tensor& x, int64_t views = 1);

 private:
  ConvBnReLU2d conv0{nullptr}, conv1{nullptr}, conv2{nullptr}, conv3{nullptr}, conv4{nullptr},
      conv5{nullptr}, conv6{nullptr}, conv7{nullptr}, conv8{nullptr}, conv9{nullptr},
      conv10{nullptr}, conv11{nullptr};
  torch::nn::Conv2d conv12{nullptr}, conv13{nullptr}, conv14{nullptr};
};
TORCH_MODULE(PyramidFeatureNet);

// MVSNet_pytorch's FeatureNet (40,120 parameters).
class PlainFeatureNetImpl : public torch::nn::Module {
 public:
  PlainFeatureNetImpl();
  // x (B, 3, H, W) float in [0, 1], H and W multiples of 4 -> (B, 32, H/4, W/4); `views` as
  // PyramidFeatureNet.
  at::Tensor forward(const at::Tensor& x, int64_t views = 1);

 private:
  ConvBnReLU2d conv0{nullptr}, conv1{nullptr}, conv2{nullptr}, conv3{nullptr}, conv4{nullptr},
      conv5{nullptr}, conv6{nullptr};
  torch::nn::Conv2d feature{nullptr};
};
TORCH_MODULE(PlainFeatureNet);

}  // namespace m3vs::model
