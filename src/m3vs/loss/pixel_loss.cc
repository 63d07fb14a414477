#include "m3vs/loss/pixel_loss.h"

#include <ATen/ATen.h>

#include <cmath>

#include "m3vs/util/errors.h"
#include "m3vs/util/tensor_checks.h"

namespace m3vs::loss {
namespace {

// Forward differences along the last (x) or second-to-last (y) dimension.
at::Tensor DiffX(const at::Tensor& t) {
  const int64_t w = t.size(-1);
  return t.narrow(-1, 1, w - 1) - t.narrow(-1, 0, w - 1);
}
at::Tensor DiffY(const at::Tensor& t) {
  const int64_t h = t.size(-2);
  return t.narrow(-2, 1, h - 1) - t.narrow(-2, 0, h - 1);
}
// Pairs (and triples, for second differences) of valid pixels.
at::Tensor PairX(const at::Tensor& m) {
  const int64_t w = m.size(-1);
  return m.narrow(-1, 1, w - 1) * m.narrow(-1, 0, w - 1);
}
at::Tensor PairY(const at::Tensor& m) {
  const int64_t h = m.size(-2);
  return m.narrow(-2, 1, h - 1) * m.narrow(-2, 0, h - 1);
}

void CheckPair(const at::Tensor& ref, const at::Tensor& warped, const at::Tensor& valid) {
  CheckShape(ref, {kAnyDim, kAnyDim, kAnyDim, kAnyDim}, "ref");
  CheckShape(warped, {ref.size(0), ref.size(1), ref.size(2), ref.size(3)}, "warped");
  CheckShape(valid, {ref.size(0), 1, ref.size(2), ref.size(3)}, "valid");
  CheckArg(ref.size(2) >= 3 && ref.size(3) >= 3, "loss: maps must be at least 3 x 3 pixels");
}

// Depthwise 2-D convolution of every channel with the (k, k) window, zero padding k / 2.
at::Tensor WindowConv(const at::Tensor& t, const at::Tensor& kernel) {
  const int64_t c = t.size(1);
  const int64_t k = kernel.size(0);
  const auto weight = kernel.view({1, 1, k, k}).expand({c, 1, k, k}).contiguous();
  return at::conv2d(t, weight, /*bias=*/{}, /*stride=*/1, /*padding=*/k / 2, /*dilation=*/1,
                    /*groups=*/c);
}

}  // namespace

at::Tensor ApplyPenalty(const at::Tensor& diff, Penalty penalty) {
  if (penalty == Penalty::kL1) return diff.abs();
  const auto a = diff.abs();
  return at::where(a < 1.0, 0.5 * diff * diff, a - 0.5);
}

at::Tensor MaskedMean(const at::Tensor& values, const at::Tensor& mask) {
  const auto count = mask.sum() * static_cast<double>(values.size(1));
  return (values * mask).sum() / count.clamp_min(1.0);
}

PhotoTerms PhotometricLoss(const at::Tensor& ref, const at::Tensor& warped,
                           const at::Tensor& valid, Penalty penalty) {
  CheckPair(ref, warped, valid);
  PhotoTerms terms;
  terms.colour = MaskedMean(ApplyPenalty(ref - warped, penalty), valid);
  terms.gradient = MaskedMean((DiffX(ref) - DiffX(warped)).abs(), PairX(valid)) +
                   MaskedMean((DiffY(ref) - DiffY(warped)).abs(), PairY(valid));
  return terms;
}

at::Tensor SsimWindowKernel(SsimWindow window, const at::TensorOptions& options) {
  if (window == SsimWindow::kBox3) return at::full({3, 3}, 1.0 / 9.0, options);
  constexpr int kSize = 11;
  constexpr double kSigma = 1.5;
  auto g = at::empty({kSize}, options.dtype(at::kDouble).device(at::kCPU));
  auto acc = g.accessor<double, 1>();
  double sum = 0;
  for (int i = 0; i < kSize; ++i) {
    const double d = i - kSize / 2;
    acc[i] = std::exp(-d * d / (2 * kSigma * kSigma));
    sum += acc[i];
  }
  g /= sum;
  return at::outer(g, g).to(options);  // separable, sums to 1
}

at::Tensor MaskedSsimMap(const at::Tensor& x, const at::Tensor& y, const at::Tensor& mask,
                         SsimWindow window, double c1, double c2) {
  CheckPair(x, y, mask);
  const auto kernel = SsimWindowKernel(window, x.options().requires_grad(false));
  const auto m = mask.to(x.dtype());
  const auto weight = WindowConv(m, kernel).clamp_min(1e-8);  // (B, 1, h, w)
  const auto mean = [&](const at::Tensor& t) { return WindowConv(t * m, kernel) / weight; };
  const auto mu_x = mean(x);
  const auto mu_y = mean(y);
  const auto var_x = mean(x * x) - mu_x * mu_x;
  const auto var_y = mean(y * y) - mu_y * mu_y;
  const auto cov = mean(x * y) - mu_x * mu_y;
  return ((2 * mu_x * mu_y + c1) * (2 * cov + c2)) /
         ((mu_x * mu_x + mu_y * mu_y + c1) * (var_x + var_y + c2));
}

at::Tensor SsimLoss(const at::Tensor& ref, const at::Tensor& warped, const at::Tensor& valid,
                    const SsimOptions& options) {
  CheckPair(ref, warped, valid);
  const auto m = valid.to(ref.dtype());
  if (options.mode == SsimMode::kWindowed) {
    const auto s = MaskedSsimMap(ref, warped, m, options.window, options.c1, options.c2);
    return MaskedMean((1.0 - s) * 0.5, m);
  }
  // Release: the valid values in (b, c, h, w) order as a 1 x N image, plain windowed SSIM on it.
  const auto sel = (m > 0.5).expand_as(ref);
  const auto a = ref.masked_select(sel);
  if (a.numel() == 0) return (warped * 0).sum();
  const auto b = warped.masked_select(sel);
  const auto kernel = SsimWindowKernel(options.window, ref.options().requires_grad(false));
  const auto strip = [](const at::Tensor& t) { return t.view({1, 1, 1, -1}); };
  const auto conv = [&](const at::Tensor& t) { return WindowConv(t, kernel); };
  const auto sa = strip(a);
  const auto sb = strip(b);
  const auto mu_a = conv(sa);
  const auto mu_b = conv(sb);
  const auto var_a = conv(sa * sa) - mu_a * mu_a;
  const auto var_b = conv(sb * sb) - mu_b * mu_b;
  const auto cov = conv(sa * sb) - mu_a * mu_b;
  const auto s = ((2 * mu_a * mu_b + options.c1) * (2 * cov + options.c2)) /
                 ((mu_a * mu_a + mu_b * mu_b + options.c1) * (var_a + var_b + options.c2));
  return 1.0 - s.mean();
}

SmoothTerms SmoothnessLoss(const at::Tensor& depth, const at::Tensor& image, double alpha_first,
                           double alpha_second) {
  CheckShape(depth, {kAnyDim, kAnyDim, kAnyDim}, "depth");
  CheckShape(image, {depth.size(0), kAnyDim, depth.size(1), depth.size(2)}, "image");
  CheckArg(depth.size(1) >= 3 && depth.size(2) >= 3, "loss: depth must be at least 3 x 3");
  const auto z = depth.unsqueeze(1);  // (B, 1, h, w)
  const auto edge = [](const at::Tensor& image_diff, double alpha) {
    return at::exp(-alpha * image_diff.abs().mean(1, /*keepdim=*/true));
  };
  SmoothTerms terms;
  terms.first = (DiffX(z).abs() * edge(DiffX(image), alpha_first)).mean() +
                (DiffY(z).abs() * edge(DiffY(image), alpha_first)).mean();
  terms.second = (DiffX(DiffX(z)).abs() * edge(DiffX(DiffX(image)), alpha_second)).mean() +
                 (DiffY(DiffY(z)).abs() * edge(DiffY(DiffY(image)), alpha_second)).mean();
  return terms;
}

}  // namespace m3vs::loss
