// The fused cost volume's entry points: input checks, geometry and the autograd function around
// the row kernels of fused_cost_volume_kernel.cc.
#include "m3vs/model/fused_cost_volume.h"

#include <ATen/ATen.h>
#include <c10/core/GradMode.h>
#include <torch/csrc/autograd/custom_function.h>

#include <cstdint>
#include <string>
#include <utility>

#include "m3vs/geometry/camera.h"
#include "m3vs/model/fused_cost_volume_kernel.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/tensor_checks.h"

namespace m3vs::model {
namespace {

using torch::autograd::AutogradContext;
using torch::autograd::variable_list;

// out: (B, C, D, h, w) in the features' dtype, rows contiguous (CheckOut).
void CheckOut(const at::Tensor& features,
              const at::Tensor& depth_values,
              const geometry::PixelWindow& win,
              const at::Tensor& out) {
  CheckShape(out,
             {features.size(0), features.size(2), depth_values.size(1), win.height, win.width},
             "out");
  CheckArg(out.device().is_cpu() && out.scalar_type() == features.scalar_type(),
           "FusedVarianceCostVolume: out must be a CPU tensor of the features' dtype");
  CheckArg(out.stride(4) == 1 && out.stride(3) == win.width,
           "FusedVarianceCostVolume: out's rows must be contiguous (strides 1 and w)");
}

class FusedCostVolumeFunction : public torch::autograd::Function<FusedCostVolumeFunction> {
 public:
  static at::Tensor forward(AutogradContext* ctx,
                            const at::Tensor& features,
                            const at::Tensor& hom,
                            const at::Tensor& depths,
                            int64_t x0,
                            int64_t y0,
                            int64_t width,
                            int64_t height) {
    ctx->save_for_backward({features, hom, depths});
    ctx->saved_data["x0"] = x0;
    ctx->saved_data["y0"] = y0;
    ctx->saved_data["width"] = width;
    ctx->saved_data["height"] = height;
    return fused_kernel::Forward(features, {}, hom, depths, {x0, y0, width, height});
  }

