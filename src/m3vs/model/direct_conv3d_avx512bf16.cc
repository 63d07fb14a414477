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

}  // namespace m3vs::model::direct_conv
