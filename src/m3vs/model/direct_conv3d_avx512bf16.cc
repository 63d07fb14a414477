// DirectConv3d's bf16 rows for AVX-512 with BF16 (compiled with -mavx512f -mavx512bw -mavx512vl
// -mavx512bf16 -mfma; see direct_conv3d_kernel_impl.h): input channels in pairs, multiplied by
// vdpbf16ps. Called only where the CPU has all four.
#define M3VS_DIRECT_CONV_AVX512
#define M3VS_DIRECT_CONV_BF16
#include "m3vs/model/direct_conv3d_kernel_impl.h"

namespace m3vs::model::direct_conv {

void RunRowsAvx512Bf16(const Problem& p, int64_t begin, int64_t end) {
  RunRows<true>(p, begin, end);
}

namespace {

// 32 bf16 (bits) as float32: elements [0, 16) and [16, 32).
M3VS_DC_INLINE __m512 Low(__m512i v) {
  return _mm512_castsi512_ps(
      _mm512_slli_epi32(_mm512_cvtepu16_epi32(_mm512_castsi512_si256(v)), 16));
}
M3VS_DC_INLINE __m512 High(__m512i v) {
  return _mm512_castsi512_ps(
      _mm512_slli_epi32(_mm512_cvtepu16_epi32(_mm512_extracti64x4_epi64(v, 1)), 16));
}

// Outputs [2 i, 2 i + 2 count) of the interleave, count <= 16 (masked where fewer).
M3VS_DC_INLINE void Interleave16(
    uint16_t* out, const uint16_t* a, const uint16_t* b, int64_t count, bool add) {
  const __mmask16 in = count >= 16 ? __mmask16(0xffff) : __mmask16((1u << count) - 1u);
  const __mmask32 two =
      count >= 16 ? __mmask32(0xffffffffu) : __mmask32((1ull << (2 * count)) - 1u);
  __m512i v = Src<true>::Pairs(_mm256_maskz_loadu_epi16(in, a), _mm256_maskz_loadu_epi16(in, b));
  if (add) {
    const __m512i o = _mm512_maskz_loadu_epi16(two, out);
    const __m256i lo = Src<true>::Round(_mm512_add_ps(Low(o), Low(v)));
    const __m256i hi = Src<true>::Round(_mm512_add_ps(High(o), High(v)));
    v = _mm512_inserti64x4(_mm512_castsi256_si512(lo), hi, 1);
  }
  _mm512_mask_storeu_epi16(out, two, v);
}

}  // namespace

void InterleaveRowAvx512Bf16(
    uint16_t* out, const uint16_t* a, const uint16_t* b, int64_t n, bool add) {
  for (int64_t i = 0; i < n; i += 16) {
    Interleave16(out + 2 * i, a + i, b + i, n - i < 16 ? n - i : 16, add);
  }
}

void DeinterleaveRowAvx512Bf16(uint16_t* a, uint16_t* b, const uint16_t* in, int64_t n) {
  int64_t i = 0;
  for (; i + 16 <= n; i += 16) {
    // 32-bit lane l holds in[2 (i + l)] (low half) and in[2 (i + l) + 1] (high half).
    const __m512i v = _mm512_loadu_si512(in + 2 * i);
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(a + i), _mm512_cvtepi32_epi16(v));
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(b + i),
                        _mm512_cvtepi32_epi16(_mm512_srli_epi32(v, 16)));
  }
  for (; i < n; ++i) {
    a[i] = in[2 * i];
    b[i] = in[2 * i + 1];
  }
}