  static variable_list backward(AutogradContext* ctx, variable_list grad_outputs) {
    const auto saved = ctx->get_saved_variables();
    const geometry::PixelWindow win{ctx->saved_data["x0"].toInt(),
                                    ctx->saved_data["y0"].toInt(),
                                    ctx->saved_data["width"].toInt(),
                                    ctx->saved_data["height"].toInt()};
    at::Tensor grad;
    if (grad_outputs[0].defined()) {
      grad = fused_kernel::Backward(saved[0], saved[1], saved[2], win, grad_outputs[0]);
    }
    return {
        grad, at::Tensor(), at::Tensor(), at::Tensor(), at::Tensor(), at::Tensor(), at::Tensor()};
  }
};

// Per view [K_s R K_r^-1 | K_s t] (B, V, 12) in double, computed as in HomographyWarp.
at::Tensor PixelHomographies(const at::Tensor& intrinsics, const at::Tensor& extrinsics) {
  auto k = intrinsics.to(at::kDouble), e = extrinsics.to(at::kDouble);
  const int64_t b = k.size(0), v = k.size(1);
  auto src_from_ref = geometry::RelativeTransform(e, e.narrow(1, 0, 1).expand_as(e));
  auto ref_k_inv = geometry::Inverse3x3(k.select(1, 0)).unsqueeze(1);  // (B, 1, 3, 3)
  auto rot = at::matmul(k, at::matmul(src_from_ref.narrow(2, 0, 3).narrow(3, 0, 3), ref_k_inv));
  auto trans = at::matmul(k, src_from_ref.narrow(2, 0, 3).narrow(3, 3, 1));  // (B, V, 3, 1)
  return at::cat({rot.reshape({b, v, 9}), trans.reshape({b, v, 3})}, 2).contiguous();
}

}  // namespace

bool FusedCostVolumeSupports(const c10::Device& device, at::ScalarType dtype) {
  return device.is_cpu() && (dtype == at::kFloat || dtype == at::kDouble || dtype == at::kBFloat16);
}

bool FusedCostVolumeSupports(const at::Tensor& features) {
  return features.defined() && FusedCostVolumeSupports(features.device(), features.scalar_type());
}

namespace {

void CheckFeatures(const at::Tensor& features, const char* caller) {
  CheckShape(features, {kAnyDim, kAnyDim, kAnyDim, kAnyDim, kAnyDim}, "features");
  CheckArg(
      FusedCostVolumeSupports(features),
      std::string(caller) + ": features must be a CPU float32, float64 or bfloat16 tensor, got " +
          std::string(c10::toString(features.scalar_type())) + " on " + features.device().str());
}

void CheckInputs(const at::Tensor& features,
                 const at::Tensor& intrinsics,
                 const at::Tensor& extrinsics,
                 const at::Tensor& depth_values) {
  CheckFeatures(features, "FusedVarianceCostVolume");
  const int64_t b = features.size(0), v = features.size(1), c = features.size(2);
  CheckArg(v >= 2, "FusedVarianceCostVolume: need at least 2 views, got " + std::to_string(v));
  CheckArg(c >= 1, "FusedVarianceCostVolume: features need at least one channel");
  CheckShape(intrinsics, {b, v, 3, 3}, "intrinsics");
  CheckShape(extrinsics, {b, v, 4, 4}, "extrinsics");
  CheckShape(depth_values, {b, kAnyDim}, "depth_values");
  CheckSameDevice(features, intrinsics, "intrinsics");
  CheckSameDevice(features, extrinsics, "extrinsics");
  CheckSameDevice(features, depth_values, "depth_values");
  CheckArg(depth_values.size(1) >= 1, "FusedVarianceCostVolume: need at least one depth plane");
}

// Homographies and depths in double, without gradients (as HomographyWarp).
std::pair<at::Tensor, at::Tensor> Geometry(const at::Tensor& intrinsics,
                                           const at::Tensor& extrinsics,
                                           const at::Tensor& depth_values) {
  c10::NoGradGuard no_grad;
  return {PixelHomographies(intrinsics, extrinsics), depth_values.to(at::kDouble).contiguous()};
}

}  // namespace

at::Tensor FusedVarianceCostVolume(const at::Tensor& features,
                                   const at::Tensor& intrinsics,
                                   const at::Tensor& extrinsics,
                                   const at::Tensor& depth_values,
                                   const geometry::PixelWindow& window) {
  CheckInputs(features, intrinsics, extrinsics, depth_values);
  const auto win = window.Resolve(features.size(3), features.size(4));
  const auto [hom, depths] = Geometry(intrinsics, extrinsics, depth_values);
  auto feat = features.contiguous();
  if (c10::GradMode::is_enabled() && features.requires_grad()) {
    return FusedCostVolumeFunction::apply(feat, hom, depths, win.x0, win.y0, win.width, win.height);
  }
  return fused_kernel::Forward(feat, {}, hom, depths, win);
}

FusedFeatures PrepareFusedFeatures(const at::Tensor& features) {
  CheckFeatures(features, "PrepareFusedFeatures");
  c10::NoGradGuard no_grad;
  auto feat = features.contiguous();
  return {feat, fused_kernel::ChannelsLast(feat, feat.scalar_type())};
}

namespace {

// Both prepared entry points: allocates out when it is undefined, else checks and fills it.
at::Tensor RunPrepared(const FusedFeatures& prepared,
                       const at::Tensor& intrinsics,
                       const at::Tensor& extrinsics,
                       const at::Tensor& depth_values,
                       const geometry::PixelWindow& window,
                       const at::Tensor& out) {
  const at::Tensor& features = prepared.features;
  CheckInputs(features, intrinsics, extrinsics, depth_values);
  CheckArg(!c10::GradMode::is_enabled() ||
               (!features.requires_grad() && !(out.defined() && out.requires_grad())),
           "FusedVarianceCostVolume: prepared features are for inference (no autograd)");
  const auto win = window.Resolve(features.size(3), features.size(4));
  if (out.defined()) CheckOut(features, depth_values, win, out);
  const auto [hom, depths] = Geometry(intrinsics, extrinsics, depth_values);
  return fused_kernel::Forward(features, prepared.channels_last, hom, depths, win, out);
}

}  // namespace

at::Tensor FusedVarianceCostVolume(const FusedFeatures& prepared,
                                   const at::Tensor& intrinsics,
                                   const at::Tensor& extrinsics,
                                   const at::Tensor& depth_values,
                                   const geometry::PixelWindow& window) {
  return RunPrepared(prepared, intrinsics, extrinsics, depth_values, window, {});
}

void FusedVarianceCostVolumeInto(const FusedFeatures& prepared,
                                 const at::Tensor& intrinsics,
                                 const at::Tensor& extrinsics,
                                 const at::Tensor& depth_values,
                                 const geometry::PixelWindow& window,
                                 const at::Tensor& out) {
  CheckArg(out.defined(), "FusedVarianceCostVolumeInto: out is undefined");
  RunPrepared(prepared, intrinsics, extrinsics, depth_values, window, out);
}

}  // namespace m3vs::model
