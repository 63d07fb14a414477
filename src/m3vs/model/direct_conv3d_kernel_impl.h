// The body of DirectConv3d's row kernel, included once per ISA by direct_conv3d_avx512.cc and
// direct_conv3d_avx2.cc after they define M3VS_DIRECT_CONV_AVX512 or M3VS_DIRECT_CONV_AVX2.
// Everything here has internal linkage, so the two ISAs' copies never meet at link time, and it
// calls nothing from the standard library (an inline function compiled for AVX-512 here could
// otherwise be the one the linker keeps for generic code).
//
// Design (docs/model.md "Direct 3-D convolution"): each call computes one output row
// (b, d, h) of a block of up to 8 output channels, in runs of WV vectors along W. The
// accumulators, OCB x WV vectors, stay in registers over the whole reduction (Cin x taps); each
// tap loads WV input vectors (shifted by the tap) and multiplies them by OCB broadcast weights.
// Zero padding and the row ends are masked loads and stores, so the input is read in place and
// never copied or padded. oneDNN instead pads the 8 output channels of conv0 to its 16-lane
// block and runs at a third of this machine's sgemm rate (BENCHMARKS.md).
#pragma once

#include <immintrin.h>

// GCC 12 reports its own _mm512_undefined_ps() idiom (inside _mm512_max_ps and
// _mm512_reduce_add_ps) as (maybe) uninitialized.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"
#endif

#include <cstdint>

#include "m3vs/model/direct_conv3d_kernel.h"

#define M3VS_DC_INLINE inline __attribute__((always_inline))
#define M3VS_DC_UNROLL _Pragma("GCC unroll 8")