namespace {

// Lanes l of 32 with lo <= l < hi.
M3VS_DC_INLINE __mmask32 Lanes(int64_t lo, int64_t hi) {
  lo = lo < 0 ? 0 : lo;
  hi = hi > 32 ? 32 : hi;
  if (hi <= lo) return 0;
  return static_cast<__mmask32>(((uint64_t{1} << (hi - lo)) - 1) << lo);
}

// The lanes of outputs w .. w + 31 of a row: g those below wout; x[k] those of g whose input
// w + l + k - 1 lies inside x's row (the rest load zero, so a non-finite x past wout is never
// multiplied by a masked g).
struct Bf16Masks {
  __mmask32 x[3], g;
};
Bf16Masks Bf16MasksAt(const WeightGradProblem& p, int64_t w) {
  Bf16Masks m;
  m.g = Lanes(0, p.wout - w);
  for (int k = 0; k < 3; ++k) m.x[k] = Lanes(1 - w - k, p.win + 1 - w - k) & m.g;
  return m;
}

// acc[o][k] += g[o][w ..] . x[w + k - 1 ..], 16 pairs of adjacent outputs per vdpbf16ps.
template <int OCB, bool kMasked>
M3VS_DC_INLINE void Bf16WeightGradStep(const uint16_t* xrow,
                                       const uint16_t* grow,
                                       int64_t gc,
                                       int64_t w,
                                       const Bf16Masks& m,
                                       __m512 (&acc)[OCB][3]) {
  __m512i in[3];
  M3VS_DC_UNROLL
  for (int k = 0; k < 3; ++k) {
    const uint16_t* src = xrow + w + k - 1;
    in[k] = kMasked ? _mm512_maskz_loadu_epi16(m.x[k], src) : _mm512_loadu_si512(src);
  }
  M3VS_DC_UNROLL
  for (int o = 0; o < OCB; ++o) {
    const uint16_t* go = grow + o * gc + w;
    __m512i gv = kMasked ? _mm512_maskz_loadu_epi16(m.g, go) : _mm512_loadu_si512(go);
    asm("" : "+v"(gv));  // one load for its three products (see WeightGradStep)
    M3VS_DC_UNROLL
    for (int k = 0; k < 3; ++k) {
      acc[o][k] = _mm512_dpbf16_ps(
          acc[o][k], reinterpret_cast<__m512bh>(gv), reinterpret_cast<__m512bh>(in[k]));
    }
  }
}

// Rows [r0, r1) of g, input channel ic, taps (i, j, 0 .. 2), channels o0 .. o0 + OCB - 1.
template <int OCB>
void Bf16WeightGradTile(const WeightGradProblem& p,
                        int64_t r0,
                        int64_t r1,
                        int64_t ic,
                        int i,
                        int j,
                        int64_t o0,
                        double* dw) {
  __m512 acc[OCB][3];
  M3VS_DC_UNROLL
  for (int o = 0; o < OCB; ++o) {
    M3VS_DC_UNROLL
    for (int k = 0; k < 3; ++k) acc[o][k] = _mm512_setzero_ps();
  }
  const int64_t steps = (p.wout + 31) / 32;
  WeightGradRow row(p, r0);
  for (int64_t r = r0; r < r1; ++r, row.Next(p)) {
    int64_t x_at, g_at;
    if (!WeightGradRows(p, row, ic, i, j, o0, x_at, g_at)) continue;
    const uint16_t* xrow = p.x_bf16 + x_at;
    const uint16_t* grow = p.g_bf16 + g_at;
    for (int64_t s = 0; s < steps; ++s) {
      const int64_t w = 32 * s;
      if (w >= 1 && w + 33 <= p.win && w + 32 <= p.wout) {
        Bf16WeightGradStep<OCB, false>(xrow, grow, p.g_c, w, Bf16Masks{}, acc);
      } else {
        Bf16WeightGradStep<OCB, true>(xrow, grow, p.g_c, w, Bf16MasksAt(p, w), acc);
      }
    }
  }
  M3VS_DC_UNROLL
  for (int o = 0; o < OCB; ++o) {
    double* out = WeightGradTaps(p, dw, o0 + o, ic, i, j);  // p.kw is 3 here
    M3VS_DC_UNROLL
    for (int k = 0; k < 3; ++k) out[k] += _mm512_reduce_add_ps(acc[o][k]);
  }
}

// The blocks of WeightGradAvx512Bf16's loop (ForEachWeightGradTile).
struct Bf16Tiles {
  const WeightGradProblem& p;
  double* dw;
  template <int OCB>
  void Run(int64_t r0, int64_t r1, int64_t ic, int i, int j, int64_t o0) const {
    Bf16WeightGradTile<OCB>(p, r0, r1, ic, i, j, o0, dw);
  }
};

}  // namespace

void WeightGradAvx512Bf16(const WeightGradProblem& p, int64_t begin, int64_t end, double* dw) {
  ForEachWeightGradTile<8>(p, begin, end, Bf16Tiles{p, dw});
}

}  // namespace m3vs::model::direct_conv
