#include "m3vs/loss/pixel_loss.h"

#include <ATen/ATen.h>

#include <cmath>
#include <vector>

#include "m3vs/loss/window_sum.h"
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
// Masks of horizontally / vertically adjacent pixel pairs that are both valid.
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
  CheckShape(valid, {ref.size(0), kAnyDim, ref.size(2), ref.size(3)}, "valid");
  CheckArg(valid.size(1) == 1 || valid.size(1) == ref.size(1),
           "loss: the valid mask must have 1 channel or as many as the maps");
  CheckArg(ref.size(2) >= 3 && ref.size(3) >= 3, "loss: maps must be at least 3 x 3 pixels");
}

// The 1-D factor g of the separable window (g g^T = SsimWindowKernel): (k,) summing to 1.
at::Tensor WindowFactor(SsimWindow window, const at::TensorOptions& options) {
  if (window == SsimWindow::kBox3) return at::full({3}, 1.0 / 3.0, options);
  constexpr int kSize = 11;
  constexpr double kSigma = 1.5;
  std::vector<double> g(kSize);
  double sum = 0;
  for (int i = 0; i < kSize; ++i) {
    const double d = i - kSize / 2;
    g[i] = std::exp(-d * d / (2 * kSigma * kSigma));
    sum += g[i];
  }
  for (double& v : g) v /= sum;
  return at::tensor(g, at::kDouble).to(options);
}

}  // namespace

at::Tensor ApplyPenalty(const at::Tensor& diff, Penalty penalty) {
  if (penalty == Penalty::kL1) return diff.abs();
  const auto a = diff.abs();
  return at::where(a < 1.0, 0.5 * diff * diff, a - 0.5);
}

at::Tensor MaskedMean(const at::Tensor& values, const at::Tensor& mask) {
  // A per-pixel mask counts every channel; a per-element mask counts itself.
  const auto count = mask.sum() * static_cast<double>(values.size(1) / mask.size(1));
  return (values * mask).sum() / count.clamp_min(1.0);
}

PhotoTerms PhotometricLoss(const at::Tensor& ref,
                           const at::Tensor& warped,
                           const at::Tensor& valid,
                           Penalty penalty,
                           ValidMask pairs) {
  CheckPair(ref, warped, valid);
  PhotoTerms terms;
  terms.colour = MaskedMean(ApplyPenalty(ref - warped, penalty), valid);
  const int64_t h = valid.size(2), w = valid.size(3);
  const bool first = pairs == ValidMask::kRelease;
  const auto pair_x = first ? valid.narrow(3, 0, w - 1) : PairX(valid);
  const auto pair_y = first ? valid.narrow(2, 0, h - 1) : PairY(valid);
  terms.gradient = MaskedMean((DiffX(ref) - DiffX(warped)).abs(), pair_x) +
                   MaskedMean((DiffY(ref) - DiffY(warped)).abs(), pair_y);
  return terms;
}

at::Tensor SsimWindowKernel(SsimWindow window, const at::TensorOptions& options) {
  const auto g = WindowFactor(window, options);
  return at::outer(g, g);  // separable, sums to 1
}

at::Tensor MaskedSsimMap(const at::Tensor& x,
                         const at::Tensor& y,
                         const at::Tensor& mask,
                         SsimWindow window,
                         double c1,
                         double c2) {
  CheckPair(x, y, mask);
  const auto factor = WindowFactor(window, x.options().requires_grad(false));
  const auto m = mask.to(x.dtype());
  const int64_t c = x.size(1);
  // One depthwise pass over [M, Mx, My, Mx^2, My^2, Mxy] (6 groups of C channels, M repeated).
  const auto mx = m * x;
  const auto my = m * y;
  const auto sums = WindowSum(at::cat({m.expand_as(x), mx, my, mx * x, my * y, mx * y}, 1), factor);
  const auto stat = sums.split(c, 1);
  const auto weight = stat[0].clamp_min(1e-8);
  const auto mu_x = stat[1] / weight;
  const auto mu_y = stat[2] / weight;
  const auto var_x = stat[3] / weight - mu_x * mu_x;
  const auto var_y = stat[4] / weight - mu_y * mu_y;
  const auto cov = stat[5] / weight - mu_x * mu_y;
  return ((2 * mu_x * mu_y + c1) * (2 * cov + c2)) /
         ((mu_x * mu_x + mu_y * mu_y + c1) * (var_x + var_y + c2));
}

at::Tensor SsimLoss(const at::Tensor& ref,
                    const at::Tensor& warped,
                    const at::Tensor& valid,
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
  const auto factor = WindowFactor(options.window, ref.options().requires_grad(false));
  const auto strip = [](const at::Tensor& t) { return t.view({1, 1, 1, -1}); };
  const auto conv = [&](const at::Tensor& t) { return WindowSum(t, factor); };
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

SmoothTerms SmoothnessLoss(const at::Tensor& depth,
                           const at::Tensor& image,
                           double alpha_first,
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