namespace m3vs::model::direct_conv {
namespace {

#if defined(M3VS_DIRECT_CONV_AVX512)
struct Isa {
  using V = __m512;
  using M = __mmask16;
  static constexpr int kLanes = 16;
  // Vectors per run for a block of `ocb` channels: ocb x WV accumulators + WV inputs <= 32.
  static constexpr int Runs(int ocb) { return ocb >= 8 ? 3 : 6; }
  static M3VS_DC_INLINE V Zero() { return _mm512_setzero_ps(); }
  static M3VS_DC_INLINE V Set1(float a) { return _mm512_set1_ps(a); }
  static M3VS_DC_INLINE V Load(const float* p) { return _mm512_loadu_ps(p); }
  static M3VS_DC_INLINE V MaskLoad(const float* p, M m) { return _mm512_maskz_loadu_ps(m, p); }
  static M3VS_DC_INLINE V Fma(V a, V b, V c) { return _mm512_fmadd_ps(a, b, c); }
  static M3VS_DC_INLINE V Add(V a, V b) { return _mm512_add_ps(a, b); }
  static M3VS_DC_INLINE V Keep(V a, M m) { return _mm512_maskz_mov_ps(m, a); }  // 0 outside m
  // lo:hi = a[0], b[0], a[1], b[1], ... (the W-parity pair's interleave).
  static M3VS_DC_INLINE void Interleave(V a, V b, V& lo, V& hi) {
    const __m512i l = _mm512_setr_epi32(0, 16, 1, 17, 2, 18, 3, 19, 4, 20, 5, 21, 6, 22, 7, 23);
    const __m512i h =
        _mm512_setr_epi32(8, 24, 9, 25, 10, 26, 11, 27, 12, 28, 13, 29, 14, 30, 15, 31);
    lo = _mm512_permutex2var_ps(a, l, b);
    hi = _mm512_permutex2var_ps(a, h, b);
  }
  static M3VS_DC_INLINE V Relu(V a) { return _mm512_max_ps(a, Zero()); }
  static M3VS_DC_INLINE void Store(float* p, V a) { _mm512_storeu_ps(p, a); }
  static M3VS_DC_INLINE void MaskStore(float* p, M m, V a) { _mm512_mask_storeu_ps(p, m, a); }
  static M3VS_DC_INLINE float Sum(V a) { return _mm512_reduce_add_ps(a); }
  // Weight gradient: output channels per block, ocb x 3 sums + 3 inputs + 1 upstream <= 32.
  static constexpr int kWeightGradBlock = 8;
  // Lanes shift + l of the concatenation lo:hi (lo first), l = 0 .. 15.
  static constexpr bool kAlign = true;
  template <int kShift>
  static M3VS_DC_INLINE V AlignRight(V hi, V lo) {
    return _mm512_castsi512_ps(
        _mm512_alignr_epi32(_mm512_castps_si512(hi), _mm512_castps_si512(lo), kShift));
  }
  // Lanes l with lo <= l < hi.
  static M3VS_DC_INLINE M Mask(int64_t lo, int64_t hi) {
    lo = lo < 0 ? 0 : lo;
    hi = hi > kLanes ? kLanes : hi;
    if (hi <= lo) return 0;
    const uint32_t upto_hi = (1u << hi) - 1u, below_lo = (1u << lo) - 1u;
    return static_cast<M>(upto_hi & ~below_lo);
  }
};
#elif defined(M3VS_DIRECT_CONV_AVX2)
struct Isa {
  using V = __m256;
  using M = __m256i;
  static constexpr int kLanes = 8;
  // 16 registers: ocb x WV accumulators + WV inputs + one broadcast.
  static constexpr int Runs(int ocb) { return ocb >= 8 ? 1 : ocb >= 4 ? 2 : 4; }
  static M3VS_DC_INLINE V Zero() { return _mm256_setzero_ps(); }
  static M3VS_DC_INLINE V Set1(float a) { return _mm256_set1_ps(a); }
  static M3VS_DC_INLINE V Load(const float* p) { return _mm256_loadu_ps(p); }
  static M3VS_DC_INLINE V MaskLoad(const float* p, M m) { return _mm256_maskload_ps(p, m); }
  static M3VS_DC_INLINE V Fma(V a, V b, V c) { return _mm256_fmadd_ps(a, b, c); }
  static M3VS_DC_INLINE V Add(V a, V b) { return _mm256_add_ps(a, b); }
  static M3VS_DC_INLINE V Keep(V a, M m) { return _mm256_and_ps(a, _mm256_castsi256_ps(m)); }
  static M3VS_DC_INLINE void Interleave(V a, V b, V& lo, V& hi) {
    const __m256 l = _mm256_unpacklo_ps(a, b), h = _mm256_unpackhi_ps(a, b);
    lo = _mm256_permute2f128_ps(l, h, 0x20);
    hi = _mm256_permute2f128_ps(l, h, 0x31);
  }
  static M3VS_DC_INLINE V Relu(V a) { return _mm256_max_ps(a, Zero()); }
  static M3VS_DC_INLINE void Store(float* p, V a) { _mm256_storeu_ps(p, a); }
  static M3VS_DC_INLINE void MaskStore(float* p, M m, V a) { _mm256_maskstore_ps(p, m, a); }
  static M3VS_DC_INLINE float Sum(V a) {
    __m128 s = _mm_add_ps(_mm256_castps256_ps128(a), _mm256_extractf128_ps(a, 1));
    s = _mm_hadd_ps(s, s);
    return _mm_cvtss_f32(_mm_hadd_ps(s, s));
  }
  // 16 registers: ocb x 3 sums + 3 inputs + 1 upstream.
  static constexpr int kWeightGradBlock = 4;
  // No cheap whole-register lane shift in AVX2: the three taps load their own vectors.
  static constexpr bool kAlign = false;
  template <int kShift>
  static M3VS_DC_INLINE V AlignRight(V, V lo) {
    return lo;
  }
  static M3VS_DC_INLINE M Mask(int64_t lo, int64_t hi) {
    lo = lo < 0 ? 0 : (lo > kLanes ? kLanes : lo);
    hi = hi < 0 ? 0 : (hi > kLanes ? kLanes : hi);
    const __m256i lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    const __m256i ge_lo = _mm256_cmpgt_epi32(lane, _mm256_set1_epi32(static_cast<int>(lo) - 1));
    const __m256i lt_hi = _mm256_cmpgt_epi32(_mm256_set1_epi32(static_cast<int>(hi)), lane);
    return _mm256_and_si256(ge_lo, lt_hi);
  }
};
#else
#error "define M3VS_DIRECT_CONV_AVX512 or M3VS_DIRECT_CONV_AVX2 before including this file"
#endif

constexpr int kL = Isa::kLanes;

// What Run reads and writes: float32 lanes (Src<false>), or (M3VS_DIRECT_CONV_BF16, AVX-512 with
// BF16) pairs of bf16 input channels per 32-bit lane (Src<true>), each vdpbf16ps doing the
// multiply-adds of both channels. The sums are float32 either way.
template <bool kBf16>
struct Src {
  using T = float;  // x's and y's elements
  using W = float;  // a packed weight
  using V = typename Isa::V;
  static constexpr int kChannels = 1;  // input channels per lane
  static M3VS_DC_INLINE const T* X(const Problem& p) { return p.x; }
  static M3VS_DC_INLINE const W* Weights(const Problem& p) { return p.weights; }
  static M3VS_DC_INLINE T* Y(const Problem& p) { return p.y; }
  static M3VS_DC_INLINE V Load(const T* row, int64_t) { return Isa::Load(row); }
  static M3VS_DC_INLINE V MaskLoad(const T* row, int64_t, typename Isa::M m) {
    return Isa::MaskLoad(row, m);
  }
  static M3VS_DC_INLINE V Broadcast(W w) { return Isa::Set1(w); }
  static M3VS_DC_INLINE typename Isa::V Mac(V in, V wb, typename Isa::V acc) {
    return Isa::Fma(in, wb, acc);
  }
  template <int kShift>
  static M3VS_DC_INLINE V AlignRight(V hi, V lo) {
    return Isa::template AlignRight<kShift>(hi, lo);
  }
  static M3VS_DC_INLINE void Store(T* p, typename Isa::V a) { Isa::Store(p, a); }
  static M3VS_DC_INLINE void MaskStore(T* p, typename Isa::M m, typename Isa::V a) {
    Isa::MaskStore(p, m, a);
  }
  // Outputs r0[l] at dst[2 l] and r1[l] at dst[2 l + 1] for l < n (or added to them).
  static M3VS_DC_INLINE void StorePair(T* dst, V r0, V r1, int64_t n, bool add) {
    V lo, hi;
    Isa::Interleave(r0, r1, lo, hi);
    if (n >= kL) {
      if (add) {
        lo = Isa::Add(lo, Isa::Load(dst));
        hi = Isa::Add(hi, Isa::Load(dst + kL));
      }
      Isa::Store(dst, lo);
      Isa::Store(dst + kL, hi);
      return;
    }
    const typename Isa::M m0 = Isa::Mask(0, 2 * n), m1 = Isa::Mask(0, 2 * n - kL);
    if (add) {
      lo = Isa::Add(lo, Isa::MaskLoad(dst, m0));
      hi = Isa::Add(hi, Isa::MaskLoad(dst + kL, m1));
    }
    Isa::MaskStore(dst, m0, lo);
    Isa::MaskStore(dst + kL, m1, hi);
  }
};

#if defined(M3VS_DIRECT_CONV_BF16)
template <>
struct Src<true> {
  using T = uint16_t;  // bf16 bits
  using W = uint32_t;  // bf16 bits of w[o, 2c] (low) and w[o, 2c + 1] (high)
  using V = __m512i;   // lane l: bf16 of channel 2c (low half) and 2c + 1 (high half)
  static constexpr int kChannels = 2;
  static M3VS_DC_INLINE const T* X(const Problem& p) { return p.x16; }
  static M3VS_DC_INLINE const W* Weights(const Problem& p) { return p.weight_pairs; }
  static M3VS_DC_INLINE T* Y(const Problem& p) { return p.y16; }
  // 16 lanes of channel 2c (even) and of 2c + 1 (odd, x_c further): 16-bit elements 2l and
  // 2l + 1 of the result are lane l of each.
  static M3VS_DC_INLINE V Pairs(__m256i even, __m256i odd) {
    // 32-bit lane l of the index: 16-bit elements l (of even) and 32 + l (of odd).
    const __m512i lane = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
    const __m512i index =
        _mm512_or_si512(lane, _mm512_slli_epi32(_mm512_add_epi32(lane, _mm512_set1_epi32(32)), 16));
    return _mm512_permutex2var_epi16(
        _mm512_zextsi256_si512(even), index, _mm512_zextsi256_si512(odd));
  }
  static M3VS_DC_INLINE V Load(const T* row, int64_t xc) {
    return Pairs(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(row)),
                 _mm256_loadu_si256(reinterpret_cast<const __m256i*>(row + xc)));
  }
  static M3VS_DC_INLINE V MaskLoad(const T* row, int64_t xc, __mmask16 m) {
    return Pairs(_mm256_maskz_loadu_epi16(m, row), _mm256_maskz_loadu_epi16(m, row + xc));
  }
  static M3VS_DC_INLINE V Broadcast(W w) { return _mm512_set1_epi32(static_cast<int>(w)); }
  static M3VS_DC_INLINE __m512 Mac(V in, V wb, __m512 acc) {
    return _mm512_dpbf16_ps(acc, reinterpret_cast<__m512bh>(in), reinterpret_cast<__m512bh>(wb));
  }
  template <int kShift>
  static M3VS_DC_INLINE V AlignRight(V hi, V lo) {
    return _mm512_alignr_epi32(hi, lo, kShift);
  }
  // Rounded to nearest even, as ATen's float -> bf16 conversion.
  static M3VS_DC_INLINE __m256i Round(__m512 a) {
    return reinterpret_cast<__m256i>(_mm512_cvtneps_pbh(a));
  }
  static M3VS_DC_INLINE void Store(T* p, __m512 a) {
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(p), Round(a));
  }
  static M3VS_DC_INLINE void MaskStore(T* p, __mmask16 m, __m512 a) {
    _mm256_mask_storeu_epi16(p, m, Round(a));
  }
  static M3VS_DC_INLINE __m512 Widen(__m256i bits) {
    return _mm512_castsi512_ps(_mm512_slli_epi32(_mm512_cvtepu16_epi32(bits), 16));
  }
  // As Src<false>'s: each parity rounded to bf16 first (as DirectConv3d's y), an add in float32
  // rounded once (as ATen's bf16 add).
  static M3VS_DC_INLINE void StorePair(T* dst, __m512 r0, __m512 r1, int64_t n, bool add) {
    __m512 lo, hi;
    Isa::Interleave(Widen(Round(r0)), Widen(Round(r1)), lo, hi);
    const __mmask16 m0 = Isa::Mask(0, 2 * n), m1 = Isa::Mask(0, 2 * n - kL);
    if (add) {
      lo = _mm512_add_ps(lo, Widen(_mm256_maskz_loadu_epi16(m0, dst)));
      hi = _mm512_add_ps(hi, Widen(_mm256_maskz_loadu_epi16(m1, dst + kL)));
    }
    _mm256_mask_storeu_epi16(dst, m0, Round(lo));
    _mm256_mask_storeu_epi16(dst + kL, m1, Round(hi));
  }
};
#endif

