#include "m3vs/loss/pixel_sampler.h"

#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <c10/core/GradMode.h>
#include <torch/csrc/autograd/custom_function.h>

#include <cmath>
#include <vector>

#include "m3vs/util/errors.h"
#include "m3vs/util/tensor_checks.h"

namespace m3vs::loss {
namespace {

using torch::autograd::AutogradContext;
using torch::autograd::variable_list;

// The 4 bilinear taps of (x, y) on a (hs, ws) map, grid_sample's (align_corners = true, zeros
// outside): corner k = (x0 + (k & 1), y0 + (k >> 1)), offset in pixels or -1 outside.
template <typename T>
struct Taps {
  int64_t at[4];
  T wx, wy;  // fractional parts: corner weights are (1 - wx or wx) * (1 - wy or wy)

  Taps(T x, T y, int64_t hs, int64_t ws) {
    if (!std::isfinite(x) || !std::isfinite(y)) {  // no sample: every corner outside
      for (auto& a : at) a = -1;
      wx = wy = 0;
      return;
    }
    const T fx = std::floor(x), fy = std::floor(y);
    wx = x - fx;
    wy = y - fy;
    const int64_t x0 = static_cast<int64_t>(fx), y0 = static_cast<int64_t>(fy);
    for (int k = 0; k < 4; ++k) {
      const int64_t cx = x0 + (k & 1), cy = y0 + (k >> 1);
      at[k] = (cx >= 0 && cx < ws && cy >= 0 && cy < hs) ? cy * ws + cx : -1;
    }
  }
  T Weight(int k) const { return ((k & 1) ? wx : 1 - wx) * ((k >> 1) ? wy : 1 - wy); }
};

// src (B, hs, ws, C) channels-last, x and y (B, n) -> out (B, n, C).
template <typename T>
void Forward(const at::Tensor& src, const at::Tensor& x, const at::Tensor& y, at::Tensor& out) {
  const int64_t b = src.size(0), hs = src.size(1), ws = src.size(2), c = src.size(3), n = x.size(1);
  const T* s = src.data_ptr<T>();
  const T* px = x.data_ptr<T>();
  const T* py = y.data_ptr<T>();
  T* o = out.data_ptr<T>();
  at::parallel_for(0, b * n, 256, [&](int64_t begin, int64_t end) {
    for (int64_t i = begin; i < end; ++i) {
      const Taps<T> t(px[i], py[i], hs, ws);
      T* __restrict__ dst = o + i * c;
      for (int64_t ch = 0; ch < c; ++ch) dst[ch] = 0;
      const T* plane = s + (i / n) * hs * ws * c;
      for (int k = 0; k < 4; ++k) {
        if (t.at[k] < 0) continue;
        const T w = t.Weight(k);
        const T* __restrict__ v = plane + t.at[k] * c;
        for (int64_t ch = 0; ch < c; ++ch) dst[ch] += w * v[ch];
      }
    }
  });
}

// d out / d x = (1 - wy)(v01 - v00) + wy (v11 - v10), d out / d y likewise, each dotted with
// the upstream gradient over the channels. go (B, n, C) -> gx, gy (B, n).
template <typename T>
void Backward(const at::Tensor& src,
              const at::Tensor& x,
              const at::Tensor& y,
              const at::Tensor& go,
              at::Tensor& gx,
              at::Tensor& gy) {
  const int64_t b = src.size(0), hs = src.size(1), ws = src.size(2), c = src.size(3), n = x.size(1);
  const T* s = src.data_ptr<T>();
  const T* px = x.data_ptr<T>();
  const T* py = y.data_ptr<T>();
  const T* g = go.data_ptr<T>();
  T* ogx = gx.data_ptr<T>();
  T* ogy = gy.data_ptr<T>();
  at::parallel_for(0, b * n, 256, [&](int64_t begin, int64_t end) {
    std::vector<T> zero(c, T(0));
    for (int64_t i = begin; i < end; ++i) {
      const Taps<T> t(px[i], py[i], hs, ws);
      const T* plane = s + (i / n) * hs * ws * c;
      const T* v[4];
      for (int k = 0; k < 4; ++k) v[k] = t.at[k] < 0 ? zero.data() : plane + t.at[k] * c;
      const T* __restrict__ gi = g + i * c;
      T dx = 0, dy = 0;
      for (int64_t ch = 0; ch < c; ++ch) {
        const T top = v[1][ch] - v[0][ch], bottom = v[3][ch] - v[2][ch];
        const T left = v[2][ch] - v[0][ch], right = v[3][ch] - v[1][ch];
        dx += gi[ch] * ((1 - t.wy) * top + t.wy * bottom);
        dy += gi[ch] * ((1 - t.wx) * left + t.wx * right);
      }
      ogx[i] = dx;
      ogy[i] = dy;
    }
  });
}

// (B, C, h, w) <-> (B, h * w, C) channels-last.
at::Tensor ToChannelsLast(const at::Tensor& t) {
  return t.permute({0, 2, 3, 1}).contiguous().view({t.size(0), -1, t.size(1)});
}

class PixelSampleFunction : public torch::autograd::Function<PixelSampleFunction> {
 public:
  // src (B, hs, ws, C) channels-last without grad; x, y (B, h, w).
  static at::Tensor forward(AutogradContext* ctx,
                            const at::Tensor& src,
                            const at::Tensor& x,
                            const at::Tensor& y) {
    const int64_t b = x.size(0), h = x.size(1), w = x.size(2);
    auto xf = x.reshape({b, h * w}).contiguous(), yf = y.reshape({b, h * w}).contiguous();
    auto out = at::empty({b, h * w, src.size(3)}, src.options());
    if (src.scalar_type() == at::kDouble) {
      Forward<double>(src, xf, yf, out);
    } else {
      Forward<float>(src, xf, yf, out);
    }
    ctx->save_for_backward({src, xf, yf});
    return out.view({b, h, w, src.size(3)}).permute({0, 3, 1, 2}).contiguous();
  }

