// Internal to the fused cost volume's two kernel files: what fused_cost_volume_kernel.cc (the
// generic rows and the backward) and fused_cost_volume_fixed.cc (the forward for C = 16 or 32)
// share: the problem, the element conversions and the transposing output stores.
#pragma once

#include <c10/util/BFloat16.h>

#include <cstdint>
#include <cstring>
#include <type_traits>

#include "m3vs/model/simd.h"

#if defined(__x86_64__)
#include <immintrin.h>
#endif

namespace m3vs::model::fused_kernel {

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
  // Item i -> output row (b, d, y) = (b * d + d) * h + y, depth fastest, in which both kernels
  // visit the rows: the samples of consecutive depths at one reference row fall near one another
  // in the sources, so the feature lines they gather (and the gradient lines the backward
  // scatters into) stay in cache. With y fastest before: BM_CostVolumeKernel D = 48 fwd + bwd
  // 37 -> 29 ms; the 640x512 inference's cost volume (16-plane slabs) 34-36 -> 28-29 ms (fp32),
  // 24-27 -> 21-22 ms (bf16).
  int64_t DepthFastRow(int64_t i) const {
    const int64_t per_batch = d * h, rest = i % per_batch;
    return (i / per_batch * d + rest % d) * h + rest / d;
  }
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

// 8 bfloat16 given as their bits, streamed as Store8 streams them.
M3VS_ALWAYS_INLINE void StoreBits8(c10::BFloat16* dst, V8h h, bool stream) {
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
  V8u high;
  RoundToBFloat16High<V8i>(v, high);
  StoreBits8(dst, __builtin_convertvector(high >> 16, V8h), stream);
}

// out[k] = element k of the 8 rows src, src + c, ..., src + 7 c (8 floats each).
M3VS_ALWAYS_INLINE void Transpose8x8(const float* src, int64_t c, V8f out[8]) {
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
    out[k] = __builtin_shufflevector(u[k], u[k + 4], 0, 1, 2, 3, 8, 9, 10, 11);
    out[k + 4] = __builtin_shufflevector(u[k], u[k + 4], 4, 5, 6, 7, 12, 13, 14, 15);
  }
}

template <typename OutT>
M3VS_ALWAYS_INLINE void Transpose8x8(
    const float* src, int64_t c, OutT* dst, int64_t stride, bool stream) {
  V8f out[8];
  Transpose8x8(src, c, out);
  for (int k = 0; k < 8; ++k) Store8(dst + k * stride, out[k], stream);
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
// The fixed-channel forward keeps its sums in registers, so its chunk only bounds the (chunk, C)
// variance tile that the transposes read: longer chunks stream longer runs of each output row
// (BM_CostVolumeKernel D=192: 65 ms at 32, 61 ms at 64; 8 took 98 ms, 160 63 ms).
constexpr int64_t kFixedRowChunk = 64;

// The fixed-channel forward (fused_cost_volume_fixed.cc): writes every row of p into out and
// returns true, or does nothing and returns false where it does not apply (C other than 16 or 32,
// pixel indices beyond int32, or a compiler without vector extensions).
bool ForwardFixed(const Problem<float>& p, float* out);
bool ForwardFixed(const Problem<float, c10::BFloat16>& p, c10::BFloat16* out);
// The fixed-channel backward of items [begin, end) (output rows p.DepthFastRow(i)) of the
// contiguous upstream gradient grad_out, added into grad (B, V, Hf, Wf, C) + sink as BackwardRow
// does; false (nothing done) where it does not apply.
bool BackwardFixed(
    const Problem<float>& p, const float* grad_out, int64_t begin, int64_t end, float* grad);
// The same from a bfloat16 upstream gradient (bf16 training), read as it is: converting the whole
// volume's gradient to float32 first took 18 ms and 503 MB at 640x512, D = 192.
bool BackwardFixed(const Problem<float>& p,
                   const c10::BFloat16* grad_out,
                   int64_t begin,
                   int64_t end,
                   float* grad);
// Whether BackwardFixed computes p (and so takes a bfloat16 gradient as it is).
bool BackwardFixedApplies(const Problem<float>& p);

}  // namespace m3vs::model::fused_kernel