// The WV + 2 vectors of inputs w0 + (u - 1) kL, u = 0 .. WV + 1, of one input row that the
// three-tap rows load at multiples of the lanes and shift in registers (Run's kShifted, RunRowsK3):
// the lanes inside [0, win), their loads (a pair's second channel xc_next further in bf16; masked
// where kMasked) and their prefetch `ahead` elements further.
template <int WV>
M3VS_DC_INLINE void RowMasks(const Problem& p, int64_t w0, typename Isa::M (&amask)[WV + 2]) {
  M3VS_DC_UNROLL
  for (int u = 0; u < WV + 2; ++u) {
    const int64_t s = w0 + (u - 1) * kL;
    amask[u] = Isa::Mask(-s, p.win - s);
  }
}
template <int WV, bool kMasked, bool kBf16>
M3VS_DC_INLINE void LoadRow(const typename Src<kBf16>::T* row,
                            int64_t xc_next,
                            const typename Isa::M (&amask)[WV + 2],
                            typename Src<kBf16>::V (&a)[WV + 2]) {
  M3VS_DC_UNROLL
  for (int u = 0; u < WV + 2; ++u) {
    if constexpr (kMasked) {
      a[u] = Src<kBf16>::MaskLoad(row + (u - 1) * kL, xc_next, amask[u]);
    } else {
      a[u] = Src<kBf16>::Load(row + (u - 1) * kL, xc_next);
    }
  }
}
template <int WV, bool kBf16>
M3VS_DC_INLINE void PrefetchRow(const typename Src<kBf16>::T* row, int64_t xc_next, int64_t ahead) {
  M3VS_DC_UNROLL
  for (int u = 0; u < WV + 2; ++u) {
    __builtin_prefetch(row + ahead + (u - 1) * kL, 0, 2);
    if constexpr (kBf16) __builtin_prefetch(row + xc_next + ahead + (u - 1) * kL, 0, 2);
  }
}

