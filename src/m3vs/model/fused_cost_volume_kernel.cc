// The fused cost volume's SIMD row kernels, forward and backward (fused_cost_volume_kernel.h);
// the autograd wrapper and the input checks are in fused_cost_volume.cc.
#include "m3vs/model/fused_cost_volume_kernel.h"

#include <ATen/ATen.h>
#include <ATen/Parallel.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <type_traits>
#include <vector>

#if defined(__x86_64__)
#include <immintrin.h>
#endif

#include "m3vs/geometry/camera.h"

// The build targets generic x86-64; the row kernels get AVX2 / AVX-512 clones picked at load
// time (ifunc). Each clone inlines the templated body, so it is compiled for that ISA. Define
// M3VS_NO_TARGET_CLONES where ifunc is unavailable (musl) or unwanted (sanitizers).
#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__)) && \
    !defined(M3VS_NO_TARGET_CLONES)
#define M3VS_VECTOR_CLONES __attribute__((target_clones("avx512f", "avx2", "default")))
#define M3VS_ALWAYS_INLINE inline __attribute__((always_inline))
#else
#define M3VS_VECTOR_CLONES
#define M3VS_ALWAYS_INLINE inline
#endif
// The channel loops write buffers no tap reads: no runtime aliasing check (versioning) per pixel.
#if defined(__clang__)
#define M3VS_IVDEP _Pragma("clang loop vectorize(assume_safety)")
#elif defined(__GNUC__)
#define M3VS_IVDEP _Pragma("GCC ivdep")
#else
#define M3VS_IVDEP
#endif

