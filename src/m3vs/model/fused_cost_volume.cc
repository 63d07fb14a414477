#include "m3vs/model/fused_cost_volume.h"

#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <c10/core/GradMode.h>
#include <torch/csrc/autograd/custom_function.h>
#include <torch/csrc/autograd/grad_mode.h>

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "m3vs/geometry/camera.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/tensor_checks.h"

// The build targets generic x86-64; the channel loops get AVX2 / AVX-512 clones picked at load
// time (ifunc). Each clone inlines the templated body, so it is compiled for that ISA.
#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#define M3VS_VECTOR_CLONES __attribute__((target_clones("avx512f", "avx2", "default")))
#define M3VS_ALWAYS_INLINE inline __attribute__((always_inline))
#else
#define M3VS_VECTOR_CLONES
#define M3VS_ALWAYS_INLINE inline
#endif

namespace m3vs::model {
namespace {

using torch::autograd::AutogradContext;
using torch::autograd::variable_list;

// Sizes of one call. Features live channels-last, (B, V, Hf, Wf, C) flat, followed by one zero
// row of C values (the "sink") that taps outside the source point at.
struct Dims {
  int64_t b, v, c, hs, ws, d, h, w, x0, y0;
  int64_t Plane() const { return hs * ws * c; }
  int64_t Sink() const { return b * v * Plane(); }
  int64_t Rows() const { return b * d * h; }
};

// One source view's taps for one reference row. The j-th pixel with any tap inside the source is
// column xs[j]; tap k reads C channels at off[4j + k] (the sink when outside) with weight wt[4j +
// k].
template <typename T>
struct RowTaps {
  std::vector<int32_t> xs;
  std::vector<int64_t> off;
  std::vector<T> wt;
  int64_t n = 0;
  explicit RowTaps(int64_t w) : xs(w), off(4 * w), wt(4 * w) {}
};

// Projects reference row `ref_y` (columns x0 .. x0 + w - 1) at `depth` into one source view.
// hom = K_s R K_r^-1 (row-major 3x3) then K_s t, as HomographyWarp; all in double. Bilinear taps
// and weights follow grid_sample (align_corners = true, zero padding): a corner contributes only
// if it lies inside the map.
template <typename T>
void ProjectRow(const double* hom,
                double depth,
                int64_t ref_y,
                const Dims& s,
                int64_t plane,
                RowTaps<T>& taps) {
  const double* r = hom;
  const double* t = hom + 9;
  const double y = static_cast<double>(ref_y);
  const int64_t row_step = s.ws * s.c, sink = s.Sink();
  int64_t n = 0;
  for (int64_t x = 0; x < s.w; ++x) {
    const double px = static_cast<double>(s.x0 + x);
    const double p0 = (r[0] * px + r[1] * y + r[2]) * depth + t[0];
    const double p1 = (r[3] * px + r[4] * y + r[5]) * depth + t[1];
    const double p2 = (r[6] * px + r[7] * y + r[8]) * depth + t[2];
    if (!(p2 > geometry::kMinDepth)) continue;  // behind the source camera (or NaN): 0
    const double sx = p0 / p2, sy = p1 / p2;
    // No corner inside (also rejects NaN and values too large for an integer).
    if (!(sx > -1.0 && sx < static_cast<double>(s.ws) && sy > -1.0 &&
          sy < static_cast<double>(s.hs))) {
      continue;
    }
    const double fx = std::floor(sx), fy = std::floor(sy);
    const int64_t ix = static_cast<int64_t>(fx), iy = static_cast<int64_t>(fy);
    const double ax = sx - fx, ay = sy - fy;                  // ATen: ix - ix_nw
    const double bx = (fx + 1.0) - sx, by = (fy + 1.0) - sy;  // ATen: ix_se - ix
    const bool x0_in = ix >= 0, x1_in = ix + 1 < s.ws, y0_in = iy >= 0, y1_in = iy + 1 < s.hs;
    const int64_t nw = plane + iy * row_step + ix * s.c;
    int64_t* o = &taps.off[4 * n];
    T* wt = &taps.wt[4 * n];
    o[0] = x0_in && y0_in ? nw : sink;
    o[1] = x1_in && y0_in ? nw + s.c : sink;
    o[2] = x0_in && y1_in ? nw + row_step : sink;
    o[3] = x1_in && y1_in ? nw + row_step + s.c : sink;
    wt[0] = static_cast<T>(bx * by);
    wt[1] = static_cast<T>(ax * by);
    wt[2] = static_cast<T>(bx * ay);
    wt[3] = static_cast<T>(ax * ay);
    taps.xs[n++] = static_cast<int32_t>(x);
  }
  taps.n = n;
}

// The hot loops: contiguous over the C channels of a tap, so they vectorise.
// out[x] = sum_k wt_k * tap_k (row (w, C)); accumulate=true adds it to sum and its square to sq.
template <typename T, bool kAccumulate>
M3VS_ALWAYS_INLINE void SampleImpl(const T* base,
                                   const int64_t* off,
                                   const T* wt,
                                   const int32_t* xs,
                                   int64_t n,
                                   int64_t c,
                                   T* out,
                                   T* sq) {
  for (int64_t j = 0; j < n; ++j) {
    const T* __restrict__ p0 = base + off[4 * j];
    const T* __restrict__ p1 = base + off[4 * j + 1];
    const T* __restrict__ p2 = base + off[4 * j + 2];
    const T* __restrict__ p3 = base + off[4 * j + 3];
    const T w0 = wt[4 * j], w1 = wt[4 * j + 1], w2 = wt[4 * j + 2], w3 = wt[4 * j + 3];
    T* __restrict__ o = out + xs[j] * c;
    T* __restrict__ q = sq + xs[j] * c;
    for (int64_t i = 0; i < c; ++i) {
      const T v = w0 * p0[i] + w1 * p1[i] + w2 * p2[i] + w3 * p3[i];
      if (kAccumulate) {
        o[i] += v;
        q[i] += v * v;
      } else {
        o[i] = v;
      }
    }
  }
}

// grad tap_k += wt_k * coef[x] for every pixel (sequential: pixels share taps).
template <typename T>
M3VS_ALWAYS_INLINE void ScatterImpl(T* base,
                                    const int64_t* off,
                                    const T* wt,
                                    const int32_t* xs,
                                    int64_t n,
                                    int64_t c,
                                    const T* coef) {
  for (int64_t j = 0; j < n; ++j) {
    const T* __restrict__ g = coef + xs[j] * c;
    for (int k = 0; k < 4; ++k) {
      T* __restrict__ dst = base + off[4 * j + k];
      const T w = wt[4 * j + k];
      for (int64_t i = 0; i < c; ++i) dst[i] += w * g[i];
    }
  }
}

#define M3VS_DEFINE_KERNELS(T)                                 \
  M3VS_VECTOR_CLONES void SampleAccumulate(const T* base,      \
                                           const int64_t* off, \
                                           const T* wt,        \
                                           const int32_t* xs,  \
                                           int64_t n,          \
                                           int64_t c,          \
                                           T* sum,             \
                                           T* sq) {            \
    SampleImpl<T, true>(base, off, wt, xs, n, c, sum, sq);     \
  }                                                            \
  M3VS_VECTOR_CLONES void SampleRow(const T* base,             \
                                    const int64_t* off,        \
                                    const T* wt,               \
                                    const int32_t* xs,         \
                                    int64_t n,                 \
                                    int64_t c,                 \
                                    T* out) {                  \
    SampleImpl<T, false>(base, off, wt, xs, n, c, out, out);   \
  }                                                            \
  M3VS_VECTOR_CLONES void ScatterRow(T* base,                  \
                                     const int64_t* off,       \
                                     const T* wt,              \
                                     const int32_t* xs,        \
                                     int64_t n,                \
                                     int64_t c,                \
                                     const T* coef) {          \
    ScatterImpl<T>(base, off, wt, xs, n, c, coef);             \
  }
M3VS_DEFINE_KERNELS(float)
M3VS_DEFINE_KERNELS(double)
#undef M3VS_DEFINE_KERNELS

// T: compute type (float, double); OutT: output element type (T or c10::BFloat16).
template <typename T, typename OutT>
void ForwardRows(const T* feat, const double* hom, const double* depths, const Dims& s, OutT* out) {
  const T inv_v = static_cast<T>(1.0 / static_cast<double>(s.v));
  const int64_t n = s.w * s.c, channel_stride = s.d * s.h * s.w;
  at::parallel_for(0, s.Rows(), 1, [&](int64_t begin, int64_t end) {
    std::vector<T> sum(n), sq(n);  // this row's (w, C) sums over views
    RowTaps<T> taps(s.w);
    for (int64_t row = begin; row < end; ++row) {
      const int64_t y = row % s.h, d = (row / s.h) % s.d, b = row / (s.h * s.d);
      const T* ref = feat + b * s.v * s.Plane() + ((s.y0 + y) * s.ws + s.x0) * s.c;
      for (int64_t i = 0; i < n; ++i) {
        sum[i] = ref[i];
        sq[i] = ref[i] * ref[i];
      }
      for (int64_t v = 1; v < s.v; ++v) {
        ProjectRow(hom + (b * s.v + v) * 12,
                   depths[b * s.d + d],
                   s.y0 + y,
                   s,
                   (b * s.v + v) * s.Plane(),
                   taps);
        SampleAccumulate(feat,
                         taps.off.data(),
                         taps.wt.data(),
                         taps.xs.data(),
                         taps.n,
                         s.c,
                         sum.data(),
                         sq.data());
      }
      for (int64_t i = 0; i < n; ++i) {
        const T mean = sum[i] * inv_v;
        sq[i] = sq[i] * inv_v - mean * mean;
      }
      // (w, C) -> the C rows of w values of out[b, :, d, y, :].
      OutT* o = out + (b * s.c * s.d + d) * s.h * s.w + y * s.w;
      for (int64_t ch = 0; ch < s.c; ++ch) {
        for (int64_t x = 0; x < s.w; ++x) o[ch * channel_stride + x] = OutT(sq[x * s.c + ch]);
      }
    }
  });
}

// Gradient of the variance w.r.t. the channels-last features, into `bufs` = `chunks` zeroed
// buffers of Sink() + C values; chunk i owns a contiguous range of rows (no races, fixed order).
template <typename T>
void BackwardRows(const T* feat,
                  const double* hom,
                  const double* depths,
                  const Dims& s,
                  const T* grad_out,
                  T* bufs,
                  int64_t chunks) {
  const T inv_v = static_cast<T>(1.0 / static_cast<double>(s.v));
  const T two_inv_v = static_cast<T>(2.0 / static_cast<double>(s.v));
  const int64_t n = s.w * s.c, channel_stride = s.d * s.h * s.w, rows = s.Rows();
  const int64_t buf_size = s.Sink() + s.c;
  at::parallel_for(0, chunks, 1, [&](int64_t chunk_begin, int64_t chunk_end) {
    std::vector<T> vals((s.v - 1) * n), mean(n), g(n), coef(n);
    std::vector<RowTaps<T>> taps(s.v - 1, RowTaps<T>(s.w));
    for (int64_t chunk = chunk_begin; chunk < chunk_end; ++chunk) {
      T* grad = bufs + chunk * buf_size;
      for (int64_t row = rows * chunk / chunks; row < rows * (chunk + 1) / chunks; ++row) {
        const int64_t y = row % s.h, d = (row / s.h) % s.d, b = row / (s.h * s.d);
        const int64_t ref_off = b * s.v * s.Plane() + ((s.y0 + y) * s.ws + s.x0) * s.c;
        const T* ref = feat + ref_off;
        std::copy(ref, ref + n, mean.begin());
        for (int64_t v = 1; v < s.v; ++v) {
          T* val = vals.data() + (v - 1) * n;
          RowTaps<T>& t = taps[v - 1];
          ProjectRow(hom + (b * s.v + v) * 12,
                     depths[b * s.d + d],
                     s.y0 + y,
                     s,
                     (b * s.v + v) * s.Plane(),
                     t);
          std::fill(val, val + n, T(0));
          SampleRow(feat, t.off.data(), t.wt.data(), t.xs.data(), t.n, s.c, val);
          for (int64_t i = 0; i < n; ++i) mean[i] += val[i];
        }
        for (int64_t i = 0; i < n; ++i) mean[i] *= inv_v;
        // d var / d w_v = (2 / V)(w_v - mean), times the upstream gradient (gathered to (w, C)).
        const T* go = grad_out + (b * s.c * s.d + d) * s.h * s.w + y * s.w;
        for (int64_t ch = 0; ch < s.c; ++ch) {
          for (int64_t x = 0; x < s.w; ++x)
            g[x * s.c + ch] = go[ch * channel_stride + x] * two_inv_v;
        }
        T* grad_ref = grad + ref_off;
        for (int64_t i = 0; i < n; ++i) grad_ref[i] += g[i] * (ref[i] - mean[i]);
        for (int64_t v = 1; v < s.v; ++v) {
          const T* val = vals.data() + (v - 1) * n;
          for (int64_t i = 0; i < n; ++i) coef[i] = g[i] * (val[i] - mean[i]);
          const RowTaps<T>& t = taps[v - 1];
          ScatterRow(grad, t.off.data(), t.wt.data(), t.xs.data(), t.n, s.c, coef.data());
        }
      }
    }
  });
}

// Features (B, V, C, Hf, Wf) -> channels-last (B, V, Hf, Wf, C) flat in `dtype`, plus the zero
// sink.
at::Tensor ChannelsLast(const at::Tensor& t, at::ScalarType dtype) {
  const int64_t n = t.numel();
  auto flat = at::zeros({n + t.size(2)}, t.options().dtype(dtype));
  flat.narrow(0, 0, n)
      .view({t.size(0), t.size(1), t.size(3), t.size(4), t.size(2)})
      .copy_(t.permute({0, 1, 3, 4, 2}));
  return flat;
}

Dims MakeDims(const at::Tensor& features,
              const at::Tensor& depths,
              const geometry::PixelWindow& win) {
  return {features.size(0),
          features.size(1),
          features.size(2),
          features.size(3),
          features.size(4),
          depths.size(1),
          win.height,
          win.width,
          win.x0,
          win.y0};
}

// hom (B, V, 12) double [K_s R K_r^-1 | K_s t], depths (B, D) double; both contiguous.
at::Tensor RunForward(const at::Tensor& features,
                      const at::Tensor& hom,
                      const at::Tensor& depths,
                      const geometry::PixelWindow& win) {
  const Dims s = MakeDims(features, depths, win);
  auto out = at::empty({s.b, s.c, s.d, s.h, s.w}, features.options());
  const double* h = hom.data_ptr<double>();
  const double* dv = depths.data_ptr<double>();
  if (features.scalar_type() == at::kDouble) {
    auto feat = ChannelsLast(features, at::kDouble);
    ForwardRows<double, double>(feat.data_ptr<double>(), h, dv, s, out.data_ptr<double>());
  } else {
    auto feat = ChannelsLast(features, at::kFloat);
    if (features.scalar_type() == at::kBFloat16) {
      ForwardRows<float, c10::BFloat16>(
          feat.data_ptr<float>(), h, dv, s, out.data_ptr<c10::BFloat16>());
    } else {
      ForwardRows<float, float>(feat.data_ptr<float>(), h, dv, s, out.data_ptr<float>());
    }
  }
  return out;
}

template <typename T>
at::Tensor RunBackwardAs(const at::Tensor& features,
                         const at::Tensor& hom,
                         const at::Tensor& depths,
                         const geometry::PixelWindow& win,
                         const at::Tensor& grad_out,
                         at::ScalarType dtype) {
  const Dims s = MakeDims(features, depths, win);
  auto feat = ChannelsLast(features, dtype);
  auto go = grad_out.to(dtype).contiguous();
  const int64_t chunks = std::max<int64_t>(1, std::min<int64_t>(at::get_num_threads(), s.Rows()));
  auto bufs = at::zeros({chunks, s.Sink() + s.c}, feat.options());
  BackwardRows<T>(feat.data_ptr<T>(),
                  hom.data_ptr<double>(),
                  depths.data_ptr<double>(),
                  s,
                  go.data_ptr<T>(),
                  bufs.data_ptr<T>(),
                  chunks);
  auto grad = chunks == 1 ? bufs.select(0, 0) : bufs.sum(0);
  return grad.narrow(0, 0, s.Sink())
      .view({s.b, s.v, s.hs, s.ws, s.c})
      .permute({0, 1, 4, 2, 3})
      .contiguous()
      .to(features.scalar_type());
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
    return RunForward(features, hom, depths, {x0, y0, width, height});
  }

