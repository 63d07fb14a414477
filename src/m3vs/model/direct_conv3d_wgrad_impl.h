// The body of DirectConv3d's weight gradient (direct_conv3d_kernel.h, WeightGradProblem),
// included once per ISA after direct_conv3d_kernel_impl.h, whose Isa it uses. Internal linkage
// and no standard library calls, as there.
#pragma once

#include "m3vs/model/direct_conv3d_kernel_impl.h"

namespace m3vs::model::direct_conv {
namespace {

// The masks of one vector of outputs w .. w + kL - 1 of a row: x[k] the lanes whose input
// w + l + k - pw lies inside x's row and whose output lies below wout (the rest load zero), g
// the lanes below wout. The same for every row, so a tile computes them once per vector.
struct StepMasks {
  typename Isa::M x[3], g;
};
StepMasks MasksAt(const WeightGradProblem& p, int64_t w) {
  StepMasks m;
  for (int k = 0; k < p.kw; ++k) {
    const int64_t s = w + k - p.pw, in_end = p.win - s, out_end = p.wout - w;
    m.x[k] = Isa::Mask(-s, in_end < out_end ? in_end : out_end);
  }
  m.g = Isa::Mask(0, p.wout - w);
  return m;
}

// One vector of outputs w .. w + kL - 1 of a row: acc[o][k] += g[o] * x[. + k - pw].
// xrow: the input row; grow: the block's first upstream row; gc: g's channel stride.
template <int OCB, int KW, bool kMasked>
M3VS_DC_INLINE void WeightGradStep(const WeightGradProblem& p,
                                   const float* xrow,
                                   const float* grow,
                                   int64_t w,
                                   const StepMasks& masks,
                                   typename Isa::V (&acc)[OCB][KW]) {
  typename Isa::V in[KW];
  M3VS_DC_UNROLL
  for (int k = 0; k < KW; ++k) {
    const int64_t s = w + k - p.pw;
    if constexpr (kMasked) {
      in[k] = Isa::MaskLoad(xrow + s, masks.x[k]);
    } else {
      in[k] = Isa::Load(xrow + s);
    }
  }
  M3VS_DC_UNROLL
  for (int o = 0; o < OCB; ++o) {
    const float* go = grow + o * p.g_c + w;
    typename Isa::V gv = kMasked ? Isa::MaskLoad(go, masks.g) : Isa::Load(go);
    // In a register once, for its KW multiplies: GCC otherwise folds the load into each FMA,
    // KW loads of g instead of one (conv0's weight gradient 222 -> 211 ms at 640x512).
    asm("" : "+v"(gv));
    M3VS_DC_UNROLL
    for (int k = 0; k < KW; ++k) acc[o][k] = Isa::Fma(gv, in[k], acc[o][k]);
  }
}

// One row of the three taps w - 1, w, w + 1 (kw = 3, pw = 1) from whole vectors: each step
// loads the next vector of x once, at a multiple of the lanes, and shifts it by one lane either
// way in registers (AlignRight) instead of three loads, two of them straddling cache lines
// (at 640x512, D = 192: conv0's weight gradient 174 -> 170 ms, prob's 20.4 -> 18.4 ms). Lanes
// outside x's row load zero; past wout g's mask zeroes the products, and x's lanes there, as
// WeightGradStep's masks do.
template <int OCB>
M3VS_DC_INLINE void WeightGradRowK3(const WeightGradProblem& p,
                                    const float* xrow,
                                    const float* grow,
                                    int64_t vectors,
                                    typename Isa::V (&acc)[OCB][3]) {
  using V = typename Isa::V;
  // lo: x[w - kL .. w - 1], mid: x[w .. w + kL - 1] of the vector at w.
  V lo = Isa::Zero();
  V mid = p.win >= kL ? Isa::Load(xrow) : Isa::MaskLoad(xrow, Isa::Mask(0, p.win));
  for (int64_t v = 0; v < vectors; ++v) {
    const int64_t w = v * kL, next = w + kL;
    const V hi = next + kL <= p.win ? Isa::Load(xrow + next)
                                    : Isa::MaskLoad(xrow + next, Isa::Mask(0, p.win - next));
    V in[3] = {
        Isa::template AlignRight<kL - 1>(mid, lo), mid, Isa::template AlignRight<1>(hi, mid)};
    const bool full = next <= p.wout;
    const typename Isa::M gm = Isa::Mask(0, p.wout - w);
    if (!full) {
      M3VS_DC_UNROLL
      for (int k = 0; k < 3; ++k) in[k] = Isa::Keep(in[k], gm);
    }
    M3VS_DC_UNROLL
    for (int o = 0; o < OCB; ++o) {
      const float* go = grow + o * p.g_c + w;
      V gv = full ? Isa::Load(go) : Isa::MaskLoad(go, gm);
      asm("" : "+v"(gv));
      M3VS_DC_UNROLL
      for (int k = 0; k < 3; ++k) acc[o][k] = Isa::Fma(gv, in[k], acc[o][k]);
    }
    lo = mid;
    mid = hi;
  }
}

// Rows [r0, r1) of g, input channel ic, taps (i, j, 0 .. KW - 1), channels o0 .. o0 + OCB - 1.
template <int OCB, int KW>
void WeightGradTile(const WeightGradProblem& p,
                    int64_t r0,
                    int64_t r1,
                    int64_t ic,
                    int i,
                    int j,
                    int64_t o0,
                    double* dw) {
  typename Isa::V acc[OCB][KW];
  M3VS_DC_UNROLL
  for (int o = 0; o < OCB; ++o) {
    M3VS_DC_UNROLL
    for (int k = 0; k < KW; ++k) acc[o][k] = Isa::Zero();
  }
  // Only the first and the last two vectors of a row can need masks (padding <= 2, kw <= 3).
  const int64_t vectors = (p.wout + kL - 1) / kL;
  const StepMasks first = MasksAt(p, 0);
  const StepMasks last[2] = {MasksAt(p, vectors >= 2 ? (vectors - 2) * kL : 0),
                             MasksAt(p, (vectors - 1) * kL)};
  WeightGradRow row(p, r0);
  for (int64_t r = r0; r < r1; ++r, row.Next(p)) {
    int64_t x_at, g_at;
    if (!WeightGradRows(p, row, ic, i, j, o0, x_at, g_at)) continue;
    const float* xrow = p.x + x_at;
    const float* grow = p.g + g_at;
    if constexpr (KW == 3 && Isa::kAlign) {
      if (p.pw == 1) {
        WeightGradRowK3<OCB>(p, xrow, grow, vectors, acc);
        continue;
      }
    }
    for (int64_t v = 0; v < vectors; ++v) {
      const int64_t w = v * kL;
      const bool inside = w - p.pw >= 0 && w + kL - 1 + (KW - 1) - p.pw < p.win && w + kL <= p.wout;
      if (inside) {
        WeightGradStep<OCB, KW, false>(p, xrow, grow, w, first, acc);
      } else if (v >= vectors - 2) {
        WeightGradStep<OCB, KW, true>(p, xrow, grow, w, last[v - (vectors - 2)], acc);
      } else if (v == 0) {
        WeightGradStep<OCB, KW, true>(p, xrow, grow, w, first, acc);
      } else {
        WeightGradStep<OCB, KW, true>(p, xrow, grow, w, MasksAt(p, w), acc);
      }
    }
  }
  M3VS_DC_UNROLL
  for (int o = 0; o < OCB; ++o) {
    double* out = WeightGradTaps(p, dw, o0 + o, ic, i, j);
    M3VS_DC_UNROLL
    for (int k = 0; k < KW; ++k) out[k] += Isa::Sum(acc[o][k]);
  }
}

template <int OCB>
void WeightGradBlock(const WeightGradProblem& p,
                     int64_t r0,
                     int64_t r1,
                     int64_t ic,
                     int i,
                     int j,
                     int64_t o0,
                     double* dw) {
  switch (p.kw) {
    case 3:
      WeightGradTile<OCB, 3>(p, r0, r1, ic, i, j, o0, dw);
      break;
    case 2:
      WeightGradTile<OCB, 2>(p, r0, r1, ic, i, j, o0, dw);
      break;
    default:
      WeightGradTile<OCB, 1>(p, r0, r1, ic, i, j, o0, dw);
      break;
  }
}

// The blocks of WeightGrad's loop (ForEachWeightGradTile).
struct Tiles {
  const WeightGradProblem& p;
  double* dw;
  template <int OCB>
  void Run(int64_t r0, int64_t r1, int64_t ic, int i, int j, int64_t o0) const {
    WeightGradBlock<OCB>(p, r0, r1, ic, i, j, o0, dw);
  }
};

void WeightGrad(const WeightGradProblem& p, int64_t begin, int64_t end, double* dw) {
  ForEachWeightGradTile<Isa::kWeightGradBlock>(p, begin, end, Tiles{p, dw});
}

}  // namespace
}  // namespace m3vs::model::direct_conv
