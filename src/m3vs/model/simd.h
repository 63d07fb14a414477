// What m3vs::model's hand-vectorised element loops share: ISA clones picked at load time, GCC
// vector types, and bfloat16 rounding of a whole vector. No LibTorch.
#pragma once

#include <cstdint>
#include <cstring>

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

namespace m3vs::model {

typedef float V8f __attribute__((vector_size(32)));
typedef uint32_t V8u __attribute__((vector_size(32)));
typedef int32_t V8i __attribute__((vector_size(32)));
typedef uint16_t V8h __attribute__((vector_size(16)));

// The bfloat16 bits of each lane of v (VF: float lanes; VI, VU: its signed and unsigned lanes),
// rounded to nearest even and NaN to 0x7FC0 as c10::BFloat16(float) rounds, in the lane's high
// 16 bits (the low 16 are zero).
// (Written to `out`: a vector return outside the AVX clones would draw GCC's -Wpsabi.)
template <typename VI, typename VU, typename VF>
M3VS_ALWAYS_INLINE void RoundToBFloat16High(const VF& v, VU& out) {
  VU u;
  std::memcpy(&u, &v, sizeof u);
  const VU nan = reinterpret_cast<VU>(VI(v != v));
  const VU rounded = (u + (((u >> 16) & 1u) + 0x7FFFu)) & 0xFFFF0000u;
  out = (rounded & ~nan) | (0x7FC00000u & nan);
}

}  // namespace m3vs::model
