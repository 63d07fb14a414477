#include "m3vs/model/direct_conv3d_grad.h"

#include <ATen/ATen.h>
#include <c10/core/GradMode.h>
#include <torch/csrc/autograd/custom_function.h>

#include <array>
#include <string>

#include "m3vs/util/errors.h"

namespace m3vs::model {
namespace {

using torch::autograd::AutogradContext;
using torch::autograd::variable_list;

// The input gradient's call: front padding k - 1 - p, output the size of x.
DirectConv3dOptions TransposedOptions(const at::Tensor& x,
                                      const at::Tensor& weight,
                                      const DirectConv3dOptions& o) {
  DirectConv3dOptions t;
  for (int axis = 0; axis < 3; ++axis) {
    t.padding[axis] = weight.size(2 + axis) - 1 - o.padding[axis];
    t.out_size[axis] = x.size(2 + axis);
  }
  t.max_out_channels = x.size(1);
  return t;
}

// (Cout, Cin, kD, kH, kW) -> (Cin, Cout, kD, kH, kW), flipped along D, H, W.
at::Tensor TransposedWeight(const at::Tensor& weight) {
  return weight.transpose(0, 1).flip({2, 3, 4}).contiguous();
}

class DirectConv3dFunction : public torch::autograd::Function<DirectConv3dFunction> {
 public:
  static at::Tensor forward(AutogradContext* ctx,
                            const at::Tensor& x,
                            const at::Tensor& weight,
                            const at::Tensor& bias,
                            std::array<int64_t, 6> padding_and_out) {
    DirectConv3dOptions o;
    for (int axis = 0; axis < 3; ++axis) {
      o.padding[axis] = padding_and_out[axis];
      o.out_size[axis] = padding_and_out[3 + axis];
    }
    o.max_out_channels = weight.size(0);
    ctx->save_for_backward({x, weight});
    ctx->saved_data["padding"] = std::vector<int64_t>(o.padding.begin(), o.padding.end());
    return DirectConv3d(x, weight, bias, o);
  }

  static variable_list backward(AutogradContext* ctx, variable_list grad_outputs) {
    const auto saved = ctx->get_saved_variables();
    const auto &x = saved[0], &weight = saved[1];
    const auto padding = ctx->saved_data["padding"].toIntVector();
    at::Tensor grad_x, grad_w, grad_b;
    const auto& g = grad_outputs[0];
    if (!g.defined()) return {grad_x, grad_w, grad_b, at::Tensor()};
    const auto gc = g.to(x.scalar_type()).contiguous();
    DirectConv3dOptions o;
    for (int axis = 0; axis < 3; ++axis) {
      o.padding[axis] = padding[axis];
      o.out_size[axis] = gc.size(2 + axis);
    }
    if (ctx->needs_input_grad(0)) grad_x = DirectConv3dInputGrad(gc, x, weight, o.padding);
    if (ctx->needs_input_grad(1)) {
      // float32 sums (double across tiles); bf16: exact products (vdpbf16ps), float32 sums.
      grad_w = DirectConv3dWeightGrad(x, gc, {weight.size(2), weight.size(3), weight.size(4)}, o)
                   .to(weight.scalar_type());
    }
    if (ctx->needs_input_grad(2)) grad_b = gc.sum({0, 2, 3, 4});
    return {grad_x, grad_w, grad_b, at::Tensor()};
  }
};

}  // namespace

bool DirectConv3dGradApplies(const at::Tensor& x,
                             const at::Tensor& weight,
                             const DirectConv3dOptions& options) {
  if (options.relu || x.dim() != 5 || weight.dim() != 5) return false;
  // bf16: where the direct kernel has a bf16 weight gradient (kW = 3, W padding 1) and the input
  // gradient's bf16 call its even channel count.
  const bool bf16 = x.scalar_type() == at::kBFloat16 && DirectConv3dTakesBf16() &&
                    weight.size(4) == 3 && options.padding[2] == 1 && weight.size(0) % 2 == 0;
  if (x.scalar_type() != at::kFloat && !bf16) return false;
  {
    c10::AutoGradMode no_grad(false);  // the check below, as if outside autograd
    if (!DirectConv3dApplies(x, weight, options)) return false;
  }
  // The input gradient's channels: up to 4 blocks of 8. conv0 (32 -> 8) at 640x512, D = 192,
  // forward + backward: 584 ms through oneDNN's depth pairs, 495 ms here (BENCHMARKS.md).
  if (x.size(1) > 32) return false;
  DirectConv3dOptions natural = options;
  natural.out_size = {-1, -1, -1};
  for (int axis = 0; axis < 3; ++axis) {
    const int64_t front = weight.size(2 + axis) - 1 - options.padding[axis];
    if (front < 0 || front > 2) return false;
    if (DirectConv3dOutSize(x, weight, options, axis) <
        DirectConv3dOutSize(x, weight, natural, axis)) {
      return false;
    }
  }
  return true;
}

at::Tensor DirectConv3dInputGrad(const at::Tensor& g,
                                 const at::Tensor& x,
                                 const at::Tensor& weight,
                                 std::array<int64_t, 3> padding) {
  c10::AutoGradMode no_grad(false);  // a gradient, not itself differentiated
  DirectConv3dOptions o;
  o.padding = padding;
  return DirectConv3d(
      g.contiguous(), TransposedWeight(weight), {}, TransposedOptions(x, weight, o));
}

at::Tensor DirectConv3dWithGrad(const at::Tensor& x,
                                const at::Tensor& weight,
                                const at::Tensor& bias,
                                const DirectConv3dOptions& options) {
  options.Check();
  CheckArg(DirectConv3dGradApplies(x, weight, options),
           "DirectConv3dWithGrad: not applicable (" + options.ToString() +
               "; see DirectConv3dGradApplies)");
  std::array<int64_t, 6> padding_and_out{};
  for (int axis = 0; axis < 3; ++axis) {
    padding_and_out[axis] = options.padding[axis];
    padding_and_out[3 + axis] = DirectConv3dOutSize(x, weight, options, axis);
  }
  // LibTorch 1.13's Function::apply records every tensor argument: no undefined ones.
  const auto b = bias.defined() ? bias : at::zeros({weight.size(0)}, weight.options());
  return DirectConv3dFunction::apply(x, weight, b, padding_and_out);
}

}  // namespace m3vs::model
