#include "m3vs/model/layers.h"

#include <ATen/ATen.h>
#include <c10/core/GradMode.h>
#include <torch/csrc/autograd/custom_function.h>
#include <torch/nn/functional/activation.h>

#include <array>
#include <optional>
#include <tuple>
#include <utility>
#include <vector>

#include "m3vs/model/batch_norm_relu.h"
#include "m3vs/model/direct_conv3d.h"
#include "m3vs/model/direct_conv3d_grad.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/tensor_checks.h"

namespace m3vs::model {
namespace {

namespace nn = torch::nn;
using torch::autograd::AutogradContext;
using torch::autograd::variable_list;

constexpr std::array<int64_t, 3> kNoPadding{0, 0, 0}, kPadOne{1, 1, 1};
// A depth slab carries its own halo planes: no padding along D, 1 along H and W.
constexpr std::array<int64_t, 3> kDepthSlabPadding{0, 1, 1};

at::Tensor Cast(const at::Tensor& t, const at::Tensor& like) {
  return t.defined() ? t.to(like.scalar_type()) : t;
}

// BatchNorm of a bf16 x with float32 parameters (mixed precision). In training the module runs
// on x as is (ATen's batch norm takes a bf16 input with float32 weights and statistics), so the
// float32 running statistics are updated; in eval the parameters are cast to x's dtype.
template <typename BatchNorm>
at::Tensor BatchNormCast(const at::Tensor& x, BatchNorm& bn) {
  if (bn->is_training()) return bn(x);
  const auto& o = bn->options;
  return at::batch_norm(x,
                        Cast(bn->weight, x),
                        Cast(bn->bias, x),
                        Cast(bn->running_mean, x),
                        Cast(bn->running_var, x),
                        bn->is_training(),
                        o.momentum().value_or(0.1),
                        o.eps(),
                        /*cudnn_enabled=*/true);
}

// A BatchNorm with gamma and beta whose running statistics follow a fixed momentum: what
// BatchNormReluTrain and BatchNormPerView reproduce of the module's own training forward.
template <typename BatchNorm>
bool HasAffineMomentumStats(const BatchNorm& bn) {
  const auto& o = bn->options;
  return o.affine() && o.track_running_stats() && o.momentum().has_value();
}

// Training BatchNorm, then ReLU where `relu`: one BatchNormReluTraining node where it applies,
// with the module's running statistics and num_batches_tracked updated as its forward updates
// them; otherwise the module, then relu_.
template <typename BatchNorm>
at::Tensor BatchNormReluTrain(const at::Tensor& y, BatchNorm& bn, bool relu = true) {
  const auto& o = bn->options;
  if (bn->is_training() && HasAffineMomentumStats(bn) &&
      BatchNormReluApplies(y, bn->weight, bn->bias, bn->running_mean, bn->running_var)) {
    {
      torch::NoGradGuard no_grad;
      bn->num_batches_tracked.add_(1);
    }
    return BatchNormReluTraining(
        y, bn->weight, bn->bias, bn->running_mean, bn->running_var, *o.momentum(), o.eps(), relu);
  }
  auto out = BatchNormCast(y, bn);
  return relu ? out.relu_() : out;
}

// Inference with the BatchNorm folded in: (weight * s, beta - mean * s), s = gamma / sqrt(var +
// eps), computed in float32 and cast to `like`'s dtype. `out_axis` is the weight's output-channel
// axis (0 for conv, 1 for transposed conv).
template <typename BatchNorm>
std::pair<at::Tensor, at::Tensor> FoldBatchNorm(const at::Tensor& weight,
                                                BatchNorm& bn,
                                                int64_t out_axis,
                                                const at::Tensor& like) {
  auto scale =
      bn->weight.to(at::kFloat) * at::rsqrt(bn->running_var.to(at::kFloat) + bn->options.eps());
  auto bias = bn->bias.to(at::kFloat) - bn->running_mean.to(at::kFloat) * scale;
  std::vector<int64_t> shape(weight.dim(), 1);
  shape[out_axis] = scale.numel();
  auto folded = weight.to(at::kFloat) * scale.view(shape);
  return {folded.to(like.scalar_type()), bias.to(like.scalar_type())};
}

// The direct kernel's options for a stride-1 Conv3d call in inference, and whether it is the
// faster choice there: at most 8 output and at most 32 input channels (conv0, prob, conv11's
// parities). On 2 threads it runs conv0 at 410-450 GFLOP/s in float32 against oneDNN's 145-175,
// and at 720-780 in bf16 (AVX512-BF16) against oneDNN's 450-460 in depth pairs (under autograd:
// UseDirectWithGrad, bf16 for conv0 only); oneDNN is faster on every wider or strided layer
// (BENCHMARKS.md "Direct 3-D convolution", "OpenMP" and "bf16 direct kernel").
DirectConv3dOptions DirectOptions(at::IntArrayRef padding, bool relu) {
  DirectConv3dOptions o;
  o.padding = {padding[0], padding[1], padding[2]};
  o.relu = relu;
  o.max_out_channels = 8;
  return o;
}
bool UseDirect(int64_t stride,
               const at::Tensor& x,
               const at::Tensor& weight,
               const DirectConv3dOptions& o) {
  return stride == 1 && x.dim() == 5 && x.size(1) <= 32 && DirectConv3dApplies(x, weight, o);
}
// The same layers under autograd (training): oneDNN's backward there runs at 7-33 GFLOP/s.
bool UseDirectWithGrad(int64_t stride,
                       const at::Tensor& x,
                       const at::Tensor& weight,
                       const DirectConv3dOptions& o) {
  return stride == 1 && c10::GradMode::is_enabled() && DirectConv3dGradApplies(x, weight, o);
}

// bf16 under autograd with few channels where the direct kernel has no bf16 route (prob's
// 8 -> 1 without AVX512-BF16's direct kernel, conv11 where Stride2DeconvFunction does not run):
// oneDNN's bf16 backward there is a reference loop (prob at 640x512, D = 192: 294 ms,
// 12 GFLOP/s), so such a layer runs in float32 between two casts, through the direct kernel and
// its gradients (42 ms in all; BENCHMARKS.md "bf16 direct kernel").
bool Float32InTraining(const at::Tensor& x, int64_t in_channels, int64_t out_channels) {
  return c10::GradMode::is_enabled() && x.device().is_cpu() && x.scalar_type() == at::kBFloat16 &&
         in_channels <= 16 && out_channels <= 8 && SelectedConv3dKernel() != Conv3dKernel::kAten;
}

}  // namespace

bool Inference(const torch::nn::Module& module) {
  return !module.is_training() && !c10::GradMode::is_enabled();
}

namespace {

// Taps of the (Cout, Cin, 3, 3, 3) correlation kernel read by parity 0 ({1}) and parity 1
// ({2, 0}) along each axis.
const std::vector<int64_t> kAxisTaps[2] = {{1}, {2, 0}};

// Parity (a, p, q)'s correlation kernel (Cout, Cin, ka, kp, kq) from the transposed weight's
// taps, kernel (Cout, Cin, 27): one gather per parity (and one backward node under autograd)
// instead of one per axis.
at::Tensor ParityKernel(const at::Tensor& kernel, int64_t a, int64_t p, int64_t q) {
  std::vector<int64_t> index;
  for (int64_t ka : kAxisTaps[a]) {
    for (int64_t kp : kAxisTaps[p]) {
      for (int64_t kq : kAxisTaps[q]) index.push_back(ka * 9 + kp * 3 + kq);
    }
  }
  const auto opts = at::TensorOptions().dtype(at::kLong).device(kernel.device());
  return kernel.index_select(2, at::tensor(index, opts))
      .view({kernel.size(0),
             kernel.size(1),
             static_cast<int64_t>(kAxisTaps[a].size()),
             static_cast<int64_t>(kAxisTaps[p].size()),
             static_cast<int64_t>(kAxisTaps[q].size())});
}

// (Cout, Cin, 27) taps of the transposed weight w (Cin, Cout, 3, 3, 3) as a correlation kernel.
at::Tensor CorrelationTaps(const at::Tensor& w) {
  return w.transpose(0, 1).reshape({w.size(1), w.size(0), 27});
}

// Inference: the 8 parities as 4 W-parity pairs, each computed in one pass of the direct kernel
// straight into dst (B, Cout, 2D, 2H, 2W) (or added to it, after ReLU when `relu`), with no
// parity tensors in between: conv11 at 640x512 27 -> 18 ms (fp32), 19 -> 11 ms (bf16), and
// conv9 and conv7, which oneDNN ran at 90-190 GFLOP/s, faster too (BENCHMARKS.md "Parity
// pairs"). False, with nothing written, where DirectConv3dParityPair does not apply.
bool ParityPairsInto(const at::Tensor& x,
                     const at::Tensor& w,
                     const at::Tensor& b,
                     bool relu,
                     const at::Tensor& dst,
                     bool add) {
  if (c10::GradMode::is_enabled() || !x.device().is_cpu()) return false;
  const auto kernel = CorrelationTaps(w);
  for (int64_t a = 0; a < 2; ++a) {
    for (int64_t p = 0; p < 2; ++p) {
      const bool done = DirectConv3dParityPair(
          x, ParityKernel(kernel, a, p, 0), ParityKernel(kernel, a, p, 1), b, relu, dst, a, p, add);
      if (done) continue;
      // Every pair has the first one's dtypes and sizes but ka, kp.
      if (a != 0 || p != 0) throw Error("ParityPairsInto: a later parity pair was refused");
      return false;
    }
  }
  return true;
}

// Runs the 8 parity convolutions of ConvTranspose3dStride2 and hands each result, y
// (B, Cout, D, H, W), to emit(a, p, q, y): y holds outputs 2m + (a, p, q) along (D, H, W),
// after ReLU when `relu`.
template <typename Emit>
void ForEachParity(
    const at::Tensor& x, const at::Tensor& w, const at::Tensor& b, bool relu, Emit emit) {
  const int64_t size[3] = {x.size(2), x.size(3), x.size(4)};
  const auto kernel = CorrelationTaps(w);
  // x[m + 1] = 0 past the end. Every parity reads this one contiguous tensor: along an axis of
  // one tap it computes one plane, row or column too many, which is dropped; a narrowed input
  // would be copied by every convolution instead.
  at::Tensor padded;
  for (int64_t a = 0; a < 2; ++a) {
    for (int64_t p = 0; p < 2; ++p) {
      for (int64_t q = 0; q < 2; ++q) {
        const auto k = ParityKernel(kernel, a, p, q);
        // Few output channels: the direct kernel reads x in place, zeros past its end.
        auto direct = DirectOptions(kNoPadding, relu);
        direct.out_size = {size[0], size[1], size[2]};
        if (UseDirect(1, x, k, direct)) {
          emit(a, p, q, DirectConv3d(x, k, b, direct));
          continue;
        }
        if (!relu && UseDirectWithGrad(1, x, k, direct)) {
          emit(a, p, q, DirectConv3dWithGrad(x, k, b, direct));
          continue;
        }
        if (!padded.defined()) padded = at::constant_pad_nd(x, {0, 1, 0, 1, 0, 1});
        auto y = Conv3d(padded, k, b, 1, kNoPadding);
        for (int64_t axis = 0; axis < 3; ++axis) {
          if (y.size(2 + axis) != size[axis]) y = y.narrow(2 + axis, 0, size[axis]);
        }
        emit(a, p, q, relu ? y.relu_() : y);
      }
    }
  }
}

// Checks x (B, Cin, D, H, W) and weight (Cin, Cout, 3, 3, 3); returns weight and bias in x's
// dtype (bias may be undefined).
std::pair<at::Tensor, at::Tensor> TransposedConvWeights(const at::Tensor& x,
                                                        const at::Tensor& weight,
                                                        const at::Tensor& bias) {
  CheckShape(x, {kAnyDim, kAnyDim, kAnyDim, kAnyDim, kAnyDim}, "x");
  CheckShape(weight, {x.size(1), kAnyDim, 3, 3, 3}, "weight");
  return {weight.to(x.scalar_type()), bias.defined() ? bias.to(x.scalar_type()) : bias};
}

// (B, C, 2D, 2H, 2W) viewed as (B, C, D, 2, H, 2, W, 2), parity (a, p, q) selected.
at::Tensor ParityView(const at::Tensor& full, int64_t a, int64_t p, int64_t q) {
  const int64_t n = full.size(0), c = full.size(1), d = full.size(2) / 2, h = full.size(3) / 2,
                w = full.size(4) / 2;
  return full.view({n, c, d, 2, h, 2, w, 2}).select(7, q).select(5, p).select(3, a);
}

// Parities (a, p, 0) = y0 and (a, p, 1) = y1 into full (or added): whole rows where
// StoreParityPair applies, else through the stride-2 views.
void StoreParities(const at::Tensor& full,
                   int64_t a,
                   int64_t p,
                   const at::Tensor& y0,
                   const at::Tensor& y1,
                   bool add) {
  if (StoreParityPair(full, a, p, y0, y1, add)) return;
  for (int64_t q = 0; q < 2; ++q) {
    auto view = ParityView(full, a, p, q);
    if (add) {
      view.add_(q == 0 ? y0 : y1);
    } else {
      view.copy_(q == 0 ? y0 : y1);
    }
  }
}

// (B, C, 2D, 2H, 2W) from its 8 parities y_apq (B, C, D, H, W), under autograd: the backward
// gathers each parity's gradient once (copy_ into the parity views would make autograd clone
// the whole gradient once per parity: 8 x 126 MB for conv11 at 640x512, D = 192).
class InterleaveParities : public torch::autograd::Function<InterleaveParities> {
 public:
  static at::Tensor forward(AutogradContext*,
                            const at::Tensor& y0,
                            const at::Tensor& y1,
                            const at::Tensor& y2,
                            const at::Tensor& y3,
                            const at::Tensor& y4,
                            const at::Tensor& y5,
                            const at::Tensor& y6,
                            const at::Tensor& y7) {
    const at::Tensor* ys[8] = {&y0, &y1, &y2, &y3, &y4, &y5, &y6, &y7};
    auto out = at::empty({y0.size(0), y0.size(1), 2 * y0.size(2), 2 * y0.size(3), 2 * y0.size(4)},
                         y0.options());
    for (int n = 0; n < 8; n += 2)
      StoreParities(out, n >> 2, (n >> 1) & 1, *ys[n], *ys[n + 1], false);
    return out;
  }
  static variable_list backward(AutogradContext*, variable_list grad_outputs) {
    variable_list grads(8);
    if (!grad_outputs[0].defined()) return grads;
    const auto g = grad_outputs[0].contiguous();
    const std::vector<int64_t> sizes{
        g.size(0), g.size(1), g.size(2) / 2, g.size(3) / 2, g.size(4) / 2};
    for (int n = 0; n < 8; n += 2) {
      const int64_t a = n >> 2, p = (n >> 1) & 1;
      grads[n] = at::empty(sizes, g.options());
      grads[n + 1] = at::empty(sizes, g.options());
      if (LoadParityPair(g, a, p, grads[n], grads[n + 1])) continue;
      grads[n] = ParityView(g, a, p, 0).contiguous();
      grads[n + 1] = ParityView(g, a, p, 1).contiguous();
    }
    return grads;
  }
};

// ATen's rule (Convolution.cpp, use_mkldnn) for an ungrouped fp32 CPU convolution of an input
// (B, Cin, D, H, ...): B > 1 or B * Cin * D * H > 20480 goes to oneDNN, the rest to slow_conv3d.
bool AtenReferenceConvSize(int64_t batch, int64_t channels, int64_t depth, int64_t height) {
  return batch == 1 && channels * depth * height <= 20480;
}
bool AtenUsesReferenceConv(const at::Tensor& x) {
  return x.device().is_cpu() && x.scalar_type() == at::kFloat && !x.is_mkldnn() &&
         AtenReferenceConvSize(x.size(0), x.size(1), x.size(2), x.size(3));
}

// What both stride-2 training functions (Stride2ConvFunction, Stride2DeconvFunction) need: a
// CPU x under autograd in float32, or in bf16 where the CPU computes it, the weight in x's
// dtype, no bias, oneDNN, and m3vs's kernels on.
bool Stride2TrainingApplies(const at::Tensor& x, const at::Tensor& weight, const at::Tensor& bias) {
  const auto t = x.scalar_type();
  return c10::GradMode::is_enabled() && !bias.defined() && at::hasMKLDNN() && x.device().is_cpu() &&
         !x.is_mkldnn() && (t == at::kFloat || (t == at::kBFloat16 && DirectConv3dTakesBf16())) &&
         weight.scalar_type() == t && SelectedConv3dKernel() != Conv3dKernel::kAten;
}

// Whether Stride2WeightGrad runs the direct kernel for x of this dtype and channel count.
bool DirectStride2WeightGrad(at::ScalarType dtype, int64_t channels) {
  return dtype == at::kFloat && channels <= 8;
}

// The weight gradient (Cout, Cin, 3, 3, 3) of a stride-2 k3 convolution with padding 1 of x
// (B, Cin, D, H, W), even sizes, with weight (in x's dtype), for its upstream gradient g
// (B, Cout, D/2, H/2, W/2). oneDNN's, except for at most 8 float32 input channels, where
// oneDNN's is a reference loop: there the direct kernel's stride-2 rows along D and H, and along
// W g with zeros between its columns. (Two stride-1 calls on x's even and odd columns, kW = 1 and
// 2, skip those zeros but ran 5-10 % slower: the narrow kernels have fewer multiply-adds per load.)
at::Tensor Stride2WeightGrad(const at::Tensor& x, const at::Tensor& g, const at::Tensor& weight) {
  if (DirectStride2WeightGrad(x.scalar_type(), x.size(1))) {
    auto spread =
        at::zeros({g.size(0), g.size(1), g.size(2), g.size(3), 2 * g.size(4)}, g.options());
    spread.view({g.size(0), g.size(1), g.size(2), g.size(3), g.size(4), 2}).select(5, 0).copy_(g);
    return DirectConv3dWeightGrad(x, spread, {3, 3, 3}, {}, /*stride_dh=*/2);
  }
  const std::array<int64_t, 3> twos{2, 2, 2}, ones{1, 1, 1}, zeros{0, 0, 0};
  return std::get<1>(at::convolution_backward(
      g, x, weight, c10::nullopt, twos, kPadOne, ones, false, zeros, 1, {false, true, false}));
}

// The U-Net's transposed convolutions (conv7, conv9, conv11) under autograd on the CPU: a
// stride-2 transposed convolution's gradients are those of the stride-2 convolution it
// transposes, with the roles of x and g swapped. The input gradient is g's stride-2 k3
// convolution with the weight as it is (oneDNN); the weight gradient is that convolution's
// (oneDNN's, or the direct kernel's where g has at most 8 float32 channels and oneDNN runs a
// reference loop: conv1's, Stride2WeightGrad). The 8 parity convolutions' gradients, their sum
// and the de-interleave ran at about 60 GFLOP/s (conv11). The forward is inference's: the
// parity pairs straight into the output (grad mode is off in forward).
class Stride2DeconvFunction : public torch::autograd::Function<Stride2DeconvFunction> {
 public:
  static at::Tensor forward(AutogradContext* ctx, const at::Tensor& x, const at::Tensor& weight) {
    ctx->save_for_backward({x, weight});
    return ConvTranspose3dStride2(x, weight);
  }
  static variable_list backward(AutogradContext* ctx, variable_list grad_outputs) {
    const auto saved = ctx->get_saved_variables();
    const auto x = saved[0].contiguous(), weight = saved[1].contiguous();
    at::Tensor grad_x, grad_w;
    if (!grad_outputs[0].defined()) return {grad_x, grad_w};
    const auto g = grad_outputs[0].contiguous();
    const std::array<int64_t, 3> twos{2, 2, 2}, ones{1, 1, 1};
    if (ctx->needs_input_grad(0)) {
      grad_x = at::mkldnn_convolution(g, weight, {}, kPadOne, twos, ones, /*groups=*/1);
    }
    // g is the strided convolution's input, x its upstream gradient.
    if (ctx->needs_input_grad(1)) grad_w = Stride2WeightGrad(g, x, weight);
    return {grad_x, grad_w};
  }
};

// Where Stride2DeconvFunction runs: Stride2TrainingApplies for x (B, Cin, D, H, W) and weight
// (Cin, Cout, 3, 3, 3); in bf16 that includes conv11 (76-77 -> 31-39 ms, forward and backward,
// against float32 between casts). Its oneDNN weight gradient needs a g (B, Cout, 2D, 2H, 2W)
// that ATen's rule gives to oneDNN rather than to its slow reference kernel.
bool UseStride2DeconvWithGrad(const at::Tensor& x, const at::Tensor& weight, const at::Tensor& b) {
  if (!Stride2TrainingApplies(x, weight, b)) return false;
  const int64_t cout = weight.size(1);
  return DirectStride2WeightGrad(x.scalar_type(), cout) ||
         !AtenReferenceConvSize(x.size(0), cout, 2 * x.size(2), 2 * x.size(3));
}

}  // namespace

at::Tensor ConvTranspose3dStride2(const at::Tensor& x,
                                  const at::Tensor& weight,
                                  const at::Tensor& bias) {
  const auto [w, b] = TransposedConvWeights(x, weight, bias);
  if (x.is_cuda()) return at::conv_transpose3d(x, w, b, 2, 1, 1);
  if (UseStride2DeconvWithGrad(x, w, b)) return Stride2DeconvFunction::apply(x, w);
  if (Float32InTraining(x, w.size(0), w.size(1))) {
    const auto xf = x.to(at::kFloat);
    return ConvTranspose3dStride2(xf, Cast(weight, xf), Cast(bias, xf)).to(at::kBFloat16);
  }
  if (c10::GradMode::is_enabled()) {
    std::vector<at::Tensor> ys(8);
    ForEachParity(x, w, b, /*relu=*/false, [&](int64_t a, int64_t p, int64_t q, at::Tensor y) {
      ys[a * 4 + p * 2 + q] = std::move(y);
    });
    return InterleaveParities::apply(ys[0], ys[1], ys[2], ys[3], ys[4], ys[5], ys[6], ys[7]);
  }
  auto out =
      at::empty({x.size(0), w.size(1), 2 * x.size(2), 2 * x.size(3), 2 * x.size(4)}, x.options());
  if (ParityPairsInto(x, w, b, /*relu=*/false, out, /*add=*/false)) return out;
  at::Tensor even;  // parity (a, p, 0), stored with (a, p, 1)
  ForEachParity(x, w, b, /*relu=*/false, [&](int64_t a, int64_t p, int64_t q, const at::Tensor& y) {
    if (q == 0) {
      even = y;
    } else {
      StoreParities(out, a, p, even, y, /*add=*/false);
    }
  });
  return out;
}

void ConvTranspose3dStride2ReluAdd(const at::Tensor& x,
                                   const at::Tensor& weight,
                                   const at::Tensor& bias,
                                   at::Tensor& sum) {
  const auto [w, b] = TransposedConvWeights(x, weight, bias);
  CheckShape(sum, {x.size(0), weight.size(1), 2 * x.size(2), 2 * x.size(3), 2 * x.size(4)}, "sum");
  CheckArg(!c10::GradMode::is_enabled() && sum.is_contiguous(),
           "ConvTranspose3dStride2ReluAdd: inference only (no autograd), contiguous sum");
  if (x.is_cuda()) {
    sum.add_(at::conv_transpose3d(x, w, b, 2, 1, 1).relu_());
    return;
  }
  if (ParityPairsInto(x, w, b, /*relu=*/true, sum, /*add=*/true)) return;
  at::Tensor even;  // parity (a, p, 0), added with (a, p, 1)
  ForEachParity(x, w, b, /*relu=*/true, [&](int64_t a, int64_t p, int64_t q, const at::Tensor& y) {
    if (q == 0) {
      even = y;
    } else {
      StoreParities(sum, a, p, even, y, /*add=*/true);
    }
  });
}

namespace {

// Conv3d followed by ReLU; the direct kernel fuses the ReLU into its store.
at::Tensor Conv3dRelu(const at::Tensor& x,
                      const at::Tensor& weight,
                      const at::Tensor& bias,
                      int64_t stride,
                      at::IntArrayRef padding) {
  if (padding.size() == 3) {
    const auto o = DirectOptions(padding, /*relu=*/true);
    if (UseDirect(stride, x, weight, o)) return DirectConv3d(x, weight, bias, o);
  }
  return Conv3d(x, weight, bias, stride, padding).relu_();
}

// A stride-2 k3 convolution with padding 1 of few input channels (conv1's 8 -> 16) under
// autograd, on even sizes: oneDNN's forward, the input gradient as the transposed convolution
// ConvTranspose3dStride2(g, weight), whose parity pairs run in the direct kernel, and the weight
// gradient Stride2WeightGrad's (the direct kernel's in float32). oneDNN's float32 backward there
// (its reference weight gradient for so few channels) ran at 41 GFLOP/s: 166 -> 141 ms at
// 640x512 (BENCHMARKS.md). In bf16, where the CPU computes it, oneDNN's backward took 64-67 ms
// against 44-47 with the parity pairs' input gradient (BM_LayerGrad, the same sitting); conv3
// and conv5 (16 and 32 input channels) are faster in oneDNN's backward in both dtypes.
class Stride2ConvFunction : public torch::autograd::Function<Stride2ConvFunction> {
 public:
  static at::Tensor forward(AutogradContext* ctx, const at::Tensor& x, const at::Tensor& weight) {
    ctx->save_for_backward({x, weight});
    const std::array<int64_t, 3> twos{2, 2, 2};
    return at::mkldnn_convolution(
        x.contiguous(), weight.contiguous(), {}, kPadOne, twos, kPadOne, /*groups=*/1);
  }
  static variable_list backward(AutogradContext* ctx, variable_list grad_outputs) {
    const auto saved = ctx->get_saved_variables();
    const auto &x = saved[0], &weight = saved[1];
    at::Tensor grad_x, grad_w;
    if (!grad_outputs[0].defined()) return {grad_x, grad_w};
    const auto g = grad_outputs[0].contiguous();
    if (ctx->needs_input_grad(0)) grad_x = ConvTranspose3dStride2(g, weight);
    if (ctx->needs_input_grad(1)) {
      grad_w = Stride2WeightGrad(x.contiguous(), g, weight.contiguous());
    }
    return {grad_x, grad_w};
  }
};

bool UseStride2WithGrad(const at::Tensor& x,
                        const at::Tensor& weight,
                        const at::Tensor& bias,
                        int64_t stride,
                        at::IntArrayRef padding) {
  if (stride != 2 || !Stride2TrainingApplies(x, weight, bias) || x.size(1) > 8 ||
      weight.size(0) > 16) {
    return false;
  }
  for (int axis = 0; axis < 3; ++axis) {
    if (padding[axis] != 1 || weight.size(2 + axis) != 3 || x.size(2 + axis) % 2 != 0) {
      return false;
    }
  }
  return true;
}

// conv0 (32 -> 8) in depth pairs: oneDNN computes output channels in blocks of 16, so 8 of them
// waste half its work. The same convolution as one with 16 output channels, stride 2 along D and
// 4 taps there: output channel 2o + a computes planes 2m + a of channel o, from w's 3 taps put
// at offset a of the 4 (a zero tap at the other end). 4/3 of the multiply-adds, none of them
// padding: at 640x512, D = 192 forward 386 -> 281 ms and backward 658 -> 461 ms (BENCHMARKS.md
// "The U-Net in training, and conv0 in depth pairs"). Differentiable; the interleave back to
// (B, 8, D, H, W) is one copy.
bool UseDepthPairs(const at::Tensor& x,
                   const at::Tensor& weight,
                   int64_t stride,
                   at::IntArrayRef padding) {
  if (stride != 1 || !x.device().is_cpu() || !at::hasMKLDNN() || x.is_mkldnn() || x.dim() != 5 ||
      weight.dim() != 5 || SelectedConv3dKernel() == Conv3dKernel::kAten) {
    return false;
  }
  const auto t = x.scalar_type();
  if ((t != at::kFloat && t != at::kBFloat16) || weight.size(0) != 8 || x.size(1) < 16 ||
      weight.size(2) != 3 || padding[0] > 1) {
    return false;
  }
  const int64_t depth_out = x.size(2) + 2 * padding[0] - 2;
  return depth_out >= 2 && depth_out % 2 == 0;
}

at::Tensor Conv3dDepthPairs(const at::Tensor& x,
                            const at::Tensor& weight,
                            const at::Tensor& bias,
                            at::IntArrayRef padding) {
  const int64_t cout = weight.size(0), cin = weight.size(1);
  // (Cout, 2, Cin, 4, kH, kW): pair member a holds w's taps at [a, a + 3).
  const auto pairs = at::stack({at::constant_pad_nd(weight, {0, 0, 0, 0, 0, 1}),
                                at::constant_pad_nd(weight, {0, 0, 0, 0, 1, 0})},
                               1)
                         .reshape({2 * cout, cin, 4, weight.size(3), weight.size(4)});
  const auto pair_bias =
      bias.defined() ? bias.view({cout, 1}).expand({cout, 2}).reshape({2 * cout}) : bias;
  const std::array<int64_t, 3> strides{2, 1, 1}, ones{1, 1, 1};
  at::Tensor y;
  if (!c10::GradMode::is_enabled()) {
    y = at::mkldnn_convolution(x.contiguous(), pairs, pair_bias, padding, strides, ones, 1);
  } else {
    y = at::conv3d(x, pairs, pair_bias, strides, padding);
  }
  const int64_t b = y.size(0), m = y.size(2), h = y.size(3), w = y.size(4);
  return y.view({b, cout, 2, m, h, w}).permute({0, 1, 3, 2, 4, 5}).reshape({b, cout, 2 * m, h, w});
}

}  // namespace

bool Conv3dUsesDepthPairs(const at::Tensor& x,
                          const at::Tensor& weight,
                          int64_t stride,
                          at::IntArrayRef padding) {
  return padding.size() == 3 && UseDepthPairs(x, weight, stride, padding);
}

at::Tensor Conv3d(const at::Tensor& x,
                  const at::Tensor& weight,
                  const at::Tensor& bias,
                  int64_t stride,
                  at::IntArrayRef padding) {
  CheckShape(x, {kAnyDim, kAnyDim, kAnyDim, kAnyDim, kAnyDim}, "x");
  CheckShape(weight, {kAnyDim, x.size(1), kAnyDim, kAnyDim, kAnyDim}, "weight");
  CheckArg(padding.size() == 3, "Conv3d: padding needs 3 values");
  {  // few output channels: the direct kernel (direct_conv3d.h)
    const auto o = DirectOptions(padding, /*relu=*/false);
    if (UseDirect(stride, x, weight, o)) return DirectConv3d(x, weight, bias, o);
    if (UseDirectWithGrad(stride, x, weight, o)) return DirectConv3dWithGrad(x, weight, bias, o);
    // One output channel in bf16 training (prob): the bf16 rows' input gradient pairs output
    // channels, so the weight gets a zero second one and the result is the first. At 640x512,
    // D = 192 forward 16 -> 8.5 ms and backward 30 -> 22 ms against float32 between casts
    // (BM_LayerGrad, alternated).
    if (c10::GradMode::is_enabled() && x.device().is_cpu() && x.scalar_type() == at::kBFloat16 &&
        weight.size(0) == 1) {
      const auto pair = at::cat({weight, at::zeros_like(weight)}, 0);
      if (UseDirectWithGrad(stride, x, pair, o)) {
        const auto pair_bias = bias.defined() ? at::cat({bias, at::zeros_like(bias)}, 0) : bias;
        return DirectConv3dWithGrad(x, pair, pair_bias, o).narrow(1, 0, 1);
      }
    }
  }
  if (stride == 1 && Float32InTraining(x, x.size(1), weight.size(0))) {
    const auto xf = x.to(at::kFloat);
    return Conv3d(xf, Cast(weight, xf), Cast(bias, xf), 1, padding).to(at::kBFloat16);
  }
  if (UseDepthPairs(x, weight, stride, padding)) return Conv3dDepthPairs(x, weight, bias, padding);
  if (UseStride2WithGrad(x, weight, bias, stride, padding)) {
    return Stride2ConvFunction::apply(x, weight);
  }
  const std::array<int64_t, 3> strides{stride, stride, stride}, ones{1, 1, 1};
  const auto t = x.scalar_type();
  const bool mkldnn = x.device().is_cpu() && at::hasMKLDNN();
  if (mkldnn && !c10::GradMode::is_enabled() && (t == at::kFloat || t == at::kBFloat16)) {
    return at::mkldnn_convolution(
        x.contiguous(), weight.contiguous(), bias, padding, strides, ones, 1);
  }
  const int64_t cin = x.size(1), cout = weight.size(0), half = cin / 2;
  if (!mkldnn || !AtenUsesReferenceConv(x) || cin % 2 != 0) {
    return at::conv3d(x, weight, bias, strides, padding);
  }
  // Group g convolves input channels [g * half, (g + 1) * half) into outputs [g * cout, ...).
  const auto grouped = at::cat({weight.narrow(1, 0, half), weight.narrow(1, half, half)}, 0);
  const auto y = at::conv3d(x, grouped, {}, strides, padding, ones, /*groups=*/2);
  auto out = y.narrow(1, 0, cout) + y.narrow(1, cout, cout);
  if (bias.defined()) out = out + bias.view({1, cout, 1, 1, 1});
  return out;
}

at::Tensor Conv3dDepthSlab(const at::Tensor& x, const at::Tensor& weight, const at::Tensor& bias) {
  return Conv3d(x, weight, bias, 1, kDepthSlabPadding);
}

namespace {

// The 2-D convolutions that Conv2dInference and Conv2dTraining give to the direct kernel, on
// (B, C, 1, H, W) views: 3x3, stride 1, padding 1, at most 32 input and max_out output channels.
// Returns the kernel's options for them, or nullopt.
std::optional<DirectConv3dOptions> OnePlaneOptions(const at::Tensor& x,
                                                   const at::Tensor& weight,
                                                   int64_t stride,
                                                   int64_t padding,
                                                   int64_t max_out,
                                                   bool relu) {
  if (stride != 1 || padding != 1 || x.dim() != 4 || weight.dim() != 4 || weight.size(2) != 3 ||
      weight.size(3) != 3 || x.size(1) > 32 || weight.size(0) > max_out) {
    return std::nullopt;
  }
  DirectConv3dOptions o;
  o.padding = {0, 1, 1};
  o.relu = relu;
  o.max_out_channels = max_out;
  return o;
}

// Training BatchNorm with statistics per view: y (V * G, C, H, W) view-major, as V calls of bn
// on each view's G images (the release runs the feature net one view at a time), computed as
// one batch_norm over (G, V * C, H, W) with gamma and beta repeated V times. The per-view
// narrow and cat cost a copy of every activation in the forward and, in the backward, V
// zero-filled full-size gradients summed (feature net backward at 640x512, V = 3: BENCHMARKS.md
// "Fused feature term"). The running statistics get the V updates one after another, as V calls
// would make them, and num_batches_tracked counts V. Then the ReLU where `relu`. Needs
// HasAffineMomentumStats.
at::Tensor BatchNormPerView(const at::Tensor& y, nn::BatchNorm2d& bn, int64_t views, bool relu) {
  const int64_t g = y.size(0) / views, c = y.size(1), h = y.size(2), w = y.size(3);
  const auto grouped =
      g == 1 ? y.reshape({1, views * c, h, w})
             : y.view({views, g, c, h, w}).transpose(0, 1).reshape({g, views * c, h, w});
  const double momentum = *bn->options.momentum(), keep = 1.0 - momentum;
  const auto weight = bn->weight.repeat({views}), bias = bn->bias.repeat({views});
  auto mean = bn->running_mean.repeat({views}), var = bn->running_var.repeat({views});
  const bool fused = BatchNormReluApplies(grouped, weight, bias, mean, var);
  at::Tensor out;
  if (fused) {
    // Momentum 1: the slots get the views' statistics, and each view's update below is the
    // kernel's own, so this equals V calls of the module bit for bit (statistics, and so the
    // ReLU's masks in a later eval pass).
    out = BatchNormReluTraining(grouped, weight, bias, mean, var, 1.0, bn->options.eps(), relu);
    torch::NoGradGuard no_grad;
    for (auto [running, stats] :
         {std::pair{bn->running_mean, mean}, std::pair{bn->running_var, var}}) {
      const auto per_view = stats.view({views, c}).to(at::kDouble);
      for (int64_t v = 0; v < views; ++v) {
        running.copy_(running.to(at::kDouble) * keep + per_view[v] * momentum);
      }
    }
  } else {
    out = at::batch_norm(grouped,
                         weight,
                         bias,
                         mean,
                         var,
                         /*training=*/true,
                         momentum,
                         bn->options.eps(),
                         /*cudnn_enabled=*/true);
    // Slot v holds keep * r + momentum * stat_v from the same r; view by view, r becomes
    // keep * r + momentum * stat_v in turn.
    torch::NoGradGuard no_grad;
    for (auto [running, slots] :
         {std::pair{bn->running_mean, mean}, std::pair{bn->running_var, var}}) {
      const auto start = running.clone();
      const auto per_view = slots.view({views, c});
      for (int64_t v = 0; v < views; ++v) {
        running.mul_(keep).add_(per_view[v] - start * keep);
      }
    }
  }
  {
    torch::NoGradGuard no_grad;
    bn->num_batches_tracked.add_(views);
  }
  // The ReLU in place before the view back: in place on a view, autograd would clone the whole
  // gradient for it (CopySlices).
  if (relu && !fused) out.relu_();
  if (g == 1) return out.view(y.sizes());
  return out.view({g, views, c, h, w}).transpose(0, 1).reshape(y.sizes());
}

}  // namespace

at::Tensor Conv2dTraining(const at::Tensor& x,
                          const at::Tensor& weight,
                          int64_t stride,
                          int64_t padding) {
  const auto o = OnePlaneOptions(x, weight, stride, padding, /*max_out=*/16, /*relu=*/false);
  if (o && c10::GradMode::is_enabled()) {
    const auto x5 = x.unsqueeze(2), w5 = weight.unsqueeze(2);
    if (DirectConv3dGradApplies(x5, w5, *o)) {
      return DirectConv3dWithGrad(x5, w5, {}, *o).squeeze(2);
    }
  }
  return at::conv2d(x, weight, {}, stride, padding);
}

at::Tensor Conv2dInference(const at::Tensor& x,
                           const at::Tensor& weight,
                           const at::Tensor& bias,
                           int64_t stride,
                           int64_t padding,
                           bool relu) {
  CheckShape(x, {kAnyDim, kAnyDim, kAnyDim, kAnyDim}, "x");
  CheckShape(weight, {kAnyDim, x.size(1), kAnyDim, kAnyDim}, "weight");
  if (const auto o = OnePlaneOptions(x, weight, stride, padding, /*max_out=*/32, relu)) {
    const auto x5 = x.unsqueeze(2), w5 = weight.unsqueeze(2);
    if (DirectConv3dApplies(x5, w5, *o)) return DirectConv3d(x5, w5, bias, *o).squeeze(2);
  }
  auto y = at::conv2d(x, weight, bias, stride, padding);
  return relu ? y.relu_() : y;
}

ConvBnReLU2dImpl::ConvBnReLU2dImpl(int64_t in_channels,
                                   int64_t out_channels,
                                   int64_t kernel,
                                   int64_t stride,
                                   int64_t padding,
                                   bool relu)
    : stride_(stride), padding_(padding), relu_(relu) {
  conv = register_module("conv",
                         nn::Conv2d(nn::Conv2dOptions(in_channels, out_channels, kernel)
                                        .stride(stride)
                                        .padding(padding)
                                        .bias(false)));
  bn = register_module("bn", nn::BatchNorm2d(out_channels));
}

at::Tensor ConvBnReLU2dImpl::forward(const at::Tensor& x, int64_t views) {
  CheckArg(views >= 1 && x.size(0) % views == 0,
           "ConvBnReLU2d: the batch must hold `views` equal groups");
  if (Inference(*this)) {  // eval statistics: one pass less over every activation
    auto [w, b] = FoldBatchNorm(conv->weight, bn, /*out_axis=*/0, x);
    return Conv2dInference(x, w, b, stride_, padding_, relu_);
  }
  const bool same = x.scalar_type() == conv->weight.scalar_type();
  const auto y = Conv2dTraining(x, same ? conv->weight : Cast(conv->weight, x), stride_, padding_);
  auto normalise = [&](const at::Tensor& t) { return same ? bn(t) : BatchNormCast(t, bn); };
  at::Tensor out;
  if (views == 1 || !bn->is_training()) {
    // The same kernel as BatchNormPerView's, so one view at a time and all at once agree.
    if (bn->is_training()) return BatchNormReluTrain(y, bn, relu_);
    out = normalise(y);
  } else if (same && HasAffineMomentumStats(bn)) {
    return BatchNormPerView(y, bn, views, relu_);
  } else {
    const int64_t group = x.size(0) / views;
    std::vector<at::Tensor> parts;
    parts.reserve(views);
    for (int64_t v = 0; v < views; ++v) parts.push_back(normalise(y.narrow(0, v * group, group)));
    out = at::cat(parts);
  }
  return relu_ ? out.relu_() : out;
}

ConvBnReLU3dImpl::ConvBnReLU3dImpl(int64_t in_channels, int64_t out_channels, int64_t stride)
    : stride_(stride) {
  conv = register_module(
      "conv",
      nn::Conv3d(
          nn::Conv3dOptions(in_channels, out_channels, 3).stride(stride).padding(1).bias(false)));
  bn = register_module("bn", nn::BatchNorm3d(out_channels));
}

at::Tensor ConvBnReLU3dImpl::forward(const at::Tensor& x) {
  if (Inference(*this)) {
    auto [w, b] = FoldBatchNorm(conv->weight, bn, /*out_axis=*/0, x);
    return Conv3dRelu(x, w, b, stride_, kPadOne);
  }
  return BatchNormReluTrain(Conv3d(x, Cast(conv->weight, x), {}, stride_, kPadOne), bn);
}

at::Tensor ConvBnReLU3dImpl::ForwardDepthSlab(const at::Tensor& x) {
  CheckArg(stride_ == 1 && Inference(*this),
           "ConvBnReLU3d::ForwardDepthSlab: stride-1 inference (eval mode, no autograd) only");
  auto [w, b] = FoldBatchNorm(conv->weight, bn, /*out_axis=*/0, x);
  return Conv3dRelu(x, w, b, 1, kDepthSlabPadding);
}

DeconvBnReLU3dImpl::DeconvBnReLU3dImpl(int64_t in_channels, int64_t out_channels) {
  deconv =
      register_module("0",
                      nn::ConvTranspose3d(nn::ConvTranspose3dOptions(in_channels, out_channels, 3)
                                              .stride(2)
                                              .padding(1)
                                              .output_padding(1)
                                              .bias(false)));
  bn = register_module("1", nn::BatchNorm3d(out_channels));
}

at::Tensor DeconvBnReLU3dImpl::forward(const at::Tensor& x) {
  if (Inference(*this)) {
    auto [w, b] = FoldBatchNorm(deconv->weight, bn, /*out_axis=*/1, x);
    return ConvTranspose3dStride2(x, w, b).relu_();
  }
  return BatchNormReluTrain(ConvTranspose3dStride2(x, deconv->weight), bn);
}

void DeconvBnReLU3dImpl::ForwardAddInPlace(const at::Tensor& x, at::Tensor& skip) {
  CheckArg(Inference(*this),
           "DeconvBnReLU3d::ForwardAddInPlace: inference (eval mode, no autograd) only");
  auto [w, b] = FoldBatchNorm(deconv->weight, bn, /*out_axis=*/1, x);
  if (!skip.is_contiguous()) skip = skip.contiguous();
  ConvTranspose3dStride2ReluAdd(x, w, b, skip);
}

}  // namespace m3vs::model