// One run of WV vectors of a block of OCB channels: outputs w0 .. w0 + WV * kL - 1 of row
// (d, h). x: batch b's input; w: the block's packed weights [ic][i][j][k][o] (bf16: [c][...]
// per channel pair); bias: the block's first channel's bias or nullptr; y: output (b, oc0, d, h,
// 0); yc: y's channel stride. kMasked: some lane of the run reads outside the input row or
// writes past wout. kShifted (Problem::TapsK3): the three taps along W read one set of WV + 2
// vectors, loaded at multiples of the lanes from w0 - kL, and shifted by one lane either way in
// registers (AlignRight), instead of two thirds of the loads straddling cache lines. kPairs
// (Problem::pairs): channels 2c + q are a W-parity pair, stored interleaved (yc: y's channel
// stride there, in dst channels).
template <int OCB, int WV, bool kMasked, bool kShifted, bool kBf16, bool kPairs>
M3VS_DC_INLINE void Run(const Problem& p,
                        const typename Src<kBf16>::T* x,
                        const typename Src<kBf16>::W* w,
                        const float* bias,
                        typename Src<kBf16>::T* y,
                        int64_t yc,
                        int64_t d,
                        int64_t h,
                        int64_t w0) {
  using S = Src<kBf16>;
  using In = typename S::V;
  typename Isa::V acc[OCB][WV];
  M3VS_DC_UNROLL
  for (int o = 0; o < OCB; ++o) {
    const typename Isa::V init = bias ? Isa::Set1(bias[o]) : Isa::Zero();
    M3VS_DC_UNROLL
    for (int v = 0; v < WV; ++v) acc[o][v] = init;
  }
  // mask[k][v]: lanes of vector v whose input w0 + v kL + l + k - pw lies in [0, win) and
  // whose output lies below wout.
  typename Isa::M mask[3][WV];
  typename Isa::M amask[WV + 2];  // kShifted: lanes of a[u] inside [0, win)
  if constexpr (kMasked && kShifted) {
    RowMasks<WV>(p, w0, amask);
  } else if constexpr (kMasked) {
    for (int k = 0; k < p.kw; ++k) {
      M3VS_DC_UNROLL
      for (int v = 0; v < WV; ++v) {
        const int64_t s = w0 + v * kL + k - p.pw, out_end = p.wout - w0 - v * kL;
        const int64_t in_end = p.win - s;
        mask[k][v] = Isa::Mask(-s, in_end < out_end ? in_end : out_end);
      }
    }
  }
  if constexpr (kPairs) {  // the dst lines that the store reads (or owns) at the end
    M3VS_DC_UNROLL
    for (int c = 0; c < OCB / 2; ++c) {
      M3VS_DC_UNROLL
      for (int v = 0; v < 2 * WV; ++v) __builtin_prefetch(y + c * yc + 2 * w0 + v * kL, 1, 3);
    }
  }
  const int taps = p.kd * p.kh * p.kw;
  const int64_t xc_next = kBf16 ? p.x_c : 0;  // the pair's second channel
  for (int64_t ic = 0; ic < p.cin; ic += S::kChannels) {
    const typename S::T* xc = x + ic * p.x_c;
    const typename S::W* wc = w + ic / S::kChannels * taps * OCB;
    for (int i = 0; i < p.kd; ++i) {
      const int64_t id = d + i - p.pd;
      if (id < 0 || id >= p.din) continue;
      for (int j = 0; j < p.kh; ++j) {
        const int64_t ih = h + j - p.ph;
        if (ih < 0 || ih >= p.hin) continue;
        const typename S::T* row = xc + id * p.x_d + ih * p.x_h + w0;
        const typename S::W* wt = wc + (i * p.kh + j) * p.kw * OCB;
        // The row that the next work item (or row) reads first where this one read its last
        // tap: into L2 now, one item ahead. Too many rows are in flight for the hardware
        // prefetchers to follow (Cin x taps), and without this conv0 waits on memory.
        if (p.prefetch_stride != 0 && (p.tile_h >= p.hout ? j == p.kh - 1 : i == p.kd - 1)) {
          PrefetchRow<WV, kBf16>(row, xc_next, p.prefetch_stride);
        }
        if constexpr (kShifted) {
          In a[WV + 2];  // a[u]: inputs w0 + (u - 1) kL ...
          LoadRow<WV, kMasked, kBf16>(row, xc_next, amask, a);
          M3VS_DC_UNROLL
          for (int o = 0; o < OCB; ++o) {  // tap 1: inputs w
            const In wb = S::Broadcast(wt[OCB + o]);
            M3VS_DC_UNROLL
            for (int v = 0; v < WV; ++v) acc[o][v] = S::Mac(a[v + 1], wb, acc[o][v]);
          }
          In s[WV];
          M3VS_DC_UNROLL
          for (int v = 0; v < WV; ++v) s[v] = S::template AlignRight<kL - 1>(a[v + 1], a[v]);
          M3VS_DC_UNROLL
          for (int o = 0; o < OCB; ++o) {  // tap 0: inputs w - 1
            const In wb = S::Broadcast(wt[o]);
            M3VS_DC_UNROLL
            for (int v = 0; v < WV; ++v) acc[o][v] = S::Mac(s[v], wb, acc[o][v]);
          }
          M3VS_DC_UNROLL
          for (int v = 0; v < WV; ++v) s[v] = S::template AlignRight<1>(a[v + 2], a[v + 1]);
          M3VS_DC_UNROLL
          for (int o = 0; o < OCB; ++o) {  // tap 2: inputs w + 1
            const In wb = S::Broadcast(wt[2 * OCB + o]);
            M3VS_DC_UNROLL
            for (int v = 0; v < WV; ++v) acc[o][v] = S::Mac(s[v], wb, acc[o][v]);
          }
          continue;
        }
        if constexpr (kPairs) {  // taps w (every channel) and w + 1 (parity 1's only)
          M3VS_DC_UNROLL
          for (int k = 0; k < 2; ++k) {
            In in[WV];
            M3VS_DC_UNROLL
            for (int v = 0; v < WV; ++v) {
              if constexpr (kMasked) {
                in[v] = S::MaskLoad(row + k + v * kL, xc_next, mask[k][v]);
              } else {
                in[v] = S::Load(row + k + v * kL, xc_next);
              }
            }
            M3VS_DC_UNROLL
            for (int o = k; o < OCB; o += 1 + k) {
              const In wb = S::Broadcast(wt[k * OCB + o]);
              M3VS_DC_UNROLL
              for (int v = 0; v < WV; ++v) acc[o][v] = S::Mac(in[v], wb, acc[o][v]);
            }
          }
          continue;
        }
        for (int k = 0; k < p.kw; ++k) {
          // Lane 0 of vector 0 of tap k; masked lanes never load.
          const typename S::T* tap = row + k - p.pw;
          In in[WV];
          M3VS_DC_UNROLL
          for (int v = 0; v < WV; ++v) {
            if constexpr (kMasked) {
              in[v] = S::MaskLoad(tap + v * kL, xc_next, mask[k][v]);
            } else {
              in[v] = S::Load(tap + v * kL, xc_next);
            }
          }
          M3VS_DC_UNROLL
          for (int o = 0; o < OCB; ++o) {
            const In wb = S::Broadcast(wt[k * OCB + o]);
            M3VS_DC_UNROLL
            for (int v = 0; v < WV; ++v) acc[o][v] = S::Mac(in[v], wb, acc[o][v]);
          }
        }
      }
    }
  }
  if constexpr (kPairs) {
    M3VS_DC_UNROLL
    for (int c = 0; c < OCB / 2; ++c) {
      M3VS_DC_UNROLL
      for (int v = 0; v < WV; ++v) {
        const typename Isa::V r0 = p.relu ? Isa::Relu(acc[2 * c][v]) : acc[2 * c][v];
        const typename Isa::V r1 = p.relu ? Isa::Relu(acc[2 * c + 1][v]) : acc[2 * c + 1][v];
        const int64_t n = kMasked ? p.wout - w0 - v * kL : kL;
        S::StorePair(y + c * yc + 2 * (w0 + v * kL), r0, r1, n, p.dst_add);
      }
    }
    return;
  }
  M3VS_DC_UNROLL
  for (int o = 0; o < OCB; ++o) {
    M3VS_DC_UNROLL
    for (int v = 0; v < WV; ++v) {
      const typename Isa::V r = p.relu ? Isa::Relu(acc[o][v]) : acc[o][v];
      typename S::T* dst = y + o * yc + w0 + v * kL;
      if (!kMasked || w0 + (v + 1) * kL <= p.wout) {
        S::Store(dst, r);
      } else {
        S::MaskStore(dst, Isa::Mask(0, p.wout - w0 - v * kL), r);
      }
    }
  }
}