  static variable_list backward(AutogradContext* ctx, variable_list grad_outputs) {
    const auto saved = ctx->get_saved_variables();
    const geometry::PixelWindow win{ctx->saved_data["x0"].toInt(),
                                    ctx->saved_data["y0"].toInt(),
                                    ctx->saved_data["width"].toInt(),
                                    ctx->saved_data["height"].toInt()};
    at::Tensor grad;
    if (grad_outputs[0].defined()) {
      grad = saved[0].scalar_type() == at::kDouble
                 ? RunBackwardAs<double>(
                       saved[0], saved[1], saved[2], win, grad_outputs[0], at::kDouble)
                 : RunBackwardAs<float>(
                       saved[0], saved[1], saved[2], win, grad_outputs[0], at::kFloat);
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
  auto ref_k_inv = at::inverse(k.select(1, 0)).unsqueeze(1);  // (B, 1, 3, 3)
  auto rot = at::matmul(k, at::matmul(src_from_ref.narrow(2, 0, 3).narrow(3, 0, 3), ref_k_inv));
  auto trans = at::matmul(k, src_from_ref.narrow(2, 0, 3).narrow(3, 3, 1));  // (B, V, 3, 1)
  return at::cat({rot.reshape({b, v, 9}), trans.reshape({b, v, 3})}, 2).contiguous();
}

}  // namespace

bool FusedCostVolumeSupports(const at::Tensor& features) {
  const auto t = features.scalar_type();
  return features.defined() && features.device().is_cpu() &&
         (t == at::kFloat || t == at::kDouble || t == at::kBFloat16);
}

at::Tensor FusedVarianceCostVolume(const at::Tensor& features,
                                   const at::Tensor& intrinsics,
                                   const at::Tensor& extrinsics,
                                   const at::Tensor& depth_values,
                                   const geometry::PixelWindow& window) {
  CheckShape(features, {kAnyDim, kAnyDim, kAnyDim, kAnyDim, kAnyDim}, "features");
  CheckArg(FusedCostVolumeSupports(features),
           "FusedVarianceCostVolume: features must be a CPU float32, float64 or bfloat16 "
           "tensor, got " +
               std::string(c10::toString(features.scalar_type())) + " on " +
               features.device().str());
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
  const auto win = window.Resolve(features.size(3), features.size(4));

  at::Tensor hom, depths;
  {
    torch::NoGradGuard no_grad;  // cameras and depths get no gradient (as HomographyWarp)
    hom = PixelHomographies(intrinsics, extrinsics);
    depths = depth_values.to(at::kDouble).contiguous();
  }
  auto feat = features.contiguous();
  if (c10::GradMode::is_enabled() && features.requires_grad()) {
    return FusedCostVolumeFunction::apply(feat, hom, depths, win.x0, win.y0, win.width, win.height);
  }
  return RunForward(feat, hom, depths, win);
}

}  // namespace m3vs::model
