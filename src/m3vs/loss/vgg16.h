// VGG16 feature extractor for the feature-wise loss: torchvision's `vgg16().features` with the same
// layout and parameter names (features.0.weight, features.0.bias, ..., features.28.bias), returning
// the post-ReLU outputs after features[8] (relu2_2, 1/2 size), [15] (relu3_3, 1/4), [22] (relu4_3,
// 1/8) and [29] (relu5_3, 1/16). ImageNet normalisation happens inside forward.
//
// Weights: a local file written by tools/export_vgg16.py, i.e.
//   torch.save(dict(torchvision.models.vgg16(weights=...).state_dict()), path)
// (zip-format pickle of a plain dict; keys with or without "features.", classifier keys ignored).
// Without a file the network is a seeded random VGG16 (loudly warned about; see source()).
#pragma once

#include <ATen/core/Tensor.h>
#include <torch/nn/module.h>
#include <torch/nn/modules/container/sequential.h>
#include <torch/nn/modules/conv.h>
#include <torch/nn/pimpl.h>

#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "m3vs/loss/vgg16_winograd.h"

namespace m3vs::loss {

// Output stride of a tap layer relative to the input image: 8 -> 2, 15 -> 4, 22 -> 8, 29 -> 16.
// Throws InvalidArgument for other indices.
int VggLayerStride(int layer_index);

// max_pool2d(x, 2, 2) (floor mode) as the maximum of the 4 strided corner views: the same values,
// 3-6x faster than ATen's CPU max_pool2d, which also computes the indices (without autograd;
// with it, ATen's max_pool2d and its gradient). x (..., H, W) -> (..., H/2, W/2).
at::Tensor MaxPool2x2(const at::Tensor& x);

class Vgg16Impl : public torch::nn::Module {
 public:
  // A VGG16 with random weights drawn from a generator seeded with `seed` (torchvision's init:
  // Kaiming-normal fan_out conv weights, zero biases). Does not warn; see MakeVgg16.
  explicit Vgg16Impl(uint64_t seed = 0);

  // Loads torchvision weights from `path` (see the file comment). Throws IoError if the file
  // cannot be read and CheckpointError if it is not a dict of tensors, a key is missing, or a
  // shape differs. The parameters keep their device and dtype.
  void LoadWeights(const std::filesystem::path& path);

  // images (N, 3, H, W) float in [0, 1] (H, W multiples of the largest stride requested) ->
  // one tensor per entry of `layers` (any of 8, 15, 22, 29, any order):
  // (N, C, H / stride, W / stride) with C = 128, 256, 512, 512. Runs only up to the deepest one.
  std::vector<at::Tensor> forward(const at::Tensor& images, const std::vector<int>& layers);

  // "torchvision:<path>" or "random(seed=<n>)".
  const std::string& source() const { return source_; }
  bool is_random() const { return is_random_; }
  // The frozen float32 CPU forward's oneDNN path (vgg16_winograd.h).
  VggWinograd& winograd() { return *winograd_; }

 private:
  torch::nn::Sequential features_;
  std::vector<int> conv_indices_;         // indices of the 13 convolutions in features_
  std::vector<torch::nn::Conv2d> convs_;  // the same modules, typed
  std::string source_;
  bool is_random_ = true;
  std::shared_ptr<VggWinograd> winograd_ = std::make_shared<VggWinograd>();  // frozen CPU forward
};
TORCH_MODULE(Vgg16);

// VGG16 from `weights` if given (throws as LoadWeights), else a random one with a loud warning
// (the feature loss then measures random features, not the paper's). Frozen: requires_grad off,
// eval mode.
Vgg16 MakeVgg16(const std::optional<std::filesystem::path>& weights, uint64_t seed = 0);

// Freezes `vgg` (requires_grad off, eval mode) and moves it to `device` and `dtype`: the loss
// network in training. A bf16 copy (dtype kBFloat16, when the U-Net trains in bf16) is frozen, so
// it needs no float32 master weights, and its convolutions run at bf16 speed. On the CPU a bf16
// request stays float32 where the CPU has no native bf16 (HostHasNativeBf16 false), and where
// the float32 one runs oneDNN's Winograd convolutions (vgg16_winograd.h) and the CPU has no AMX:
// with AVX512-BF16 alone the Winograd VGG16 is 6-10 % faster than oneDNN's bf16 direct
// convolutions, and its taps are float32 (BENCHMARKS.md "Winograd VGG16").
void FreezeVgg16(Vgg16& vgg, const c10::Device& device, at::ScalarType dtype);

// Features of every view, computed once per batch without gradients.
struct VggFeatures {
  std::vector<int> layers;       // VGG layer indices, ascending
  std::vector<at::Tensor> maps;  // maps[i]: (B, V, C_i, H / stride_i, W / stride_i) float32
  // The map of `layer` (throws InvalidArgument if absent).
  const at::Tensor& Get(int layer) const;
};

// images (B, V, 3, H, W) float in [0, 1] -> VggFeatures for `layers` (deduplicated, sorted).
// Views are processed in chunks of `views_per_chunk` images to bound memory.
VggFeatures ComputeVggFeatures(Vgg16& vgg,
                               const at::Tensor& images,
                               std::vector<int> layers,
                               int64_t views_per_chunk = 4);

}  // namespace m3vs::loss