template <int OCB, int WV, bool kBf16, bool kPairs>
M3VS_DC_INLINE void RunAny(const Problem& p,
                           const typename Src<kBf16>::T* x,
                           const typename Src<kBf16>::W* w,
                           const float* bias,
                           typename Src<kBf16>::T* y,
                           int64_t yc,
                           int64_t d,
                           int64_t h,
                           int64_t w0) {
  if constexpr (!kPairs) {
    if (Isa::kAlign && p.TapsK3()) {  // whole vectors from w0 - kL to w0 + (WV + 1) kL
      if (w0 - kL >= 0 && w0 + (WV + 1) * kL <= p.win && w0 + WV * kL <= p.wout) {
        Run<OCB, WV, false, true, kBf16, false>(p, x, w, bias, y, yc, d, h, w0);
      } else {
        Run<OCB, WV, true, true, kBf16, false>(p, x, w, bias, y, yc, d, h, w0);
      }
      return;
    }
  }
  // Unmasked only when every lane reads inside the row and writes below wout.
  const bool inside =
      w0 - p.pw >= 0 && w0 + WV * kL - 1 + (p.kw - 1) - p.pw < p.win && w0 + WV * kL <= p.wout;
  if (inside) {
    Run<OCB, WV, false, false, kBf16, kPairs>(p, x, w, bias, y, yc, d, h, w0);
  } else {
    Run<OCB, WV, true, false, kBf16, kPairs>(p, x, w, bias, y, yc, d, h, w0);
  }
}

