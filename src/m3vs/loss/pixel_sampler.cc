#include "m3vs/loss/pixel_sampler.h"

#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <c10/core/GradMode.h>
#include <torch/csrc/autograd/custom_function.h>

#include <algorithm>
#include <cmath>
#include <type_traits>
#include <utility>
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

// What the backward passes read of one pixel: its four corner runs (a run of zeros outside) and
// weights.
template <typename T>
struct Corners {
  const T* v[4];
  T w[4];
  T wx, wy;

  Corners(const T* plane, const T* zero, T x, T y, int64_t hs, int64_t ws, int64_t c) {
    const Taps<T> t(x, y, hs, ws);
    for (int k = 0; k < 4; ++k) {
      v[k] = t.at[k] < 0 ? zero : plane + t.at[k] * c;
      w[k] = t.Weight(k);
    }
    wx = t.wx;
    wy = t.wy;
  }
  // The bilinear sample of channel ch, summed in Forward's order (bit for bit its value).
  T Sample(int64_t ch) const {
    T s = 0;
    for (int k = 0; k < 4; ++k) s += w[k] * v[k][ch];
    return s;
  }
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
      const Corners<T> t(s + (i / n) * hs * ws * c, zero.data(), px[i], py[i], hs, ws, c);
      const T* const* v = t.v;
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

// ---- The fused feature term (SampledPenaltySumCpu) ----

constexpr int64_t kLanes = 16;          // channels per step: fixed-trip loops GCC vectorizes
constexpr int64_t kBlockPixels = 2048;  // pixels per partial sum: the same order on any threads

template <typename T, Penalty P>
T PenaltyOf(T d) {
  const T a = std::abs(d);
  if constexpr (P == Penalty::kL1) {
    return a;
  } else {
    return a < 1 ? T(0.5) * d * d : a - T(0.5);
  }
}

// d penalty / d d: abs's sign (0 at 0), or d inside SmoothL1's quadratic part.
template <typename T, Penalty P>
T PenaltySlope(T d) {
  if constexpr (P == Penalty::kSmoothL1) {
    if (std::abs(d) < 1) return d;
  }
  return static_cast<T>((d > 0) - (d < 0));
}

struct PenaltyProblem {
  at::Tensor ref, src, x, y, valid;  // (B * n, C), (B, hs, ws, C), (B * n), (B * n), bool or empty
  int64_t n, hs, ws, c;
};

// Sum and count over pixels [begin, end).
template <typename T, Penalty P, bool kRelease>
std::pair<double, double> PenaltyBlock(const PenaltyProblem& p, int64_t begin, int64_t end) {
  const T* ref = p.ref.data_ptr<T>();
  const T* src = p.src.data_ptr<T>();
  const T* px = p.x.data_ptr<T>();
  const T* py = p.y.data_ptr<T>();
  const bool* valid = kRelease ? nullptr : p.valid.data_ptr<bool>();
  const int64_t c = p.c, main = c - c % kLanes;
  const std::vector<T> zero(c, T(0));
  double sum = 0, count = 0;
  for (int64_t i = begin; i < end; ++i) {
    if (!kRelease && !valid[i]) continue;
    const Corners<T> q(src + (i / p.n) * p.hs * p.ws * c, zero.data(), px[i], py[i], p.hs, p.ws, c);
    const T* r = ref + i * c;
    T acc[kLanes] = {}, cnt[kLanes] = {};
    for (int64_t ch0 = 0; ch0 < main; ch0 += kLanes) {
      for (int64_t j = 0; j < kLanes; ++j) {
        const T s = q.Sample(ch0 + j);
        const T pen = PenaltyOf<T, P>(r[ch0 + j] - s);
        if constexpr (kRelease) {
          acc[j] += s > 0 ? pen : T(0);
          cnt[j] += s > 0 ? T(1) : T(0);
        } else {
          acc[j] += pen;
        }
      }
    }
    for (int64_t ch = main; ch < c; ++ch) {
      const T s = q.Sample(ch);
      const T pen = PenaltyOf<T, P>(r[ch] - s);
      if (!kRelease || s > 0) acc[0] += pen, cnt[0] += 1;
    }
    T a = 0, m = 0;
    for (int64_t j = 0; j < kLanes; ++j) a += acc[j], m += cnt[j];
    sum += a;
    count += kRelease ? m : static_cast<T>(c);
  }
  return {sum, count};
}

// gx, gy of pixels [begin, end) for d loss / d sum = g.
template <typename T, Penalty P, bool kRelease>
void PenaltyGradBlock(const PenaltyProblem& p, T g, int64_t begin, int64_t end, T* gx, T* gy) {
  const T* ref = p.ref.data_ptr<T>();
  const T* src = p.src.data_ptr<T>();
  const T* px = p.x.data_ptr<T>();
  const T* py = p.y.data_ptr<T>();
  const bool* valid = kRelease ? nullptr : p.valid.data_ptr<bool>();
  const int64_t c = p.c;
  const std::vector<T> zero(c, T(0));
  for (int64_t i = begin; i < end; ++i) {
    gx[i] = gy[i] = 0;
    if (!kRelease && !valid[i]) continue;
    const Corners<T> q(src + (i / p.n) * p.hs * p.ws * c, zero.data(), px[i], py[i], p.hs, p.ws, c);
    const T* r = ref + i * c;
    const T *v0 = q.v[0], *v1 = q.v[1], *v2 = q.v[2], *v3 = q.v[3];
    T dx[kLanes] = {}, dy[kLanes] = {};
    const auto add = [&](int64_t ch, int64_t j) {
      const T s = q.Sample(ch);
      T slope = PenaltySlope<T, P>(r[ch] - s);
      if constexpr (kRelease) slope = s > 0 ? slope : T(0);
      const T top = v1[ch] - v0[ch], bottom = v3[ch] - v2[ch];
      const T left = v2[ch] - v0[ch], right = v3[ch] - v1[ch];
      dx[j] += slope * ((1 - q.wy) * top + q.wy * bottom);
      dy[j] += slope * ((1 - q.wx) * left + q.wx * right);
    };
    const int64_t main = c - c % kLanes;
    for (int64_t ch0 = 0; ch0 < main; ch0 += kLanes) {
      for (int64_t j = 0; j < kLanes; ++j) add(ch0 + j, j);
    }
    for (int64_t ch = main; ch < c; ++ch) add(ch, 0);
    T sx = 0, sy = 0;
    for (int64_t j = 0; j < kLanes; ++j) sx += dx[j], sy += dy[j];
    gx[i] = -g * sx;  // d (ref - s) / d s = -1
    gy[i] = -g * sy;
  }
}

// Calls f(T{}, PenaltyTag, ReleaseTag) with the problem's dtype, penalty and mask rule as types.
template <Penalty P>
using PenaltyTag = std::integral_constant<Penalty, P>;

template <typename F>
void Dispatch(at::ScalarType t, Penalty penalty, bool release, F&& f) {
  const auto with_t = [&](auto tag) {
    if (penalty == Penalty::kL1) {
      release ? f(tag, PenaltyTag<Penalty::kL1>{}, std::true_type{})
              : f(tag, PenaltyTag<Penalty::kL1>{}, std::false_type{});
    } else {
      release ? f(tag, PenaltyTag<Penalty::kSmoothL1>{}, std::true_type{})
              : f(tag, PenaltyTag<Penalty::kSmoothL1>{}, std::false_type{});
    }
  };
  if (t == at::kDouble) {
    with_t(double{});
  } else {
    with_t(float{});
  }
}

class SampledPenaltyFunction : public torch::autograd::Function<SampledPenaltyFunction> {
 public:
  // ref (B * n, C), src (B, hs, ws, C), x and y (B * n), valid (B * n) bool, or empty for the
  // release's rule (an undefined tensor cannot be an autograd input).
  static variable_list forward(AutogradContext* ctx,
                               const at::Tensor& ref,
                               const at::Tensor& src,
                               const at::Tensor& x,
                               const at::Tensor& y,
                               const at::Tensor& valid,
                               int64_t n,
                               int64_t penalty) {
    const PenaltyProblem p{ref, src, x, y, valid, n, src.size(1), src.size(2), src.size(3)};
    const bool release = valid.numel() != x.numel();
    const int64_t pixels = x.size(0), blocks = (pixels + kBlockPixels - 1) / kBlockPixels;
    std::vector<std::pair<double, double>> parts(blocks);
    Dispatch(ref.scalar_type(),
             static_cast<Penalty>(penalty),
             release,
             [&](auto tag, auto pen, auto rule) {
               using T = decltype(tag);
               at::parallel_for(0, blocks, 1, [&](int64_t b0, int64_t b1) {
                 for (int64_t b = b0; b < b1; ++b) {
                   parts[b] = PenaltyBlock<T, decltype(pen)::value, decltype(rule)::value>(
                       p, b * kBlockPixels, std::min(pixels, (b + 1) * kBlockPixels));
                 }
               });
             });
    double sum = 0, count = 0;
    for (const auto& [s, c] : parts) sum += s, count += c;
    ctx->save_for_backward({ref, src, x, y});
    ctx->saved_data["valid"] = valid;
    ctx->saved_data["n"] = n;
    ctx->saved_data["penalty"] = penalty;
    auto count_t = at::scalar_tensor(count, ref.options());
    ctx->mark_non_differentiable({count_t});
    return {at::scalar_tensor(sum, ref.options()), count_t};
  }

