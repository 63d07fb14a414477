// The fused cost volume's SIMD row kernels, forward and backward (fused_cost_volume_kernel.h);
// the autograd wrapper and the input checks are in fused_cost_volume.cc.
#include "m3vs/model/fused_cost_volume_kernel.h"

#include <ATen/ATen.h>
#include <ATen/Parallel.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <optional>
#include <type_traits>
#include <vector>

#include "m3vs/geometry/camera.h"
#include "m3vs/model/fused_cost_volume_rows.h"

namespace m3vs::model::fused_kernel {
namespace {

// One source view's taps for one reference row. The j-th pixel with any tap inside the source is
// column xs[j]; tap k reads C channels at off[4j + k] (the sink if outside) with weight wt[4j + k].
template <typename T>
struct RowTaps {
  std::vector<int32_t> xs;
  std::vector<int64_t> off;
  std::vector<T> wt;
  std::vector<double> sx, sy, z;  // every column's projection (scratch)
  int64_t n = 0;
  explicit RowTaps(int64_t w) : xs(w), off(4 * w), wt(4 * w), sx(w), sy(w), z(w) {}
};

// Projects reference row y (window-relative) at depth plane d into source view v, in double.
// Taps and weights follow grid_sample (align_corners = true, zero padding): a corner contributes
// only if it lies inside the map. The projection runs first over the whole row without branches,
// so it vectorises (two double divisions per pixel); then the pixels that land are compacted.
template <typename T, typename S>
M3VS_ALWAYS_INLINE void ProjectRow(
    const Problem<T, S>& p, int64_t b, int64_t v, int64_t d, int64_t y, RowTaps<T>& taps) {
  const double* r = p.hom + (b * p.v + v) * 12;
  const double* t = r + 9;
  const double depth = p.depths[b * p.d + d], ry = static_cast<double>(p.y0 + y);
  const int64_t row_step = p.ws * p.c, sink = p.Sink(), plane = (b * p.v + v) * p.Plane();
  double* __restrict__ sxs = taps.sx.data();
  double* __restrict__ sys = taps.sy.data();
  double* __restrict__ zs = taps.z.data();
  for (int64_t x = 0; x < p.w; ++x) {
    const double rx = static_cast<double>(p.x0 + x);
    const double p0 = (r[0] * rx + r[1] * ry + r[2]) * depth + t[0];
    const double p1 = (r[3] * rx + r[4] * ry + r[5]) * depth + t[1];
    const double p2 = (r[6] * rx + r[7] * ry + r[8]) * depth + t[2];
    sxs[x] = p0 / p2;
    sys[x] = p1 / p2;
    zs[x] = p2;
  }
  int64_t n = 0;
  for (int64_t x = 0; x < p.w; ++x) {
    if (!(zs[x] > geometry::kMinDepth)) continue;  // behind the source camera (or NaN): 0
    const double sx = sxs[x], sy = sys[x];
    // No corner inside (also rejects NaN and values too large for an integer).
    if (!(sx > -1.0 && sx < static_cast<double>(p.ws) && sy > -1.0 &&
          sy < static_cast<double>(p.hs))) {
      continue;
    }
    const double fx = std::floor(sx), fy = std::floor(sy);
    const int64_t ix = static_cast<int64_t>(fx), iy = static_cast<int64_t>(fy);
    const double ax = sx - fx, ay = sy - fy;                  // ATen: ix - ix_nw
    const double bx = (fx + 1.0) - sx, by = (fy + 1.0) - sy;  // ATen: ix_se - ix
    const bool x0_in = ix >= 0, x1_in = ix + 1 < p.ws, y0_in = iy >= 0, y1_in = iy + 1 < p.hs;
    const int64_t nw = plane + iy * row_step + ix * p.c;
    int64_t* o = &taps.off[4 * n];
    T* wt = &taps.wt[4 * n];
    o[0] = x0_in && y0_in ? nw : sink;
    o[1] = x1_in && y0_in ? nw + p.c : sink;
    o[2] = x0_in && y1_in ? nw + row_step : sink;
    o[3] = x1_in && y1_in ? nw + row_step + p.c : sink;
    wt[0] = static_cast<T>(bx * by);
    wt[1] = static_cast<T>(ax * by);
    wt[2] = static_cast<T>(bx * ay);
    wt[3] = static_cast<T>(ax * ay);
    taps.xs[n++] = static_cast<int32_t>(x);
  }
  taps.n = n;
}

// The hot loops run over the C contiguous channels of a tap, so they vectorise.
// Pixel j of `t`: out = its sample (kAccumulate: sum += sample, sq += sample^2), (C) values.
template <bool kAccumulate, typename T, typename S>
M3VS_ALWAYS_INLINE void SamplePixel(const S* feat,
                                    const RowTaps<T>& t,
                                    int64_t j,
                                    int64_t c,
                                    T* __restrict__ out,
                                    T* __restrict__ sq) {
  const int64_t* off = &t.off[4 * j];
  const T* w = &t.wt[4 * j];
  const S *p0 = feat + off[0], *p1 = feat + off[1], *p2 = feat + off[2], *p3 = feat + off[3];
  out += t.xs[j] * c;
  sq += t.xs[j] * c;
  M3VS_IVDEP for (int64_t i = 0; i < c; ++i) {
    // grid_sample's order
    const T v =
        w[0] * Widen(p0[i]) + w[1] * Widen(p1[i]) + w[2] * Widen(p2[i]) + w[3] * Widen(p3[i]);
    if (kAccumulate) {
      out[i] += v;
      sq[i] += v * v;
    } else {
      out[i] = v;
    }
  }
}

// Tap k of pixel j += w_k * coef (pixels of a row share taps: sequential within a row).
template <typename T>
M3VS_ALWAYS_INLINE void ScatterPixel(
    T* grad, const RowTaps<T>& t, int64_t j, int64_t c, const T* __restrict__ coef) {
  coef += t.xs[j] * c;
  for (int k = 0; k < 4; ++k) {
    T* __restrict__ dst = grad + t.off[4 * j + k];
    const T w = t.wt[4 * j + k];
    M3VS_IVDEP for (int64_t i = 0; i < c; ++i) dst[i] += w * coef[i];
  }
}

// Scratch of one thread: (w, C) row buffers and the taps of every source view.
template <typename T>
struct RowScratch {
  std::vector<T> sum, sq, g, vals;  // vals: (V - 1, w, C) source samples (backward)
  std::vector<RowTaps<T>> taps;
  std::vector<int64_t> cursor;  // per source view: the next tap to sample (forward)
  template <typename S>
  explicit RowScratch(const Problem<T, S>& p)
      : sum(p.w * p.c),
        sq(p.w * p.c),
        g(p.w * p.c),
        vals((p.v - 1) * p.w * p.c),
        taps(p.v - 1, RowTaps<T>(p.w)),
        cursor(p.v - 1) {}
};

// Output row (b, d, y): sum and sum of squares over the views in (w, C), then the variance
// transposed into the C rows of w values of out[b, :, d, y, :].
template <typename T, typename S, typename OutT>
M3VS_ALWAYS_INLINE void ForwardRowImpl(const Problem<T, S>& p,
                                       int64_t row,
                                       RowScratch<T>& r,
                                       OutT* out) {
  const T inv_v = static_cast<T>(1.0 / static_cast<double>(p.v));
  const int64_t y = row % p.h, d = (row / p.h) % p.d, b = row / (p.h * p.d);
  const S* ref = p.feat + b * p.v * p.Plane() + ((p.y0 + y) * p.ws + p.x0) * p.c;
  T* __restrict__ sum = r.sum.data();
  T* __restrict__ sq = r.sq.data();
  for (int64_t v = 1; v < p.v; ++v) ProjectRow(p, b, v, d, y, r.taps[v - 1]);
  std::fill(r.cursor.begin(), r.cursor.end(), 0);
  OutT* o = out + b * p.out_batch + d * p.out_plane + y * p.w;
  // Columns in chunks, so the chunk's sums and squares stay in L1 while every view adds into
  // them (a whole row's are 2 x w x C floats, 100 KB at DTU size).
  for (int64_t x0 = 0; x0 < p.w; x0 += kRowChunk) {
    const int64_t x1 = std::min(p.w, x0 + kRowChunk);
    for (int64_t i = x0 * p.c; i < x1 * p.c; ++i) {
      sum[i] = Widen(ref[i]);
      sq[i] = sum[i] * sum[i];
    }
    for (int64_t v = 1; v < p.v; ++v) {
      const RowTaps<T>& taps = r.taps[v - 1];
      int64_t& j = r.cursor[v - 1];  // taps are in column order
      for (; j < taps.n && taps.xs[j] < x1; ++j) SamplePixel<true>(p.feat, taps, j, p.c, sum, sq);
    }
    for (int64_t i = x0 * p.c; i < x1 * p.c; ++i) {
      const T mean = sum[i] * inv_v;
      sq[i] = sq[i] * inv_v - mean * mean;
    }
    TransposeRow(sq + x0 * p.c, x1 - x0, p.c, o + x0, /*stride=*/p.out_channel, p.stream);
  }
}

// Backward of row (b, d, y): recomputes the samples; d var / d w_v = (2 / V)(w_v - mean) times the
// upstream gradient goes to the reference pixel and to the 4 taps of each source sample.
template <typename T>
M3VS_ALWAYS_INLINE void BackwardRowImpl(
    const Problem<T>& p, int64_t row, const T* grad_out, RowScratch<T>& r, T* grad) {
  const T inv_v = static_cast<T>(1.0 / static_cast<double>(p.v));
  const T two_inv_v = static_cast<T>(2.0 / static_cast<double>(p.v));
  const int64_t n = p.w * p.c, y = row % p.h, d = (row / p.h) % p.d, b = row / (p.h * p.d);
  const int64_t ref_off = b * p.v * p.Plane() + ((p.y0 + y) * p.ws + p.x0) * p.c;
  const T* ref = p.feat + ref_off;
  T* __restrict__ mean = r.sum.data();
  T* __restrict__ g = r.g.data();
  T* __restrict__ coef = r.sq.data();
  std::copy(ref, ref + n, mean);
  for (int64_t v = 1; v < p.v; ++v) {
    T* __restrict__ val = r.vals.data() + (v - 1) * n;
    ProjectRow(p, b, v, d, y, r.taps[v - 1]);
    std::fill(val, val + n, T(0));
    for (int64_t j = 0; j < r.taps[v - 1].n; ++j) {
      SamplePixel<false>(p.feat, r.taps[v - 1], j, p.c, val, coef);  // coef: unused here
    }
    for (int64_t i = 0; i < n; ++i) mean[i] += val[i];
  }
  for (int64_t i = 0; i < n; ++i) mean[i] *= inv_v;
  const T* go = grad_out + (b * p.c * p.d + d) * p.h * p.w + y * p.w;
  const int64_t channel_stride = p.d * p.h * p.w;
  for (int64_t ch = 0; ch < p.c; ++ch) {
    for (int64_t x = 0; x < p.w; ++x) g[x * p.c + ch] = go[ch * channel_stride + x] * two_inv_v;
  }
  T* __restrict__ grad_ref = grad + ref_off;
  for (int64_t i = 0; i < n; ++i) grad_ref[i] += g[i] * (ref[i] - mean[i]);
  for (int64_t v = 1; v < p.v; ++v) {
    const T* __restrict__ val = r.vals.data() + (v - 1) * n;
    for (int64_t i = 0; i < n; ++i) coef[i] = g[i] * (val[i] - mean[i]);
    for (int64_t j = 0; j < r.taps[v - 1].n; ++j) ScatterPixel(grad, r.taps[v - 1], j, p.c, coef);
  }
}

// The ISA clones, one whole row each (projection included: floor() inlines only from SSE4.1 on).
#define M3VS_ROW_CLONES(T, OutT)                                                           \
  M3VS_VECTOR_CLONES void ForwardRow(                                                      \
      const Problem<T>& p, int64_t row, RowScratch<T>& r, OutT* out) {                     \
    ForwardRowImpl(p, row, r, out);                                                        \
  }                                                                                        \
  M3VS_VECTOR_CLONES void BackwardRow(                                                     \
      const Problem<T>& p, int64_t row, const T* grad_out, RowScratch<T>& r, OutT* grad) { \
    BackwardRowImpl(p, row, grad_out, r, grad);                                            \
  }
M3VS_ROW_CLONES(float, float)
M3VS_ROW_CLONES(double, double)
#undef M3VS_ROW_CLONES
M3VS_VECTOR_CLONES void ForwardRow(const Problem<float, c10::BFloat16>& p,
                                   int64_t row,
                                   RowScratch<float>& r,
                                   c10::BFloat16* out) {
  ForwardRowImpl(p, row, r, out);
}

template <typename T, typename S = T>
Problem<T, S> MakeProblem(const at::Tensor& feat_cl,
                          const at::Tensor& features,
                          const at::Tensor& hom,
                          const at::Tensor& depths,
                          const geometry::PixelWindow& win) {
  return {feat_cl.data_ptr<S>(),
          hom.data_ptr<double>(),
          depths.data_ptr<double>(),
          features.size(0),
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

// T: compute type; S: stored feature type and OutT: output element type (both T, or both
// c10::BFloat16 with T = float). Parallel over output rows, in DepthFastRow order.
// feat: ChannelsLast(features) in S.
template <typename T, typename S, typename OutT>
void RunForwardAs(const at::Tensor& features,
                  const at::Tensor& feat,
                  const at::Tensor& hom,
                  const at::Tensor& depths,
                  const geometry::PixelWindow& win,
                  const at::Tensor& out) {
  auto p = MakeProblem<T, S>(feat, features, hom, depths, win);
  p.out_batch = out.stride(0);
  p.out_channel = out.stride(1);
  p.out_plane = out.stride(2);
  p.stream = out.numel() * out.element_size() > kStreamBytes;
  OutT* o = out.data_ptr<OutT>();
  if constexpr (std::is_same_v<T, float> && std::is_same_v<S, OutT>) {
    if (ForwardFixed(p, o)) return;
  }
  at::parallel_for(0, p.Rows(), 1, [&](int64_t begin, int64_t end) {
    RowScratch<T> scratch(p);
    for (int64_t i = begin; i < end; ++i) ForwardRow(p, p.DepthFastRow(i), scratch, o);
    FenceStreams(p.stream);
  });
}

// The rows, in DepthFastRow order, are split into `chunks` contiguous ranges, each with its own
// zeroed gradient buffer (race-free, and a fixed summation order whatever the scheduling),
// summed at the end.
template <typename T>
at::Tensor RunBackwardAs(const at::Tensor& features,
                         const at::Tensor& hom,
                         const at::Tensor& depths,
                         const geometry::PixelWindow& win,
                         const at::Tensor& grad_out) {
  auto feat = ChannelsLast(features, c10::CppTypeToScalarType<T>::value);
  const auto p = MakeProblem<T>(feat, features, hom, depths, win);
  // A bfloat16 gradient goes to the fixed-channel kernel as it is; anything else in T.
  at::Tensor go_tensor;
  const c10::BFloat16* go16 = nullptr;
  if constexpr (std::is_same_v<T, float>) {
    if (grad_out.scalar_type() == at::kBFloat16 && BackwardFixedApplies(p)) {
      go_tensor = grad_out.contiguous();
      go16 = go_tensor.data_ptr<c10::BFloat16>();
    }
  }
  if (go16 == nullptr) go_tensor = grad_out.to(feat.scalar_type()).contiguous();
  const T* go = go16 == nullptr ? go_tensor.data_ptr<T>() : nullptr;
  const int64_t rows = p.Rows(), buf_size = p.Sink() + p.c;
  const int64_t chunks = std::max<int64_t>(1, std::min<int64_t>(at::get_num_threads(), rows));
  at::Tensor bufs = at::zeros({chunks, buf_size}, feat.options());
  T* base = bufs.data_ptr<T>();
  at::parallel_for(0, chunks, 1, [&](int64_t chunk_begin, int64_t chunk_end) {
    std::optional<RowScratch<T>> scratch;  // the generic kernel's, made only if it runs
    for (int64_t chunk = chunk_begin; chunk < chunk_end; ++chunk) {
      const int64_t row_begin = rows * chunk / chunks, row_end = rows * (chunk + 1) / chunks;
      T* grad = base + chunk * buf_size;
      if constexpr (std::is_same_v<T, float>) {
        if (go16 != nullptr ? BackwardFixed(p, go16, row_begin, row_end, grad)
                            : BackwardFixed(p, go, row_begin, row_end, grad)) {
          continue;
        }
      }
      if (!scratch) scratch.emplace(p);
      for (int64_t i = row_begin; i < row_end; ++i) {
        BackwardRow(p, p.DepthFastRow(i), go, *scratch, grad);
      }
    }
  });
  auto grad = chunks == 1 ? bufs.select(0, 0) : bufs.sum(0);
  return grad.narrow(0, 0, p.Sink())
      .view({p.b, p.v, p.hs, p.ws, p.c})
      .permute({0, 1, 4, 2, 3})
      .contiguous()
      .to(features.scalar_type());
}

}  // namespace

at::Tensor ChannelsLast(const at::Tensor& t, at::ScalarType dtype) {
  const int64_t n = t.numel();
  auto flat = at::zeros({n + t.size(2)}, t.options().dtype(dtype));
  flat.narrow(0, 0, n)
      .view({t.size(0), t.size(1), t.size(3), t.size(4), t.size(2)})
      .copy_(t.permute({0, 1, 3, 4, 2}));
  return flat;
}

at::Tensor Forward(const at::Tensor& features,
                   at::Tensor feat,
                   const at::Tensor& hom,
                   const at::Tensor& depths,
                   const geometry::PixelWindow& win,
                   at::Tensor out) {
  if (!feat.defined()) feat = ChannelsLast(features, features.scalar_type());
  if (!out.defined()) {
    out = at::empty({features.size(0), features.size(2), depths.size(1), win.height, win.width},
                    features.options());
  }
  switch (features.scalar_type()) {
    case at::kDouble:
      RunForwardAs<double, double, double>(features, feat, hom, depths, win, out);
      break;
    case at::kBFloat16:
      RunForwardAs<float, c10::BFloat16, c10::BFloat16>(features, feat, hom, depths, win, out);
      break;
    default:
      RunForwardAs<float, float, float>(features, feat, hom, depths, win, out);
  }
  return out;
}

at::Tensor Backward(const at::Tensor& features,
                    const at::Tensor& hom,
                    const at::Tensor& depths,
                    const geometry::PixelWindow& win,
                    const at::Tensor& grad_out) {
  return features.scalar_type() == at::kDouble
             ? RunBackwardAs<double>(features, hom, depths, win, grad_out)
             : RunBackwardAs<float>(features, hom, depths, win, grad_out);
}

}  // namespace m3vs::model::fused_kernel