// Outputs [w_begin, w_end) of row (b, d, h) of block n (w_begin a multiple of the lanes): runs of
// Runs(OCB) vectors, then single vectors.
template <int OCB, bool kBf16, bool kPairs>
void Row(const Problem& p, int n, int64_t b, int64_t d, int64_t h, int64_t w_begin, int64_t w_end) {
  using S = Src<kBf16>;
  constexpr int kRun = Isa::Runs(OCB);
  const typename S::T* x = S::X(p) + b * p.x_b;
  const typename S::W* w = S::Weights(p) + p.block_offset[n];
  const int64_t oc0 = p.block_oc0[n];
  const float* bias = p.bias ? p.bias + oc0 : nullptr;
  int64_t yc = p.dout * p.hout * p.wout;
  typename S::T* y = S::Y(p) + b * p.cout * yc + oc0 * yc + (d * p.hout + h) * p.wout;
  if constexpr (kPairs) {  // dst channel oc0 / 2, row (2d + pa, 2h + pp)
    yc = 8 * p.dout * p.hout * p.wout;
    y = S::Y(p) + (b * (p.cout / 2) + oc0 / 2) * yc +
        ((2 * d + p.pa) * 2 * p.hout + 2 * h + p.pp) * 2 * p.wout;
  }
  const int64_t vectors = (w_end + kL - 1) / kL;
  int64_t v = w_begin / kL;
  for (; v + kRun <= vectors; v += kRun) {
    RunAny<OCB, kRun, kBf16, kPairs>(p, x, w, bias, y, yc, d, h, v * kL);
  }
  if constexpr (kRun > 3) {  // the rest in pairs: prob (8 -> 1) 50 -> 75 GFLOP/s at 640x512
    for (; v + 2 <= vectors; v += 2)
      RunAny<OCB, 2, kBf16, kPairs>(p, x, w, bias, y, yc, d, h, v * kL);
  }
  for (; v < vectors; ++v) RunAny<OCB, 1, kBf16, kPairs>(p, x, w, bias, y, yc, d, h, v * kL);
}