namespace m3vs::model::fused_kernel {
namespace {

// One call: features channels-last, (B, V, Hf, Wf, C) flat, followed by one zero row of C values
// (the "sink") that taps outside the source point at; hom (B, V, 12) = [K_s R K_r^-1 | K_s t]
// row-major, as HomographyWarp, and depths (B, D), both double. T = float or double, the compute
// type; S the stored feature type: T, or bfloat16 with T = float (half the bytes to gather).
template <typename T, typename S = T>
struct Problem {
  const S* feat;
  const double* hom;
  const double* depths;
  int64_t b, v, c, hs, ws, d, h, w, x0, y0;
  // Forward output strides in elements, set by RunForwardAs from out (rows of w values are
  // contiguous); the backward reads a contiguous gradient and ignores them.
  int64_t out_batch = 0, out_channel = 0, out_plane = 0;
  bool stream = false;  // non-temporal output stores (TransposeRow)
  int64_t Plane() const { return hs * ws * c; }
  int64_t Sink() const { return b * v * Plane(); }
  int64_t Rows() const { return b * d * h; }
};

M3VS_ALWAYS_INLINE float Widen(float x) { return x; }
M3VS_ALWAYS_INLINE double Widen(double x) { return x; }
// bfloat16 is the top half of a float32: exact, and a shift the compiler vectorises.
M3VS_ALWAYS_INLINE float Widen(c10::BFloat16 x) {
  const uint32_t bits = static_cast<uint32_t>(x.x) << 16;
  float f;
  std::memcpy(&f, &bits, sizeof f);
  return f;
}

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

// Orders this thread's non-temporal stores (Store8) before whatever follows: they are weakly
// ordered.
M3VS_ALWAYS_INLINE void FenceStreams(bool stream) {
#if defined(__x86_64__)
  if (stream) _mm_sfence();
#endif
}

// (w, C) row-major float -> dst[ch * stride + x] in OutT. Full 8 x 8 tiles are transposed in
// registers (an element-wise loop gathers with one insert per value and took a quarter of the
// kernel's time); bfloat16 is rounded to nearest even, NaN to 0x7FC0, as c10::BFloat16(float).
// The tiles go channel block by channel block, so 8 output rows fill at a time: the C rows lie
// a multiple of 4 KB apart (one cache set), and all 32 at once evicted each other half-written.
// `stream`: non-temporal stores where 16-byte aligned, for volumes far larger than the caches
// (BM_CostVolumeKernel's 503 MB volume at 640x512: 143 -> 123 ms by the block order, -> 76 ms
// streamed, where a plain fill of it takes 8.5 ms; the caller fences).
#if defined(__clang__) || (defined(__GNUC__) && __GNUC__ >= 12)
#define M3VS_SHUFFLEVECTOR 1
#if defined(__x86_64__)
#define M3VS_STREAM_STORES 1
#endif
typedef float V8f __attribute__((vector_size(32)));
typedef uint32_t V8u __attribute__((vector_size(32)));
typedef int32_t V8i __attribute__((vector_size(32)));
typedef uint16_t V8h __attribute__((vector_size(16)));

M3VS_ALWAYS_INLINE void Store8(float* dst, V8f v, bool stream) {
#ifdef M3VS_STREAM_STORES
  if (stream && (reinterpret_cast<uintptr_t>(dst) & 15) == 0) {
    __m128 half[2];
    std::memcpy(half, &v, sizeof v);
    _mm_stream_ps(dst, half[0]);
    _mm_stream_ps(dst + 4, half[1]);
    return;
  }
#endif
  std::memcpy(dst, &v, sizeof v);
}
M3VS_ALWAYS_INLINE void Store8(c10::BFloat16* dst, V8f v, bool stream) {
  V8u u;
  std::memcpy(&u, &v, sizeof u);
  const V8u nan = reinterpret_cast<V8u>(V8i(v != v));
  const V8u rounded = (u + (((u >> 16) & 1u) + 0x7FFFu)) >> 16;
  const V8h h = __builtin_convertvector((rounded & ~nan) | (0x7FC0u & nan), V8h);
#ifdef M3VS_STREAM_STORES
  if (stream && (reinterpret_cast<uintptr_t>(dst) & 15) == 0) {
    __m128i bits;
    std::memcpy(&bits, &h, sizeof h);
    _mm_stream_si128(reinterpret_cast<__m128i*>(dst), bits);
    return;
  }
#endif
  std::memcpy(static_cast<void*>(dst), &h, sizeof h);
}

template <typename OutT>
M3VS_ALWAYS_INLINE void Transpose8x8(
    const float* src, int64_t c, OutT* dst, int64_t stride, bool stream) {
  V8f r[8], t[8], u[8];
  for (int j = 0; j < 8; ++j) std::memcpy(&r[j], src + j * c, sizeof r[j]);
  for (int i = 0; i < 8; i += 2) {
    t[i] = __builtin_shufflevector(r[i], r[i + 1], 0, 8, 1, 9, 4, 12, 5, 13);
    t[i + 1] = __builtin_shufflevector(r[i], r[i + 1], 2, 10, 3, 11, 6, 14, 7, 15);
  }
  for (int i = 0; i < 8; i += 4) {
    for (int k = 0; k < 2; ++k) {
      u[i + 2 * k] = __builtin_shufflevector(t[i + k], t[i + k + 2], 0, 1, 8, 9, 4, 5, 12, 13);
      u[i + 2 * k + 1] =
          __builtin_shufflevector(t[i + k], t[i + k + 2], 2, 3, 10, 11, 6, 7, 14, 15);
    }
  }
  for (int k = 0; k < 4; ++k) {
    Store8(dst + k * stride,
           __builtin_shufflevector(u[k], u[k + 4], 0, 1, 2, 3, 8, 9, 10, 11),
           stream);
    Store8(dst + (k + 4) * stride,
           __builtin_shufflevector(u[k], u[k + 4], 4, 5, 6, 7, 12, 13, 14, 15),
           stream);
  }
}
#endif

template <typename T, typename OutT>
M3VS_ALWAYS_INLINE void TransposeRow(
    const T* src, int64_t w, int64_t c, OutT* dst, int64_t stride, bool stream) {
  int64_t x0 = 0;
#ifdef M3VS_SHUFFLEVECTOR
  if constexpr (std::is_same_v<T, float>) {
    if (c % 8 == 0) {
      const int64_t full = w - w % 8;
      for (int64_t ch = 0; ch < c; ch += 8) {
        for (int64_t x = 0; x < full; x += 8) {
          Transpose8x8(src + x * c + ch, c, dst + ch * stride + x, stride, stream);
        }
      }
      x0 = full;
    }
  }
#endif
  for (int64_t ch = 0; ch < c; ++ch) {
    for (int64_t x = x0; x < w; ++x) dst[ch * stride + x] = OutT(src[x * c + ch]);
  }
}

// Outputs larger than this are written with non-temporal stores: they leave the caches anyway.
constexpr int64_t kStreamBytes = int64_t{16} << 20;

// Columns per chunk of a forward row: a multiple of 8 (the transpose's tiles).
constexpr int64_t kRowChunk = 32;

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

#ifdef M3VS_SHUFFLEVECTOR
// ---- Fixed channel count (C = 16 or 32, float compute): the network's own case ----
// Each pixel's sum and sum of squares over the views stay in registers (C / 16 vectors each)
// instead of (w, C) buffers read and written once per view, and the projection runs without
// branches over the whole row, so it vectorises (the compacting ProjectRow is scalar). Pixels
// outside a source read the sink with any weight, which adds exactly +0, as skipping them would.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wpsabi"  // V16f in the default clone: inlined, no ABI crossed
#endif
typedef float V16f __attribute__((vector_size(64)));
typedef uint32_t V16u __attribute__((vector_size(64)));
typedef uint16_t V16h __attribute__((vector_size(32)));

M3VS_ALWAYS_INLINE V16f Load16(const float* src) {
  V16f v;
  std::memcpy(&v, src, sizeof v);
  return v;
}
M3VS_ALWAYS_INLINE V16f Load16(const c10::BFloat16* src) {
  V16h h;
  std::memcpy(&h, static_cast<const void*>(src), sizeof h);
  const V16u u = __builtin_convertvector(h, V16u) << 16;
  V16f v;
  std::memcpy(&v, &u, sizeof v);
  return v;
}

// One source view's taps for every column of a reference row, structure of arrays: tap k of
// column x reads pixel idx[k * w + x] of the flat (B, V, Hf, Wf) grid (the sink, pixel
// B * V * Hf * Wf, where that corner is outside) with weight wt[k * w + x].
struct ColumnTaps {
  std::vector<int32_t> idx;
  std::vector<float> wt;
  explicit ColumnTaps(int64_t w) : idx(4 * w), wt(4 * w) {}
};

// True when every pixel index, the sink's included, fits ColumnTaps' int32.
template <typename S>
bool FitsColumnTaps(const Problem<float, S>& p) {
  return p.b * p.v * p.hs * p.ws < INT32_MAX && p.x0 + p.w < INT32_MAX;
}

// ProjectRow's geometry and grid_sample's taps for every column of reference row y at depth plane
// d in source view v, without branches. Its own ISA clones, called per row and view: GCC
// vectorises the loop only with the eight outputs as restrict parameters.
M3VS_VECTOR_CLONES void ProjectColumns(const double* hom,
                                       double depth,
                                       double ry,
                                       int32_t x0,
                                       int32_t w,
                                       int32_t ws,
                                       int32_t hs,
                                       int32_t plane,
                                       int32_t sink,
                                       int32_t* __restrict__ i0,
                                       int32_t* __restrict__ i1,
                                       int32_t* __restrict__ i2,
                                       int32_t* __restrict__ i3,
                                       float* __restrict__ w0,
                                       float* __restrict__ w1,
                                       float* __restrict__ w2,
                                       float* __restrict__ w3) {
  const double r0 = hom[0], r3 = hom[3], r6 = hom[6], t0 = hom[9], t1 = hom[10], t2 = hom[11];
  const double c0 = hom[1] * ry + hom[2], c1 = hom[4] * ry + hom[5], c2 = hom[7] * ry + hom[8];
  const double wsd = static_cast<double>(ws), hsd = static_cast<double>(hs);
  for (int32_t x = 0; x < w; ++x) {
    const double rx = static_cast<double>(x0 + x);
    const double z = (r6 * rx + c2) * depth + t2;
    const double sx = ((r0 * rx + c0) * depth + t0) / z;
    const double sy = ((r3 * rx + c1) * depth + t1) / z;
    // Some corner inside, in front of the camera; false for NaN and huge values too.
    const bool in = (z > geometry::kMinDepth) & (sx > -1.0) & (sx < wsd) & (sy > -1.0) & (sy < hsd);
    const double cx = in ? sx : 0.0, cy = in ? sy : 0.0;
    // floor() of values in (-1, Wf) and (-1, Hf) in int32 arithmetic: GCC vectorises no floor().
    const auto tx = static_cast<int32_t>(cx), ty = static_cast<int32_t>(cy);
    const int32_t ix = tx - (cx < static_cast<double>(tx));
    const int32_t iy = ty - (cy < static_cast<double>(ty));
    const auto fx = static_cast<double>(ix), fy = static_cast<double>(iy);
    const bool x0_in = in & (ix >= 0), x1_in = in & (ix + 1 < ws);
    const bool y0_in = iy >= 0, y1_in = iy + 1 < hs;
    const int32_t nw = plane + iy * ws + ix;
    i0[x] = x0_in & y0_in ? nw : sink;
    i1[x] = x1_in & y0_in ? nw + 1 : sink;
    i2[x] = x0_in & y1_in ? nw + ws : sink;
    i3[x] = x1_in & y1_in ? nw + ws + 1 : sink;
    const double ax = cx - fx, ay = cy - fy, bx = (fx + 1.0) - cx, by = (fy + 1.0) - cy;
    w0[x] = static_cast<float>(bx * by);
    w1[x] = static_cast<float>(ax * by);
    w2[x] = static_cast<float>(bx * ay);
    w3[x] = static_cast<float>(ax * ay);
  }
}

template <typename S>
M3VS_ALWAYS_INLINE void ProjectColumns(
    const Problem<float, S>& p, int64_t b, int64_t v, int64_t d, int64_t y, ColumnTaps& taps) {
  ProjectColumns(p.hom + (b * p.v + v) * 12,
                 p.depths[b * p.d + d],
                 static_cast<double>(p.y0 + y),
                 static_cast<int32_t>(p.x0),
                 static_cast<int32_t>(p.w),
                 static_cast<int32_t>(p.ws),
                 static_cast<int32_t>(p.hs),
                 static_cast<int32_t>((b * p.v + v) * p.hs * p.ws),
                 static_cast<int32_t>(p.b * p.v * p.hs * p.ws),
                 taps.idx.data(),
                 taps.idx.data() + p.w,
                 taps.idx.data() + 2 * p.w,
                 taps.idx.data() + 3 * p.w,
                 taps.wt.data(),
                 taps.wt.data() + p.w,
                 taps.wt.data() + 2 * p.w,
                 taps.wt.data() + 3 * p.w);
}

struct FixedScratch {
  std::vector<ColumnTaps> taps;  // per source view
  std::vector<float> tile;       // (kRowChunk, C) variances before the transpose
  template <typename S>
  explicit FixedScratch(const Problem<float, S>& p)
      : taps(p.v - 1, ColumnTaps(p.w)), tile(kRowChunk * p.c) {}
};

// ForwardRowImpl for C = kC.
template <int kC, typename S, typename OutT>
M3VS_ALWAYS_INLINE void ForwardRowFixedImpl(const Problem<float, S>& p,
                                            int64_t row,
                                            FixedScratch& r,
                                            OutT* out) {
  constexpr int kN = kC / 16;
  const auto inv_v = static_cast<float>(1.0 / static_cast<double>(p.v));
  const int64_t y = row % p.h, d = (row / p.h) % p.d, b = row / (p.h * p.d), w = p.w;
  const S* ref = p.feat + b * p.v * p.Plane() + ((p.y0 + y) * p.ws + p.x0) * kC;
  for (int64_t v = 1; v < p.v; ++v) ProjectColumns(p, b, v, d, y, r.taps[v - 1]);
  OutT* o = out + b * p.out_batch + d * p.out_plane + y * w;
  float* tile = r.tile.data();
  for (int64_t x0 = 0; x0 < w; x0 += kRowChunk) {
    const int64_t x1 = std::min(w, x0 + kRowChunk);
    for (int64_t x = x0; x < x1; ++x) {
      V16f sum[kN], sq[kN];
      for (int n = 0; n < kN; ++n) {
        sum[n] = Load16(ref + x * kC + 16 * n);
        sq[n] = sum[n] * sum[n];
      }
      for (int64_t v = 1; v < p.v; ++v) {
        const int32_t* idx = r.taps[v - 1].idx.data() + x;
        const float* wt = r.taps[v - 1].wt.data() + x;
        const S* f0 = p.feat + static_cast<int64_t>(idx[0]) * kC;
        const S* f1 = p.feat + static_cast<int64_t>(idx[w]) * kC;
        const S* f2 = p.feat + static_cast<int64_t>(idx[2 * w]) * kC;
        const S* f3 = p.feat + static_cast<int64_t>(idx[3 * w]) * kC;
        const float a = wt[0], bb = wt[w], c = wt[2 * w], e = wt[3 * w];
        for (int n = 0; n < kN; ++n) {
          // grid_sample's order
          const V16f s = a * Load16(f0 + 16 * n) + bb * Load16(f1 + 16 * n) +
                         c * Load16(f2 + 16 * n) + e * Load16(f3 + 16 * n);
          sum[n] += s;
          sq[n] += s * s;
        }
      }
      for (int n = 0; n < kN; ++n) {
        const V16f mean = sum[n] * inv_v;
        const V16f var = sq[n] * inv_v - mean * mean;
        std::memcpy(tile + (x - x0) * kC + 16 * n, &var, sizeof var);
      }
    }
    TransposeRow(tile, x1 - x0, kC, o + x0, /*stride=*/p.out_channel, p.stream);
  }
}

#define M3VS_FIXED_ROW_CLONES(C, S)                                       \
  M3VS_VECTOR_CLONES void ForwardRowC##C(                                 \
      const Problem<float, S>& p, int64_t row, FixedScratch& r, S* out) { \
    ForwardRowFixedImpl<C>(p, row, r, out);                               \
  }
M3VS_FIXED_ROW_CLONES(16, float)
M3VS_FIXED_ROW_CLONES(32, float)
M3VS_FIXED_ROW_CLONES(16, c10::BFloat16)
M3VS_FIXED_ROW_CLONES(32, c10::BFloat16)
#undef M3VS_FIXED_ROW_CLONES

// Runs the rows [begin, end) with the fixed-channel kernel; false (nothing done) where it does not
// apply: T = double, C other than 16 or 32, or pixel indices beyond int32.
template <typename T, typename S, typename OutT>
bool ForwardRowsFixed(const Problem<T, S>& p, OutT* out) {
  if constexpr (std::is_same_v<T, float> && std::is_same_v<S, OutT>) {
    if ((p.c != 16 && p.c != 32) || !FitsColumnTaps(p)) return false;
    at::parallel_for(0, p.Rows(), 1, [&](int64_t begin, int64_t end) {
      FixedScratch scratch(p);
      for (int64_t row = begin; row < end; ++row) {
        if (p.c == 32) {
          ForwardRowC32(p, row, scratch, out);
        } else {
          ForwardRowC16(p, row, scratch, out);
        }
      }
      FenceStreams(p.stream);
    });
    return true;
  } else {
    return false;
  }
}
#else
template <typename T, typename S, typename OutT>
bool ForwardRowsFixed(const Problem<T, S>&, OutT*) {
  return false;
}
#endif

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
// c10::BFloat16 with T = float). Parallel over output rows.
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
  if (ForwardRowsFixed(p, o)) return;
  at::parallel_for(0, p.Rows(), 1, [&](int64_t begin, int64_t end) {
    RowScratch<T> scratch(p);
    for (int64_t row = begin; row < end; ++row) ForwardRow(p, row, scratch, o);
    FenceStreams(p.stream);
  });
}

