// The body of InterleaveRow (direct_conv3d_kernel.h), included once per ISA after
// direct_conv3d_kernel_impl.h defined M3VS_DIRECT_CONV_AVX512 or M3VS_DIRECT_CONV_AVX2.
#pragma once

#include <immintrin.h>

#include <cstdint>

namespace m3vs::model::direct_conv {
namespace {

void InterleaveRow(float* out, const float* a, const float* b, int64_t n, bool add) {
  int64_t i = 0;
#if defined(M3VS_DIRECT_CONV_AVX512)
  const __m512i lo = _mm512_setr_epi32(0, 16, 1, 17, 2, 18, 3, 19, 4, 20, 5, 21, 6, 22, 7, 23);
  const __m512i hi =
      _mm512_setr_epi32(8, 24, 9, 25, 10, 26, 11, 27, 12, 28, 13, 29, 14, 30, 15, 31);
  for (; i + 16 <= n; i += 16) {
    const __m512 va = _mm512_loadu_ps(a + i), vb = _mm512_loadu_ps(b + i);
    __m512 first = _mm512_permutex2var_ps(va, lo, vb), second = _mm512_permutex2var_ps(va, hi, vb);
    if (add) {
      first = _mm512_add_ps(first, _mm512_loadu_ps(out + 2 * i));
      second = _mm512_add_ps(second, _mm512_loadu_ps(out + 2 * i + 16));
    }
    _mm512_storeu_ps(out + 2 * i, first);
    _mm512_storeu_ps(out + 2 * i + 16, second);
  }
#else
  for (; i + 8 <= n; i += 8) {
    const __m256 va = _mm256_loadu_ps(a + i), vb = _mm256_loadu_ps(b + i);
    const __m256 l = _mm256_unpacklo_ps(va, vb), h = _mm256_unpackhi_ps(va, vb);
    __m256 first = _mm256_permute2f128_ps(l, h, 0x20), second = _mm256_permute2f128_ps(l, h, 0x31);
    if (add) {
      first = _mm256_add_ps(first, _mm256_loadu_ps(out + 2 * i));
      second = _mm256_add_ps(second, _mm256_loadu_ps(out + 2 * i + 8));
    }
    _mm256_storeu_ps(out + 2 * i, first);
    _mm256_storeu_ps(out + 2 * i + 8, second);
  }
#endif
  for (; i < n; ++i) {
    out[2 * i] = add ? out[2 * i] + a[i] : a[i];
    out[2 * i + 1] = add ? out[2 * i + 1] + b[i] : b[i];
  }
}

// The inverse: a[i] = in[2 i], b[i] = in[2 i + 1] for i < n (the gradient of the interleave).
void DeinterleaveRow(float* a, float* b, const float* in, int64_t n) {
  int64_t i = 0;
#if defined(M3VS_DIRECT_CONV_AVX512)
  const __m512i even = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
  const __m512i odd = _mm512_setr_epi32(1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31);
  for (; i + 16 <= n; i += 16) {
    const __m512 lo = _mm512_loadu_ps(in + 2 * i), hi = _mm512_loadu_ps(in + 2 * i + 16);
    _mm512_storeu_ps(a + i, _mm512_permutex2var_ps(lo, even, hi));
    _mm512_storeu_ps(b + i, _mm512_permutex2var_ps(lo, odd, hi));
  }
#else
  for (; i + 8 <= n; i += 8) {
    const __m256 lo = _mm256_loadu_ps(in + 2 * i), hi = _mm256_loadu_ps(in + 2 * i + 8);
    // Within each 128-bit half: (lo0 lo2 hi0 hi2) and (lo1 lo3 hi1 hi3); then the 64-bit
    // quarters in order 0, 2, 1, 3.
    const __m256 e = _mm256_shuffle_ps(lo, hi, 0x88), o = _mm256_shuffle_ps(lo, hi, 0xDD);
    _mm256_storeu_ps(a + i, _mm256_castpd_ps(_mm256_permute4x64_pd(_mm256_castps_pd(e), 0xD8)));
    _mm256_storeu_ps(b + i, _mm256_castpd_ps(_mm256_permute4x64_pd(_mm256_castps_pd(o), 0xD8)));
  }
#endif
  for (; i < n; ++i) {
    a[i] = in[2 * i];
    b[i] = in[2 * i + 1];
  }
}

}  // namespace
}  // namespace m3vs::model::direct_conv