  static variable_list backward(AutogradContext* ctx, variable_list grad_outputs) {
    const auto& grad = grad_outputs[0];
    const variable_list none(7);
    if (!grad.defined()) return none;
    const auto saved = ctx->get_saved_variables();
    const auto valid = ctx->saved_data["valid"].toTensor();
    const auto penalty = static_cast<Penalty>(ctx->saved_data["penalty"].toInt());
    const PenaltyProblem p{saved[0],
                           saved[1],
                           saved[2],
                           saved[3],
                           valid,
                           ctx->saved_data["n"].toInt(),
                           saved[1].size(1),
                           saved[1].size(2),
                           saved[1].size(3)};
    auto gx = at::empty_like(p.x), gy = at::empty_like(p.y);
    const int64_t pixels = p.x.size(0);
    Dispatch(p.ref.scalar_type(),
             penalty,
             valid.numel() != p.x.numel(),
             [&](auto tag, auto pen, auto rule) {
               using T = decltype(tag);
               const T g = grad.item<T>();
               at::parallel_for(0, pixels, 256, [&](int64_t begin, int64_t end) {
                 PenaltyGradBlock<T, decltype(pen)::value, decltype(rule)::value>(
                     p, g, begin, end, gx.data_ptr<T>(), gy.data_ptr<T>());
               });
             });
    variable_list grads(7);
    grads[2] = gx;
    grads[3] = gy;
    return grads;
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

SampledPenaltySum SampledPenaltySumCpu(const at::Tensor& ref,
                                       const at::Tensor& source,
                                       const at::Tensor& x,
                                       const at::Tensor& y,
                                       const at::Tensor& valid,
                                       Penalty penalty) {
  CheckShape(ref, {kAnyDim, kAnyDim, kAnyDim, kAnyDim}, "ref");
  CheckShape(source, {ref.size(0), kAnyDim, kAnyDim, ref.size(3)}, "source");
  CheckShape(x, {ref.size(0), ref.size(1), ref.size(2)}, "x");
  CheckShape(y, {ref.size(0), ref.size(1), ref.size(2)}, "y");
  if (valid.defined()) {
    CheckShape(valid, {ref.size(0), ref.size(1), ref.size(2)}, "valid");
    CheckArg(valid.scalar_type() == at::kBool, "SampledPenaltySumCpu: valid must be bool");
  }
  CheckArg(PixelSamplerSupports(source) && PixelSamplerSupports(ref) &&
               ref.scalar_type() == source.scalar_type(),
           "SampledPenaltySumCpu: needs float32 or float64 CPU maps of one dtype that need no "
           "gradient");
  const auto t = source.scalar_type();
  const int64_t n = ref.size(1) * ref.size(2);
  const auto flat = [&](const at::Tensor& v) { return v.reshape({-1}).to(t).contiguous(); };
  auto out = SampledPenaltyFunction::apply(
      ref.detach().contiguous().view({-1, ref.size(3)}),
      source.detach().contiguous(),
      flat(x),
      flat(y),
      valid.defined() ? valid.detach().reshape({-1}).contiguous() : at::empty({0}, at::kBool),
      n,
      static_cast<int64_t>(penalty));
  return {out[0], out[1]};
}

}  // namespace m3vs::loss