// The rows are split into `chunks` contiguous ranges, each with its own zeroed gradient buffer
// (race-free, and a fixed summation order whatever the scheduling), summed at the end.
template <typename T>
at::Tensor RunBackwardAs(const at::Tensor& features,
                         const at::Tensor& hom,
                         const at::Tensor& depths,
                         const geometry::PixelWindow& win,
                         const at::Tensor& grad_out) {
  auto feat = ChannelsLast(features, c10::CppTypeToScalarType<T>::value);
  const auto p = MakeProblem<T>(feat, features, hom, depths, win);
  at::Tensor go_tensor = grad_out.to(feat.scalar_type()).contiguous();
  const T* go = go_tensor.data_ptr<T>();
  const int64_t rows = p.Rows(), buf_size = p.Sink() + p.c;
  const int64_t chunks = std::max<int64_t>(1, std::min<int64_t>(at::get_num_threads(), rows));
  at::Tensor bufs = at::zeros({chunks, buf_size}, feat.options());
  T* base = bufs.data_ptr<T>();
  at::parallel_for(0, chunks, 1, [&](int64_t chunk_begin, int64_t chunk_end) {
    RowScratch<T> scratch(p);
    for (int64_t chunk = chunk_begin; chunk < chunk_end; ++chunk) {
      for (int64_t row = rows * chunk / chunks; row < rows * (chunk + 1) / chunks; ++row) {
        BackwardRow(p, row, go, scratch, base + chunk * buf_size);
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
