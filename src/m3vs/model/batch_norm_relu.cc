#include "m3vs/model/batch_norm_relu.h"

#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <c10/util/BFloat16.h>
#include <torch/csrc/autograd/custom_function.h>

#include <cmath>
#include <string>
#include <vector>

#include "m3vs/model/simd.h"
#include "m3vs/util/errors.h"

namespace m3vs::model {
namespace {

using torch::autograd::AutogradContext;
using torch::autograd::variable_list;

// Elements per statistics block: 16 KB of float32, so the block's second pass reads L1 or L2.
constexpr int64_t kBlock = 4096;

// x viewed as (B * C) planes of `inner` elements, each cut into `blocks` blocks of kBlock (the
// last one shorter); unit u is block u % blocks of plane u / blocks.
struct Layout {
  int64_t channels = 0, inner = 0, blocks = 0;
  int64_t Units(int64_t planes) const { return planes * blocks; }
  int64_t Start(int64_t u) const { return (u / blocks) * inner + (u % blocks) * kBlock; }
  int64_t Size(int64_t u) const {
    const int64_t b = u % blocks;
    return b + 1 < blocks ? kBlock : inner - b * kBlock;
  }
  int64_t Channel(int64_t u) const { return (u / blocks) % channels; }
};

// 16 values as two vectors, in an order of their own: every loop below is element-wise with
// per-block constants (or a sum), so any order does that a load and a store share. float32: the
// first 8 and the next 8. bfloat16: the even elements and the odd ones, a shift and a mask of
// 32-bit lanes (GCC's clones widen 8 x 16 bits to 32 in two halves and a shuffle, and narrow the
// same way: the bf16 passes ran at half the float32 ones' bytes per second).
M3VS_ALWAYS_INLINE void Load16(const float* p, V8f& a, V8f& b) {
  std::memcpy(&a, p, sizeof a);
  std::memcpy(&b, p + 8, sizeof b);
}
M3VS_ALWAYS_INLINE void Load16(const c10::BFloat16* p, V8f& a, V8f& b) {
  V8u u;
  std::memcpy(&u, static_cast<const void*>(p), sizeof u);
  const V8u even = u << 16, odd = u & 0xFFFF0000u;
  std::memcpy(&a, &even, sizeof a);
  std::memcpy(&b, &odd, sizeof b);
}
M3VS_ALWAYS_INLINE void Store16(float* p, const V8f& a, const V8f& b) {
  std::memcpy(p, &a, sizeof a);
  std::memcpy(p + 8, &b, sizeof b);
}
M3VS_ALWAYS_INLINE void Store16(c10::BFloat16* p, const V8f& a, const V8f& b) {
  V8u even, odd;
  RoundToBFloat16High<V8i>(a, even);
  RoundToBFloat16High<V8i>(b, odd);
  const V8u bits = (even >> 16) | odd;
  std::memcpy(static_cast<void*>(p), &bits, sizeof bits);
}
M3VS_ALWAYS_INLINE float Widen(float x) { return x; }
M3VS_ALWAYS_INLINE float Widen(c10::BFloat16 x) { return static_cast<float>(x); }
M3VS_ALWAYS_INLINE double Sum(const V8f& v) {
  double s = 0.0;
  for (int k = 0; k < 8; ++k) s += v[k];
  return s;
}

// The ReLU's mask: where x scale + shift > 0, or is NaN (which ATen's ReLU passes on). The forward
// and the backward evaluate this same expression, so they agree on every element. v's lanes
// outside the mask of pre become 0 (in place: a vector return outside the AVX clones would draw
// -Wpsabi).
M3VS_ALWAYS_INLINE void KeepActive(const V8f& pre, V8f& v) {
  const V8u mask = reinterpret_cast<V8u>((pre > 0) | (pre != pre));
  v = reinterpret_cast<V8f>(reinterpret_cast<V8u>(v) & mask);
}
M3VS_ALWAYS_INLINE bool Active(float pre) { return pre > 0 || pre != pre; }

// The block's mean and sum of squared deviations, two passes; the second about the first's float
// mean m, corrected by its own sum of deviations (sum (x - m)^2 - (sum (x - m))^2 / n).
template <typename T>
M3VS_ALWAYS_INLINE void Moments(const T* x, int64_t n, double& mean, double& m2) {
  const int64_t n16 = n - n % 16;
  V8f s0 = {}, s1 = {};
  for (int64_t i = 0; i < n16; i += 16) {
    V8f a, b;
    Load16(x + i, a, b);
    s0 += a;
    s1 += b;
  }
  double sum = Sum(s0 + s1);
  for (int64_t i = n16; i < n; ++i) sum += Widen(x[i]);
  const auto m = static_cast<float>(sum / static_cast<double>(n));
  V8f d0 = {}, d1 = {}, q0 = {}, q1 = {};
  for (int64_t i = 0; i < n16; i += 16) {
    V8f a, b;
    Load16(x + i, a, b);
    a -= m;
    b -= m;
    d0 += a;
    d1 += b;
    q0 += a * a;
    q1 += b * b;
  }
  double dev = Sum(d0 + d1), sq = Sum(q0 + q1);
  for (int64_t i = n16; i < n; ++i) {
    const double a = Widen(x[i]) - m;
    dev += a;
    sq += a * a;
  }
  mean = m + dev / static_cast<double>(n);
  m2 = sq - dev * dev / static_cast<double>(n);
}

template <typename T, bool kRelu>
M3VS_ALWAYS_INLINE void Normalise(const T* x, int64_t n, float scale, float shift, T* y) {
  const int64_t n16 = n - n % 16;
  for (int64_t i = 0; i < n16; i += 16) {
    V8f a, b;
    Load16(x + i, a, b);
    a = a * scale + shift;
    b = b * scale + shift;
    if constexpr (kRelu) {
      KeepActive(a, a);
      KeepActive(b, b);
    }
    Store16(y + i, a, b);
  }
  for (int64_t i = n16; i < n; ++i) {
    const float v = Widen(x[i]) * scale + shift;
    y[i] = static_cast<T>(kRelu && !Active(v) ? 0.0f : v);
  }
}

// sum g' and sum g' (x - mean) over the block, g' the upstream gradient through the ReLU.
template <typename T, bool kRelu>
M3VS_ALWAYS_INLINE void GradSums(const T* x,
                                 const T* g,
                                 int64_t n,
                                 float scale,
                                 float shift,
                                 float mean,
                                 double& sum_g,
                                 double& sum_gx) {
  const int64_t n16 = n - n % 16;
  V8f sg = {}, sgx = {};
  for (int64_t i = 0; i < n16; i += 16) {
    V8f xa, xb, ga, gb;
    Load16(x + i, xa, xb);
    Load16(g + i, ga, gb);
    if constexpr (kRelu) {
      KeepActive(xa * scale + shift, ga);
      KeepActive(xb * scale + shift, gb);
    }
    sg += ga + gb;
    sgx += ga * (xa - mean) + gb * (xb - mean);
  }
  sum_g = Sum(sg);
  sum_gx = Sum(sgx);
  for (int64_t i = n16; i < n; ++i) {
    const float v = Widen(x[i]);
    const float gv = kRelu && !Active(v * scale + shift) ? 0.0f : Widen(g[i]);
    sum_g += gv;
    sum_gx += static_cast<double>(gv) * (v - mean);
  }
}

// dx = g' scale + x k1 + k0 (the per-channel constants fold the mean terms of BatchNorm's
// backward).
template <typename T, bool kRelu>
M3VS_ALWAYS_INLINE void InputGrad(
    const T* x, const T* g, int64_t n, float scale, float shift, float k1, float k0, T* dx) {
  const int64_t n16 = n - n % 16;
  for (int64_t i = 0; i < n16; i += 16) {
    V8f xa, xb, ga, gb;
    Load16(x + i, xa, xb);
    Load16(g + i, ga, gb);
    if constexpr (kRelu) {
      KeepActive(xa * scale + shift, ga);
      KeepActive(xb * scale + shift, gb);
    }
    Store16(dx + i, ga * scale + (xa * k1 + k0), gb * scale + (xb * k1 + k0));
  }
  for (int64_t i = n16; i < n; ++i) {
    const float v = Widen(x[i]);
    const float gv = kRelu && !Active(v * scale + shift) ? 0.0f : Widen(g[i]);
    dx[i] = static_cast<T>(gv * scale + (v * k1 + k0));
  }
}

// The four passes over units [u0, u1), as ISA clones; T picked by `bf16`. The per-channel
// constants (scale, shift, ...) come as float arrays of C.
template <typename T>
const T* As(const void* p) {
  return static_cast<const T*>(p);
}

M3VS_VECTOR_CLONES void MomentsUnits(
    const void* x, bool bf16, Layout l, int64_t u0, int64_t u1, double* mean, double* m2) {
  for (int64_t u = u0; u < u1; ++u) {
    const int64_t at = l.Start(u), n = l.Size(u);
    if (bf16) {
      Moments(As<c10::BFloat16>(x) + at, n, mean[u], m2[u]);
    } else {
      Moments(As<float>(x) + at, n, mean[u], m2[u]);
    }
  }
}

template <typename T>
M3VS_ALWAYS_INLINE void NormaliseUnits(const void* x,
                                       bool relu,
                                       Layout l,
                                       int64_t u0,
                                       int64_t u1,
                                       const float* scale,
                                       const float* shift,
                                       void* y) {
  for (int64_t u = u0; u < u1; ++u) {
    const int64_t at = l.Start(u), n = l.Size(u), c = l.Channel(u);
    T* out = static_cast<T*>(y) + at;
    if (relu) {
      Normalise<T, true>(As<T>(x) + at, n, scale[c], shift[c], out);
    } else {
      Normalise<T, false>(As<T>(x) + at, n, scale[c], shift[c], out);
    }
  }
}

M3VS_VECTOR_CLONES void NormaliseUnits(const void* x,
                                       bool bf16,
                                       bool relu,
                                       Layout l,
                                       int64_t u0,
                                       int64_t u1,
                                       const float* scale,
                                       const float* shift,
                                       void* y) {
  if (bf16) {
    NormaliseUnits<c10::BFloat16>(x, relu, l, u0, u1, scale, shift, y);
  } else {
    NormaliseUnits<float>(x, relu, l, u0, u1, scale, shift, y);
  }
}

// Per-channel constants of the backward, float arrays of C: scale, shift, mean (GradSums) or
// scale, shift, k1, k0 (InputGrad).
struct Constants {
  const float *scale, *shift, *a, *b;
};

template <typename T>
M3VS_ALWAYS_INLINE void GradUnits(const void* x,
                                  const void* g,
                                  bool relu,
                                  Layout l,
                                  int64_t u0,
                                  int64_t u1,
                                  const Constants& k,
                                  double* sum_g,
                                  double* sum_gx,
                                  void* dx) {
  for (int64_t u = u0; u < u1; ++u) {
    const int64_t at = l.Start(u), n = l.Size(u), c = l.Channel(u);
    const T *xs = As<T>(x) + at, *gs = As<T>(g) + at;
    if (dx == nullptr && relu) {
      GradSums<T, true>(xs, gs, n, k.scale[c], k.shift[c], k.a[c], sum_g[u], sum_gx[u]);
    } else if (dx == nullptr) {
      GradSums<T, false>(xs, gs, n, k.scale[c], k.shift[c], k.a[c], sum_g[u], sum_gx[u]);
    } else if (relu) {
      InputGrad<T, true>(
          xs, gs, n, k.scale[c], k.shift[c], k.a[c], k.b[c], static_cast<T*>(dx) + at);
    } else {
      InputGrad<T, false>(
          xs, gs, n, k.scale[c], k.shift[c], k.a[c], k.b[c], static_cast<T*>(dx) + at);
    }
  }
}

// dx == nullptr: GradSums into sum_g, sum_gx; otherwise InputGrad into dx.
M3VS_VECTOR_CLONES void GradUnits(const void* x,
                                  const void* g,
                                  bool bf16,
                                  bool relu,
                                  Layout l,
                                  int64_t u0,
                                  int64_t u1,
                                  const Constants& k,
                                  double* sum_g,
                                  double* sum_gx,
                                  void* dx) {
  if (bf16) {
    GradUnits<c10::BFloat16>(x, g, relu, l, u0, u1, k, sum_g, sum_gx, dx);
  } else {
    GradUnits<float>(x, g, relu, l, u0, u1, k, sum_g, sum_gx, dx);
  }
}

Layout LayoutOf(const at::Tensor& x) {
  Layout l;
  l.channels = x.size(1);
  l.inner = x.numel() / (x.size(0) * x.size(1));
  l.blocks = std::max<int64_t>(1, (l.inner + kBlock - 1) / kBlock);
  return l;
}

// Units per parallel task: about 64 K elements.
constexpr int64_t kGrain = 16;

class BatchNormReluFunction : public torch::autograd::Function<BatchNormReluFunction> {
 public:
  static at::Tensor forward(AutogradContext* ctx,
                            const at::Tensor& x_in,
                            const at::Tensor& weight,
                            const at::Tensor& bias,
                            const at::Tensor& running_mean,
                            const at::Tensor& running_var,
                            double momentum,
                            double eps,
                            bool relu) {
    const auto x = x_in.contiguous();
    const Layout l = LayoutOf(x);
    const int64_t planes = x.size(0) * l.channels, units = l.Units(planes), c = l.channels;
    const bool bf16 = x.scalar_type() == at::kBFloat16;
    std::vector<double> block_mean(units), block_m2(units);
    at::parallel_for(0, units, kGrain, [&](int64_t u0, int64_t u1) {
      MomentsUnits(x.data_ptr(), bf16, l, u0, u1, block_mean.data(), block_m2.data());
    });
    // Chan et al.'s pairwise update over the channel's blocks, in double.
    auto consts = at::empty({4, c}, x.options().dtype(at::kFloat));  // scale, shift, mean, invstd
    auto acc = consts.accessor<float, 2>();
    auto rm = running_mean.accessor<float, 1>(), rv = running_var.accessor<float, 1>();
    const auto w = weight.contiguous(), b = bias.contiguous();
    const float *wp = w.data_ptr<float>(), *bp = b.data_ptr<float>();
    for (int64_t ch = 0; ch < c; ++ch) {
      double n = 0.0, mean = 0.0, m2 = 0.0;
      for (int64_t p = ch; p < planes; p += c) {
        for (int64_t k = 0; k < l.blocks; ++k) {
          const int64_t u = p * l.blocks + k;
          const auto nb = static_cast<double>(l.Size(u));
          const double delta = block_mean[u] - mean, total = n + nb;
          mean += delta * nb / total;
          m2 += block_m2[u] + delta * delta * n * nb / total;
          n = total;
        }
      }
      const double var = std::max(0.0, m2 / n), invstd = 1.0 / std::sqrt(var + eps);
      const double scale = wp[ch] * invstd;
      acc[0][ch] = static_cast<float>(scale);
      acc[1][ch] = static_cast<float>(bp[ch] - mean * scale);
      acc[2][ch] = static_cast<float>(mean);
      acc[3][ch] = static_cast<float>(invstd);
      // From the float32 statistics, in double: with momentum 1 a caller gets them as they are
      // and can apply this same update itself (BatchNormPerView, view after view).
      const auto mean_f = static_cast<float>(mean), var_f = static_cast<float>(m2 / (n - 1.0));
      rm[ch] = static_cast<float>(double(rm[ch]) * (1.0 - momentum) + double(mean_f) * momentum);
      rv[ch] = static_cast<float>(double(rv[ch]) * (1.0 - momentum) + double(var_f) * momentum);
    }
    auto y = at::empty_like(x);
    const float *scale = acc[0].data(), *shift = acc[1].data();
    at::parallel_for(0, units, kGrain, [&](int64_t u0, int64_t u1) {
      NormaliseUnits(x.data_ptr(), bf16, relu, l, u0, u1, scale, shift, y.data_ptr());
    });
    ctx->save_for_backward({x, consts});
    ctx->saved_data["relu"] = relu;
    return y;
  }