  static variable_list backward(AutogradContext* ctx, variable_list grad_outputs) {
    const auto saved = ctx->get_saved_variables();
    const auto &src = saved[0], &xf = saved[1], &yf = saved[2];
    const auto& grad = grad_outputs[0];
    if (!grad.defined()) return {at::Tensor(), at::Tensor(), at::Tensor()};
    const int64_t b = grad.size(0), h = grad.size(2), w = grad.size(3);
    auto go = ToChannelsLast(grad.to(src.scalar_type()));
    auto gx = at::empty_like(xf), gy = at::empty_like(yf);
    if (src.scalar_type() == at::kDouble) {
      Backward<double>(src, xf, yf, go, gx, gy);
    } else {
      Backward<float>(src, xf, yf, go, gx, gy);
    }
    return {at::Tensor(), gx.view({b, h, w}), gy.view({b, h, w})};
  }
};

}  // namespace

bool PixelSamplerSupports(const at::Tensor& source) {
  const auto t = source.scalar_type();
  return source.device().is_cpu() && (t == at::kFloat || t == at::kDouble) &&
         !(c10::GradMode::is_enabled() && source.requires_grad());
}

at::Tensor SampleAtPixelsCpu(const at::Tensor& source, const at::Tensor& x, const at::Tensor& y) {
  CheckShape(source, {kAnyDim, kAnyDim, kAnyDim, kAnyDim}, "source");
  CheckShape(x, {source.size(0), kAnyDim, kAnyDim}, "x");
  CheckShape(y, {source.size(0), x.size(1), x.size(2)}, "y");
  CheckArg(PixelSamplerSupports(source),
           "SampleAtPixelsCpu: needs a float32 or float64 CPU source that needs no gradient");
  const auto src = source.detach().permute({0, 2, 3, 1}).contiguous();  // (B, hs, ws, C)
  const auto t = source.scalar_type();
  return PixelSampleFunction::apply(src, x.to(t), y.to(t));
}

}  // namespace m3vs::loss
