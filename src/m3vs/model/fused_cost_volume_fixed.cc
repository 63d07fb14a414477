// The fused cost volume's forward for the network's own case, float compute (float32 or bfloat16
// features) with C = 16 or 32 channels; ForwardFixed in fused_cost_volume_rows.h. See
// docs/model.md, "Fused cost volume".
#include <ATen/Parallel.h>

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <type_traits>
#include <vector>

#include "m3vs/geometry/projection.h"
#include "m3vs/model/fused_cost_volume_rows.h"

namespace m3vs::model::fused_kernel {
namespace {

#ifdef M3VS_SHUFFLEVECTOR
// Each pixel's sum and sum of squares over the views stay in registers (C / 16 vectors each)
// instead of (w, C) buffers read and written once per view, and the projection runs without
// branches over the whole row, so it vectorises (the compacting ProjectRow is scalar). Pixels
// outside a source read the sink with any weight, which adds exactly +0, as skipping them would.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wpsabi"  // V16f in the default clone: inlined, no ABI crossed
#endif
typedef float V16f __attribute__((vector_size(64)));
typedef uint32_t V16u __attribute__((vector_size(64)));
typedef int32_t V16i __attribute__((vector_size(64)));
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

// One pixel's kC = 16 kN channels. 32 bfloat16 channels come as two vectors, the even channels
// and the odd ones: a shift and a mask of 32-bit lanes, where widening them in order took five
// instructions per 16 (GCC's AVX-512F clone has no single 16-bit to 32-bit widening of a whole
// vector) and made the bf16 volume slower than the float32 one. The variance is computed the same
// per channel, so only its store puts the channels back in order (StorePixelBFloat16).
template <int kN, typename S>
constexpr bool kSplitChannels = (std::is_same_v<S, c10::BFloat16> && kN == 2);

template <int kN, typename S>
M3VS_ALWAYS_INLINE void LoadPixel(const S* src, V16f out[kN]) {
  if constexpr (kSplitChannels<kN, S>) {
    V16u u;
    std::memcpy(&u, static_cast<const void*>(src), sizeof u);
    const V16u even = u << 16, odd = u & 0xFFFF0000u;
    std::memcpy(&out[0], &even, sizeof even);
    std::memcpy(&out[1], &odd, sizeof odd);
  } else {
    for (int n = 0; n < kN; ++n) out[n] = Load16(src + 16 * n);
  }
}

// The split pixel (even channels, odd channels) as 32 bfloat16 in channel order: lane i holds
// channel 2 i in its low half and 2 i + 1 in its high half, which is memory order.
M3VS_ALWAYS_INLINE void StorePixelBFloat16(uint16_t* dst, const V16f v[2]) {
  V16u even, odd;
  RoundToBFloat16High<V16i>(v[0], even);
  RoundToBFloat16High<V16i>(v[1], odd);
  const V16u bits = (even >> 16) | odd;
  std::memcpy(dst, &bits, sizeof bits);
}

// 8 rows of 8 uint16 (src, src + c, ...) transposed into dst[k * stride], k < 8: three rounds
// of interleaves, 16-byte vectors, so every clone has them.
M3VS_ALWAYS_INLINE void TransposeBits8x8(
    const uint16_t* src, int64_t c, c10::BFloat16* dst, int64_t stride, bool stream) {
  V8h r[8], t[8], u[8];
  for (int j = 0; j < 8; ++j) std::memcpy(&r[j], src + j * c, sizeof r[j]);
  for (int i = 0; i < 8; i += 2) {  // pairs of rows, 16-bit interleave
    t[i] = __builtin_shufflevector(r[i], r[i + 1], 0, 8, 1, 9, 2, 10, 3, 11);
    t[i + 1] = __builtin_shufflevector(r[i], r[i + 1], 4, 12, 5, 13, 6, 14, 7, 15);
  }
  for (int i = 0; i < 8; i += 4) {  // 32-bit interleave
    for (int k = 0; k < 2; ++k) {
      u[i + 2 * k] = __builtin_shufflevector(t[i + k], t[i + k + 2], 0, 1, 8, 9, 2, 3, 10, 11);
      u[i + 2 * k + 1] =
          __builtin_shufflevector(t[i + k], t[i + k + 2], 4, 5, 12, 13, 6, 7, 14, 15);
    }
  }
  for (int k = 0; k < 4; ++k) {  // 64-bit interleave: rows 2 k' of u[k'] and u[k' + 4]
    const V8h lo = __builtin_shufflevector(u[k], u[k + 4], 0, 1, 2, 3, 8, 9, 10, 11);
    const V8h hi = __builtin_shufflevector(u[k], u[k + 4], 4, 5, 6, 7, 12, 13, 14, 15);
    StoreBits8(dst + (2 * k) * stride, lo, stream);
    StoreBits8(dst + (2 * k + 1) * stride, hi, stream);
  }
}

// (w, C) bfloat16 bits -> dst[ch * stride + x], in 8 x 8 tiles channel block by channel block
// (TransposeRow's order), the columns past the last full tile one by one.
M3VS_ALWAYS_INLINE void TransposeRowBits(
    const uint16_t* src, int64_t w, int64_t c, c10::BFloat16* dst, int64_t stride, bool stream) {
  const int64_t full = w - w % 8;
  for (int64_t ch = 0; ch < c; ch += 8) {
    for (int64_t x = 0; x < full; x += 8) {
      TransposeBits8x8(src + x * c + ch, c, dst + ch * stride + x, stride, stream);
    }
  }
  for (int64_t ch = 0; ch < c; ++ch) {
    for (int64_t x = full; x < w; ++x) dst[ch * stride + x].x = src[x * c + ch];
  }
}

// Writes one pixel's kC values (in channel order) to dst.
template <int kN>
M3VS_ALWAYS_INLINE void StorePixel(float* dst, const V16f v[kN]) {
  for (int n = 0; n < kN; ++n) std::memcpy(dst + 16 * n, &v[n], sizeof v[n]);
}

// One source view's taps for every column of a reference row, structure of arrays: tap k of
// column x reads pixel idx[k * w + x] of the flat (B, V, Hf, Wf) grid (the sink, pixel
// B * V * Hf * Wf, where that corner is outside) with weight wt[k * w + x].
struct ColumnTaps {
  std::vector<int32_t> idx;
  std::vector<float> wt;
  explicit ColumnTaps(int64_t w) : idx(4 * w), wt(4 * w) {}
};

// True for C = 16 or 32 when every pixel index, the sink's included, fits ColumnTaps' int32.
template <typename S>
bool FixedApplies(const Problem<float, S>& p) {
  return (p.c == 16 || p.c == 32) && p.b * p.v * p.hs * p.ws < INT32_MAX && p.x0 + p.w < INT32_MAX;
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
  // float32, as the ATen path (and the release's grid_sample) computes its geometry: 16 columns
  // per AVX-512 vector instead of 8 (the double version took a fifth of the kernel's time), and
  // at 1600x1184 a coordinate's rounding error stays below 1e-4 pixel. The row's constant terms
  // are summed in double first.
  const auto f = [](double a) { return static_cast<float>(a); };
  const float r0 = f(hom[0] * depth), r3 = f(hom[3] * depth), r6 = f(hom[6] * depth);
  const float c0 = f((hom[1] * ry + hom[2]) * depth + hom[9]);
  const float c1 = f((hom[4] * ry + hom[5]) * depth + hom[10]);
  const float c2 = f((hom[7] * ry + hom[8]) * depth + hom[11]);
  const float wsf = static_cast<float>(ws), hsf = static_cast<float>(hs);
  const auto min_depth = static_cast<float>(geometry::kMinDepth);
  for (int32_t x = 0; x < w; ++x) {
    const auto rx = static_cast<float>(x0 + x);
    const float z = r6 * rx + c2;
    const float sx = (r0 * rx + c0) / z;
    const float sy = (r3 * rx + c1) / z;
    // Some corner inside, in front of the camera; false for NaN and huge values too.
    const bool in = (z > min_depth) & (sx > -1.0f) & (sx < wsf) & (sy > -1.0f) & (sy < hsf);
    const float cx = in ? sx : 0.0f, cy = in ? sy : 0.0f;
    // floor() of values in (-1, Wf) and (-1, Hf) in int32 arithmetic: GCC vectorises no floor().
    const auto tx = static_cast<int32_t>(cx), ty = static_cast<int32_t>(cy);
    const int32_t ix = tx - (cx < static_cast<float>(tx));
    const int32_t iy = ty - (cy < static_cast<float>(ty));
    const auto fx = static_cast<float>(ix), fy = static_cast<float>(iy);
    const bool x0_in = in & (ix >= 0), x1_in = in & (ix + 1 < ws);
    const bool y0_in = iy >= 0, y1_in = iy + 1 < hs;
    const int32_t nw = plane + iy * ws + ix;
    i0[x] = x0_in & y0_in ? nw : sink;
    i1[x] = x1_in & y0_in ? nw + 1 : sink;
    i2[x] = x0_in & y1_in ? nw + ws : sink;
    i3[x] = x1_in & y1_in ? nw + ws + 1 : sink;
    const float ax = cx - fx, ay = cy - fy, bx = (fx + 1.0f) - cx, by = (fy + 1.0f) - cy;
    w0[x] = bx * by;
    w1[x] = ax * by;
    w2[x] = bx * ay;
    w3[x] = ax * ay;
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
  std::vector<float> tile;       // (kFixedRowChunk, C): variances (forward), upstream gradient
  std::vector<uint16_t> bits;    // (kFixedRowChunk, C): bfloat16 variances (forward, C = 32)
  std::vector<float> vals;       // (V - 1, C): one pixel's source samples (backward)
  std::vector<float> wide;       // (C, kFixedRowChunk): a bfloat16 upstream gradient, widened
  template <typename S>
  explicit FixedScratch(const Problem<float, S>& p)
      : taps(p.v - 1, ColumnTaps(p.w)),
        tile(kFixedRowChunk * p.c),
        bits(std::is_same_v<S, c10::BFloat16> ? kFixedRowChunk * p.c : 0),
        vals((p.v - 1) * p.c),
        wide(kFixedRowChunk * p.c) {}
};

M3VS_ALWAYS_INLINE void Store16(float* dst, V16f v) { std::memcpy(dst, &v, sizeof v); }

// src[ch * stride + x] -> dst[x * kC + ch] for x < n: the inverse of TransposeRow, in 8 x 8 tiles.
template <int kC>
M3VS_ALWAYS_INLINE void GatherColumns(const float* src, int64_t stride, int64_t n, float* dst) {
  const int64_t full = n - n % 8;
  V8f out[8];
  for (int ch = 0; ch < kC; ch += 8) {
    for (int64_t x = 0; x < full; x += 8) {
      Transpose8x8(src + ch * stride + x, stride, out);
      for (int k = 0; k < 8; ++k) std::memcpy(dst + (x + k) * kC + ch, &out[k], sizeof out[k]);
    }
  }
  for (int ch = 0; ch < kC; ++ch) {
    for (int64_t x = full; x < n; ++x) dst[x * kC + ch] = src[ch * stride + x];
  }
}

// The same from bfloat16 rows: each row's n values widened into `wide` (C, kFixedRowChunk) first.
template <int kC>
M3VS_ALWAYS_INLINE void GatherColumns(
    const c10::BFloat16* src, int64_t stride, int64_t n, float* wide, float* dst) {
  for (int ch = 0; ch < kC; ++ch) {
    const c10::BFloat16* row = src + ch * stride;
    float* out = wide + ch * kFixedRowChunk;
    for (int64_t x = 0; x < n; ++x) out[x] = Widen(row[x]);
  }
  GatherColumns<kC>(wide, kFixedRowChunk, n, dst);
}

// One source view's bilinear sample of column x (C = kC), as in the forward.
template <int kN, typename S>
M3VS_ALWAYS_INLINE void Sample(
    const S* feat, const ColumnTaps& t, int64_t x, int64_t w, V16f out[kN]) {
  constexpr int kC = 16 * kN;
  const int32_t* idx = t.idx.data() + x;
  const float* wt = t.wt.data() + x;
  const S* f0 = feat + static_cast<int64_t>(idx[0]) * kC;
  const S* f1 = feat + static_cast<int64_t>(idx[w]) * kC;
  const S* f2 = feat + static_cast<int64_t>(idx[2 * w]) * kC;
  const S* f3 = feat + static_cast<int64_t>(idx[3 * w]) * kC;
  const float a = wt[0], b = wt[w], c = wt[2 * w], e = wt[3 * w];
  V16f t0[kN], t1[kN], t2[kN], t3[kN];
  LoadPixel<kN>(f0, t0);
  LoadPixel<kN>(f1, t1);
  LoadPixel<kN>(f2, t2);
  LoadPixel<kN>(f3, t3);
  for (int n = 0; n < kN; ++n) out[n] = a * t0[n] + b * t1[n] + c * t2[n] + e * t3[n];
}

// ForwardRowImpl for C = kC.
template <int kC, typename S, typename OutT>
M3VS_ALWAYS_INLINE void ForwardRowFixedImpl(const Problem<float, S>& p,
                                            int64_t row,
                                            FixedScratch& r,
                                            OutT* out) {
  constexpr int kN = kC / 16;
  // Split pixels are bf16 features, whose volume is bf16 too (ForwardFixed): StorePixelBFloat16
  // puts their channels back in order.
  constexpr bool kBits = kSplitChannels<kN, S>;
  static_assert(!kBits || std::is_same_v<OutT, c10::BFloat16>);
  const auto inv_v = static_cast<float>(1.0 / static_cast<double>(p.v));
  const int64_t y = row % p.h, d = (row / p.h) % p.d, b = row / (p.h * p.d), w = p.w;
  const S* ref = p.feat + b * p.v * p.Plane() + ((p.y0 + y) * p.ws + p.x0) * kC;
  for (int64_t v = 1; v < p.v; ++v) ProjectColumns(p, b, v, d, y, r.taps[v - 1]);
  OutT* o = out + b * p.out_batch + d * p.out_plane + y * w;
  float* tile = r.tile.data();
  for (int64_t x0 = 0; x0 < w; x0 += kFixedRowChunk) {
    const int64_t x1 = std::min(w, x0 + kFixedRowChunk);
    for (int64_t x = x0; x < x1; ++x) {
      V16f sum[kN], sq[kN];
      LoadPixel<kN>(ref + x * kC, sum);
      for (int n = 0; n < kN; ++n) sq[n] = sum[n] * sum[n];
      for (int64_t v = 1; v < p.v; ++v) {
        V16f s[kN];
        Sample<kN>(p.feat, r.taps[v - 1], x, w, s);
        for (int n = 0; n < kN; ++n) {
          sum[n] += s[n];
          sq[n] += s[n] * s[n];
        }
      }
      V16f var[kN];
      for (int n = 0; n < kN; ++n) {
        const V16f mean = sum[n] * inv_v;
        var[n] = sq[n] * inv_v - mean * mean;
      }
      if constexpr (kBits) {
        StorePixelBFloat16(r.bits.data() + (x - x0) * kC, var);
      } else {
        StorePixel<kN>(tile + (x - x0) * kC, var);
      }
    }
    // bfloat16 out of split pixels: rounded in whole vectors, the tiles transposed as 16-bit
    // values (rounding 8 floats at a time after a float transpose took half the kernel's time).
    if constexpr (kBits) {
      TransposeRowBits(r.bits.data(), x1 - x0, kC, o + x0, p.out_channel, p.stream);
    } else {
      TransposeRow(tile, x1 - x0, kC, o + x0, /*stride=*/p.out_channel, p.stream);
    }
  }
}

// BackwardRowImpl for C = kC: d var / d w_v = (2 / V)(w_v - mean) times the upstream gradient,
// to the reference pixel and to the 4 taps of each source sample (outside corners to the sink,
// which is dropped). The upstream rows are transposed to (w, C) in 8 x 8 tiles (the generic
// kernel gathers them one value at a time) and a pixel's mean stays in registers.
template <int kC, typename G>
M3VS_ALWAYS_INLINE void BackwardRowFixedImpl(
    const Problem<float>& p, int64_t row, const G* grad_out, FixedScratch& r, float* grad) {
  constexpr int kN = kC / 16;
  const auto inv_v = static_cast<float>(1.0 / static_cast<double>(p.v));
  const auto two_inv_v = static_cast<float>(2.0 / static_cast<double>(p.v));
  const int64_t y = row % p.h, d = (row / p.h) % p.d, b = row / (p.h * p.d), w = p.w;
  const int64_t ref_off = b * p.v * p.Plane() + ((p.y0 + y) * p.ws + p.x0) * kC;
  const float* ref = p.feat + ref_off;
  float* grad_ref = grad + ref_off;
  for (int64_t v = 1; v < p.v; ++v) ProjectColumns(p, b, v, d, y, r.taps[v - 1]);
  const G* go = grad_out + (b * kC * p.d + d) * p.h * w + y * w;
  const int64_t channel_stride = p.d * p.h * w;
  float* gt = r.tile.data();
  float* vals = r.vals.data();
  for (int64_t x0 = 0; x0 < w; x0 += kFixedRowChunk) {
    const int64_t x1 = std::min(w, x0 + kFixedRowChunk);
    if constexpr (std::is_same_v<G, float>) {
      GatherColumns<kC>(go + x0, channel_stride, x1 - x0, gt);
    } else {
      GatherColumns<kC>(go + x0, channel_stride, x1 - x0, r.wide.data(), gt);
    }
    for (int64_t x = x0; x < x1; ++x) {
      V16f mean[kN], g[kN];
      for (int n = 0; n < kN; ++n) mean[n] = Load16(ref + x * kC + 16 * n);
      for (int64_t v = 1; v < p.v; ++v) {
        V16f s[kN];
        Sample<kN>(p.feat, r.taps[v - 1], x, w, s);
        for (int n = 0; n < kN; ++n) {
          mean[n] += s[n];
          Store16(vals + (v - 1) * kC + 16 * n, s[n]);
        }
      }
      for (int n = 0; n < kN; ++n) {
        mean[n] *= inv_v;
        g[n] = Load16(gt + (x - x0) * kC + 16 * n) * two_inv_v;
        float* dst = grad_ref + x * kC + 16 * n;
        Store16(dst, Load16(dst) + g[n] * (Load16(ref + x * kC + 16 * n) - mean[n]));
      }
      for (int64_t v = 1; v < p.v; ++v) {
        const ColumnTaps& t = r.taps[v - 1];
        for (int n = 0; n < kN; ++n) {
          const V16f coef = g[n] * (Load16(vals + (v - 1) * kC + 16 * n) - mean[n]);
          for (int k = 0; k < 4; ++k) {  // taps may coincide (the sink): one after the other
            float* dst = grad + static_cast<int64_t>(t.idx[k * w + x]) * kC + 16 * n;
            Store16(dst, Load16(dst) + t.wt[k * w + x] * coef);
          }
        }
      }
    }
  }
}

#define M3VS_FIXED_BACKWARD_CLONES(C, G)                                                       \
  M3VS_VECTOR_CLONES void BackwardRowC##C(                                                     \
      const Problem<float>& p, int64_t row, const G* grad_out, FixedScratch& r, float* grad) { \
    BackwardRowFixedImpl<C>(p, row, grad_out, r, grad);                                        \
  }
M3VS_FIXED_BACKWARD_CLONES(16, float)
M3VS_FIXED_BACKWARD_CLONES(32, float)
M3VS_FIXED_BACKWARD_CLONES(16, c10::BFloat16)
M3VS_FIXED_BACKWARD_CLONES(32, c10::BFloat16)
#undef M3VS_FIXED_BACKWARD_CLONES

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

template <typename S>
bool RunFixed(const Problem<float, S>& p, S* out) {
  if (!FixedApplies(p)) return false;
  at::parallel_for(0, p.Rows(), 1, [&](int64_t begin, int64_t end) {
    FixedScratch scratch(p);
    for (int64_t i = begin; i < end; ++i) {
      if (p.c == 32) {
        ForwardRowC32(p, p.DepthFastRow(i), scratch, out);
      } else {
        ForwardRowC16(p, p.DepthFastRow(i), scratch, out);
      }
    }
    FenceStreams(p.stream);
  });
  return true;
}

template <typename G>
bool RunBackwardFixed(
    const Problem<float>& p, const G* grad_out, int64_t begin, int64_t end, float* grad) {
  if (!FixedApplies(p)) return false;
  FixedScratch scratch(p);
  for (int64_t i = begin; i < end; ++i) {
    if (p.c == 32) {
      BackwardRowC32(p, p.DepthFastRow(i), grad_out, scratch, grad);
    } else {
      BackwardRowC16(p, p.DepthFastRow(i), grad_out, scratch, grad);
    }
  }
  return true;
}
#else
template <typename S>
bool RunFixed(const Problem<float, S>&, S*) {
  return false;
}
template <typename G>
bool RunBackwardFixed(const Problem<float>&, const G*, int64_t, int64_t, float*) {
  return false;
}
#endif

}  // namespace

bool ForwardFixed(const Problem<float>& p, float* out) { return RunFixed(p, out); }
bool ForwardFixed(const Problem<float, c10::BFloat16>& p, c10::BFloat16* out) {
  return RunFixed(p, out);
}
bool BackwardFixed(
    const Problem<float>& p, const float* grad_out, int64_t begin, int64_t end, float* grad) {
  return RunBackwardFixed(p, grad_out, begin, end, grad);
}
bool BackwardFixed(const Problem<float>& p,
                   const c10::BFloat16* grad_out,
                   int64_t begin,
                   int64_t end,
                   float* grad) {
  return RunBackwardFixed(p, grad_out, begin, end, grad);
}
bool BackwardFixedApplies(const Problem<float>& p) {
#ifdef M3VS_SHUFFLEVECTOR
  return FixedApplies(p);
#else
  (void)p;
  return false;
#endif
}

}  // namespace m3vs::model::fused_kernel