// A single output channel (prob's 8 -> 1) with three taps along W (Problem::TapsK3), kR output
// rows h0 .. h0 + kR - 1 at once: each input row is loaded and shifted once and feeds every
// output row whose taps along H read it (kR + kh - 1 input rows for kR outputs, not kR x kh).
// One channel makes Run load and shift kh input rows per 3 x WV multiply-adds, and the shifts
// bound it (prob at 640x512: 145 GFLOP/s, a third of conv0's rate).
template <int kR, int WV, bool kMasked, bool kBf16>
M3VS_DC_INLINE void RunRowsK3(const Problem& p,
                              const typename Src<kBf16>::T* x,
                              const typename Src<kBf16>::W* w,
                              const float* bias,
                              typename Src<kBf16>::T* y,
                              int64_t d,
                              int64_t h0,
                              int64_t w0) {
  using S = Src<kBf16>;
  using In = typename S::V;
  typename Isa::V acc[kR][WV];
  M3VS_DC_UNROLL
  for (int r = 0; r < kR; ++r) {
    const typename Isa::V init = bias ? Isa::Set1(bias[0]) : Isa::Zero();
    M3VS_DC_UNROLL
    for (int v = 0; v < WV; ++v) acc[r][v] = init;
  }
  typename Isa::M amask[WV + 2];  // kMasked: lanes of a[u] inside [0, win)
  if constexpr (kMasked) RowMasks<WV>(p, w0, amask);
  const int taps = p.kd * p.kh * 3;
  const int64_t xc_next = kBf16 ? p.x_c : 0;
  for (int64_t ic = 0; ic < p.cin; ic += S::kChannels) {
    const typename S::T* xc = x + ic * p.x_c;
    const typename S::W* wc = w + ic / S::kChannels * taps;
    for (int i = 0; i < p.kd; ++i) {
      const int64_t id = d + i - p.pd;
      if (id < 0 || id >= p.din) continue;
      for (int64_t ih = h0 - p.ph; ih < h0 + kR - 1 + p.kh - p.ph; ++ih) {
        if (ih < 0 || ih >= p.hin) continue;
        const typename S::T* row = xc + id * p.x_d + ih * p.x_h + w0;
        // As Run's prefetch: whole planes fetch the rows that the next kR output rows read and
        // these do not (kR rows ahead of the last kR read here), smaller tiles the next item's
        // plane. Without it the whole-volume prob (training) waited on memory: 10.9 -> 18.9 ms.
        const bool planes = p.tile_h >= p.hout;
        if (p.prefetch_stride != 0 &&
            (planes ? ih + kR > h0 + kR - 2 + p.kh - p.ph : i == p.kd - 1)) {
          PrefetchRow<WV, kBf16>(row, xc_next, planes ? kR * p.x_h : p.prefetch_stride);
        }
        In a[WV + 2];  // a[u]: inputs w0 + (u - 1) kL ...
        LoadRow<WV, kMasked, kBf16>(row, xc_next, amask, a);
        In left[WV], right[WV];  // inputs w - 1 and w + 1
        M3VS_DC_UNROLL
        for (int v = 0; v < WV; ++v) {
          left[v] = S::template AlignRight<kL - 1>(a[v + 1], a[v]);
          right[v] = S::template AlignRight<1>(a[v + 2], a[v + 1]);
        }
        M3VS_DC_UNROLL
        for (int r = 0; r < kR; ++r) {
          const int64_t j = ih - (h0 + r) + p.ph;  // output row h0 + r's tap along H
          if (j < 0 || j >= p.kh) continue;
          const typename S::W* wt = wc + (i * p.kh + j) * 3;
          const In w0b = S::Broadcast(wt[0]), w1b = S::Broadcast(wt[1]), w2b = S::Broadcast(wt[2]);
          M3VS_DC_UNROLL
          for (int v = 0; v < WV; ++v) {
            acc[r][v] = S::Mac(left[v], w0b, acc[r][v]);
            acc[r][v] = S::Mac(a[v + 1], w1b, acc[r][v]);
            acc[r][v] = S::Mac(right[v], w2b, acc[r][v]);
          }
        }
      }
    }
  }
  M3VS_DC_UNROLL
  for (int r = 0; r < kR; ++r) {
    M3VS_DC_UNROLL
    for (int v = 0; v < WV; ++v) {
      const typename Isa::V out = p.relu ? Isa::Relu(acc[r][v]) : acc[r][v];
      typename S::T* dst = y + r * p.wout + w0 + v * kL;
      if (!kMasked || w0 + (v + 1) * kL <= p.wout) {
        S::Store(dst, out);
      } else {
        S::MaskStore(dst, Isa::Mask(0, p.wout - w0 - v * kL), out);
      }
    }
  }
}

