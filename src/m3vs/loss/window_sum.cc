#include "m3vs/loss/window_sum.h"

#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <torch/csrc/autograd/custom_function.h>

#include <vector>

#include "m3vs/util/errors.h"

namespace m3vs::loss {
namespace {

using torch::autograd::AutogradContext;
using torch::autograd::variable_list;

// Planes [begin, end) of src (n, h, w) into dst: a vertical pass into tmp, then a horizontal
// one. Inner loops run along rows, so they vectorize.
template <typename T>
void Planes(const T* src,
            T* dst,
            const std::vector<T>& f,
            int64_t h,
            int64_t w,
            int64_t begin,
            int64_t end) {
  const int64_t k = static_cast<int64_t>(f.size()), r = k / 2;
  std::vector<T> tmp(h * w);
  for (int64_t p = begin; p < end; ++p) {
    const T* in = src + p * h * w;
    T* out = dst + p * h * w;
    for (int64_t y = 0; y < h; ++y) {
      T* __restrict__ row = tmp.data() + y * w;
      for (int64_t x = 0; x < w; ++x) row[x] = 0;
      for (int64_t i = 0; i < k; ++i) {
        const int64_t sy = y + i - r;
        if (sy < 0 || sy >= h) continue;
        const T fi = f[i];
        const T* __restrict__ s = in + sy * w;
        for (int64_t x = 0; x < w; ++x) row[x] += fi * s[x];
      }
    }
    for (int64_t y = 0; y < h; ++y) {
      const T* __restrict__ s = tmp.data() + y * w;
      T* __restrict__ o = out + y * w;
      for (int64_t x = 0; x < w; ++x) o[x] = 0;
      for (int64_t j = 0; j < k; ++j) {
        const int64_t shift = j - r;  // o[x] += f[j] s[x + shift] for 0 <= x + shift < w
        const int64_t x0 = shift < 0 ? -shift : 0, x1 = shift > 0 ? w - shift : w;
        const T fj = f[j];
        for (int64_t x = x0; x < x1; ++x) o[x] += fj * s[x + shift];
      }
    }
  }
}

at::Tensor Apply(const at::Tensor& t, const at::Tensor& factor) {
  const auto src = t.contiguous();
  auto dst = at::empty_like(src);
  const int64_t h = t.size(-2), w = t.size(-1), n = h * w > 0 ? t.numel() / (h * w) : 0;
  const auto run = [&](auto tag) {
    using T = decltype(tag);
    const auto fc = factor.to(t.scalar_type()).contiguous();
    const std::vector<T> f(fc.data_ptr<T>(), fc.data_ptr<T>() + fc.numel());
    at::parallel_for(0, n, 1, [&](int64_t begin, int64_t end) {
      Planes<T>(src.data_ptr<T>(), dst.data_ptr<T>(), f, h, w, begin, end);
    });
  };
  if (t.scalar_type() == at::kDouble) {
    run(double{});
  } else {
    run(float{});
  }
  return dst;
}

class WindowSumFunction : public torch::autograd::Function<WindowSumFunction> {
 public:
  static at::Tensor forward(AutogradContext* ctx, const at::Tensor& t, const at::Tensor& factor) {
    ctx->save_for_backward({factor});
    return Apply(t, factor);
  }
  static variable_list backward(AutogradContext* ctx, variable_list grad_outputs) {
    const auto factor = ctx->get_saved_variables()[0];
    const auto& g = grad_outputs[0];
    if (!g.defined()) return {at::Tensor(), at::Tensor()};
    return {Apply(g, factor.flip({0})), at::Tensor()};
  }
};

// The reference: two single-channel conv2d passes, channels folded into the batch.
at::Tensor WindowConv(const at::Tensor& t, const at::Tensor& factor) {
  const int64_t k = factor.size(0);
  const auto f = factor.to(t.scalar_type());
  const std::vector<int64_t> ones = {1, 1}, pad_y = {k / 2, 0}, pad_x = {0, k / 2};
  const at::Tensor no_bias;
  const auto flat = t.reshape({-1, 1, t.size(-2), t.size(-1)});
  const auto y = at::conv2d(flat, f.view({1, 1, k, 1}), no_bias, ones, pad_y);
  return at::conv2d(y, f.view({1, 1, 1, k}), no_bias, ones, pad_x).view(t.sizes());
}

}  // namespace

at::Tensor WindowSum(const at::Tensor& t, const at::Tensor& factor) {
  CheckArg(t.dim() >= 2, "WindowSum: t must have at least 2 dimensions");
  CheckArg(factor.dim() == 1 && factor.size(0) % 2 == 1 && !factor.requires_grad(),
           "WindowSum: factor must be (k,) with k odd and need no gradient");
  const auto type = t.scalar_type();
  if (!t.device().is_cpu() || (type != at::kFloat && type != at::kDouble)) {
    return WindowConv(t, factor);
  }
  return WindowSumFunction::apply(t, factor.detach());
}

}  // namespace m3vs::loss
