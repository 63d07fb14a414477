// VGG16's frozen forward (the feature loss's network) on oneDNN directly: the 3x3 convolutions as
// oneDNN's Winograd F(4x4, 3x3) with the ReLU fused, the 2x2 max pools, and oneDNN's blocked
// layout kept between layers; only the taps come back as ATen tensors. ATen's oneDNN call cannot
// ask for Winograd (it asks for the direct algorithm) and converts the layout at every layer. At
// 640x512 on AVX-512 each conv runs 2.2-2.9x faster than the direct one (BENCHMARKS.md
// "Winograd VGG16"). Built where LibTorch links the same shared oneDNN (Debian's libdnnl), so
// one oneDNN runs in the process; elsewhere Run returns nothing and VGG16 runs through ATen.
//
// Winograd's transforms round differently from a direct sum: a tap differs from ATen's float32
// by about 1e-5 of its largest value (vgg16_test.cc), far below what the feature loss resolves.
#pragma once

#include <ATen/core/Tensor.h>

#include <memory>
#include <mutex>
#include <optional>
#include <vector>

namespace m3vs::loss {

// One step of a VGG-style stack: a 3x3 convolution (padding 1, stride 1) followed by its ReLU, or
// a 2x2 max pool (stride 2, floor).
struct VggStep {
  at::Tensor weight;  // (Cout, Cin, 3, 3) float32; undefined: the max pool
  at::Tensor bias;    // (Cout) float32 (conv only)
  bool tap = false;   // Run returns this step's output
};

// Whether this build has the oneDNN path and M3VS_VGG_WINOGRAD is not "0" (read on every call, so
// tests and benchmarks compare both paths in one process).
bool VggWinogradEnabled();

class VggWinograd {
 public:
  VggWinograd();
  ~VggWinograd();
  VggWinograd(const VggWinograd&) = delete;
  VggWinograd& operator=(const VggWinograd&) = delete;

  // x (N, Cin, H, W) float32 CPU -> the tapped steps' outputs, in step order, each (N, C, h, w)
  // float32 in channels-last layout. Primitives and reordered weights are kept for the next
  // call with the same sizes and the same weights (data and version). std::nullopt, with one
  // warning per process, where it cannot run: not enabled, or oneDNN has no kernel here.
  std::optional<std::vector<at::Tensor>> Run(const at::Tensor& x,
                                             const std::vector<VggStep>& steps);

  // How many convolutions of the last call ran Winograd (the others oneDNN's direct kernel,
  // where it has no Winograd, as on CPUs without AVX-512); 0 before one.
  int winograd_convolutions();

 private:
  struct Plan;
  std::mutex mutex_;
  std::unique_ptr<Plan> plan_;
};

}  // namespace m3vs::loss