  static variable_list backward(AutogradContext* ctx, variable_list grad_outputs) {
    const auto saved = ctx->get_saved_variables();
    const auto &x = saved[0], &consts = saved[1];
    const bool relu = ctx->saved_data["relu"].toBool();
    variable_list grads(8);
    if (!grad_outputs[0].defined()) return grads;
    const auto g = grad_outputs[0].to(x.scalar_type()).contiguous();
    const Layout l = LayoutOf(x);
    const int64_t c = l.channels, planes = x.size(0) * c, units = l.Units(planes);
    const bool bf16 = x.scalar_type() == at::kBFloat16;
    auto acc = consts.accessor<float, 2>();
    std::vector<double> block_g(units), block_gx(units);
    Constants k{acc[0].data(), acc[1].data(), acc[2].data(), nullptr};
    at::parallel_for(0, units, kGrain, [&](int64_t u0, int64_t u1) {
      GradUnits(x.data_ptr(),
                g.data_ptr(),
                bf16,
                relu,
                l,
                u0,
                u1,
                k,
                block_g.data(),
                block_gx.data(),
                nullptr);
    });
    const auto count = static_cast<double>(x.numel() / c);
    auto dweight = at::empty({c}, consts.options()), dbias = at::empty({c}, consts.options());
    auto k1 = at::empty({c}, consts.options()), k0 = at::empty({c}, consts.options());
    for (int64_t ch = 0; ch < c; ++ch) {
      double sg = 0.0, sgx = 0.0;
      for (int64_t p = ch; p < planes; p += c) {
        for (int64_t b = 0; b < l.blocks; ++b) {
          sg += block_g[p * l.blocks + b];
          sgx += block_gx[p * l.blocks + b];
        }
      }
      const double scale = acc[0][ch], mean = acc[2][ch], invstd = acc[3][ch];
      dweight.data_ptr<float>()[ch] = static_cast<float>(sgx * invstd);
      dbias.data_ptr<float>()[ch] = static_cast<float>(sg);
      // dx = scale (g' - sg / N - (x - mean) invstd^2 sgx / N)
      const double a = -scale * invstd * invstd * sgx / count;
      k1.data_ptr<float>()[ch] = static_cast<float>(a);
      k0.data_ptr<float>()[ch] = static_cast<float>(-scale * sg / count - a * mean);
    }
    if (ctx->needs_input_grad(0)) {
      auto dx = at::empty_like(x);
      Constants kx{acc[0].data(), acc[1].data(), k1.data_ptr<float>(), k0.data_ptr<float>()};
      at::parallel_for(0, units, kGrain, [&](int64_t u0, int64_t u1) {
        GradUnits(
            x.data_ptr(), g.data_ptr(), bf16, relu, l, u0, u1, kx, nullptr, nullptr, dx.data_ptr());
      });
      grads[0] = dx;
    }
    if (ctx->needs_input_grad(1)) grads[1] = dweight;
    if (ctx->needs_input_grad(2)) grads[2] = dbias;
    return grads;
  }
};

bool IsCpuFloatVector(const at::Tensor& t, int64_t size) {
  return t.defined() && t.device().is_cpu() && t.scalar_type() == at::kFloat && t.dim() == 1 &&
         t.size(0) == size;
}

}  // namespace

bool BatchNormReluApplies(const at::Tensor& x,
                          const at::Tensor& weight,
                          const at::Tensor& bias,
                          const at::Tensor& running_mean,
                          const at::Tensor& running_var) {
  if (!x.defined() || !x.device().is_cpu() || x.dim() < 2 || x.size(0) < 1 || x.size(1) < 1) {
    return false;
  }
  if (x.scalar_type() != at::kFloat && x.scalar_type() != at::kBFloat16) return false;
  const int64_t c = x.size(1);
  if (x.numel() / c < 2) return false;  // ATen's "more than 1 value per channel" error
  return IsCpuFloatVector(weight, c) && IsCpuFloatVector(bias, c) &&
         IsCpuFloatVector(running_mean, c) && IsCpuFloatVector(running_var, c) &&
         running_mean.is_contiguous() && running_var.is_contiguous();
}

at::Tensor BatchNormReluTraining(const at::Tensor& x,
                                 const at::Tensor& weight,
                                 const at::Tensor& bias,
                                 const at::Tensor& running_mean,
                                 const at::Tensor& running_var,
                                 double momentum,
                                 double eps,
                                 bool relu) {
  CheckArg(BatchNormReluApplies(x, weight, bias, running_mean, running_var),
           "BatchNormReluTraining: x (B, C, *) float32 or bfloat16 on the CPU with more than one "
           "value per channel, and float32 (C) weight, bias and running statistics");
  CheckArg(eps > 0.0 && momentum >= 0.0 && momentum <= 1.0,
           "BatchNormReluTraining: eps > 0 and momentum in [0, 1]");
  return BatchNormReluFunction::apply(
      x, weight, bias, running_mean, running_var, momentum, eps, relu);
}

}  // namespace m3vs::model