template <int N>
struct Vectors {
  static constexpr int value = N;
};

// Output rows [h0, h0 + kR) of the single-channel problem, outputs [w_begin, w_end): runs of 4
// vectors, then single ones (unmasked only where every lane reads inside the row).
template <int kR, bool kBf16>
void RowsK3(const Problem& p, int64_t b, int64_t d, int64_t h0, int64_t w_begin, int64_t w_end) {
  using S = Src<kBf16>;
  const typename S::T* x = S::X(p) + b * p.x_b;
  const typename S::W* w = S::Weights(p) + p.block_offset[0];
  typename S::T* y = S::Y(p) + b * p.cout * p.dout * p.hout * p.wout + (d * p.hout + h0) * p.wout;
  const int64_t vectors = (w_end + kL - 1) / kL;
  auto run = [&](auto wv, int64_t v) {
    constexpr int kWV = decltype(wv)::value;
    const int64_t w0 = v * kL;
    if (w0 - kL >= 0 && w0 + (kWV + 1) * kL <= p.win && w0 + kWV * kL <= p.wout) {
      RunRowsK3<kR, kWV, false, kBf16>(p, x, w, p.bias, y, d, h0, w0);
    } else {
      RunRowsK3<kR, kWV, true, kBf16>(p, x, w, p.bias, y, d, h0, w0);
    }
  };
  int64_t v = w_begin / kL;
  for (; v + 4 <= vectors; v += 4) run(Vectors<4>{}, v);
  for (; v < vectors; ++v) run(Vectors<1>{}, v);
}

// Whether RowsK3 computes p's rows: one output channel, three taps along W with padding 1, and
// in-register lane shifts (AVX-512).
inline bool UsesRowsK3(const Problem& p) {
  return Isa::kAlign && p.nblocks == 1 && p.block_size[0] == 1 && p.TapsK3() && !p.pairs;
}

// Work items [begin, end) (Problem::Items): one tile of one plane each, every block.
template <bool kBf16, bool kPairs>
void RunRowsOf(const Problem& p, int64_t begin, int64_t end) {
  const int64_t tiles_w = p.TilesW(), tiles_h = p.TilesH();
  for (int64_t r = begin; r < end; ++r) {
    const int64_t d = r % p.dout, th = (r / p.dout) % tiles_h;
    const int64_t tw = (r / (p.dout * tiles_h)) % tiles_w, b = r / (p.dout * tiles_h * tiles_w);
    const int64_t w0 = tw * p.tile_w, w1 = w0 + p.tile_w < p.wout ? w0 + p.tile_w : p.wout;
    const int64_t h1 = (th + 1) * p.tile_h < p.hout ? (th + 1) * p.tile_h : p.hout;
    int64_t h = th * p.tile_h;
    if constexpr (!kPairs) {
      if (UsesRowsK3(p)) {  // three output rows at a time, then the rest one by one
        for (; h + 3 <= h1; h += 3) RowsK3<3, kBf16>(p, b, d, h, w0, w1);
      }
    }
    for (; h < h1; ++h) {
      for (int n = 0; n < p.nblocks; ++n) {
        switch (p.block_size[n]) {
          case 8:
            Row<8, kBf16, kPairs>(p, n, b, d, h, w0, w1);
            break;
          case 4:
            Row<4, kBf16, kPairs>(p, n, b, d, h, w0, w1);
            break;
          case 2:
            Row<2, kBf16, kPairs>(p, n, b, d, h, w0, w1);
            break;
          default:  // a parity pair's blocks are even
            if constexpr (!kPairs) Row<1, kBf16, false>(p, n, b, d, h, w0, w1);
            break;
        }
      }
    }
  }
}

template <bool kBf16>
void RunRows(const Problem& p, int64_t begin, int64_t end) {
  if (p.pairs) {
    RunRowsOf<kBf16, true>(p, begin, end);
  } else {
    RunRowsOf<kBf16, false>(p, begin, end);
  }
}

}  // namespace
}  // namespace m3vs::model::direct_conv
