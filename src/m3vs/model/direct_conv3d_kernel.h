// The SIMD body of DirectConv3d (direct_conv3d.h): raw pointers only, no LibTorch, so that each
// ISA's translation unit (direct_conv3d_avx512.cc, direct_conv3d_avx2.cc) is compiled with its
// own -m flags and without the precompiled header. Internal to the model module.
#pragma once

#include <cstdint>

namespace m3vs::model::direct_conv {

// At most this many output channels per block: 8 accumulating channels x 3 vectors of 16 lanes
// are 24 of AVX-512's 32 registers.
constexpr int kMaxBlock = 8;

// One stride-1 correlation y = bias + sum_{ic, i, j, k} w[o, ic, i, j, k] x[ic, d - pd + i,
// h - ph + j, w - pw + k] (zero outside x), optionally followed by ReLU, float32.
struct Problem {
  const float* x = nullptr;                    // (B, Cin, Din, Hin, Win), rows contiguous
  int64_t x_b = 0, x_c = 0, x_d = 0, x_h = 0;  // x's strides in elements (W's is 1)
  int64_t batch = 0, cin = 0, din = 0, hin = 0, win = 0;
  int kd = 3, kh = 3, kw = 3;  // taps along D, H, W (1 to 3)
  int pd = 1, ph = 1, pw = 1;  // zero padding before the first input along D, H, W
  // Output channels in blocks: block n covers channels [block_oc0[n], + block_size[n]) and its
  // weights are packed at weights + block_offset[n] as [ic][i][j][k][o] (o fastest).
  int nblocks = 0;
  const int64_t* block_oc0 = nullptr;
  const int* block_size = nullptr;  // 8, 4, 2 or 1
  const int64_t* block_offset = nullptr;
  const float* weights = nullptr;
  const float* bias = nullptr;  // (Cout) or nullptr
  bool relu = false;
  float* y = nullptr;  // (B, Cout, Dout, Hout, Wout), contiguous
  int64_t cout = 0, dout = 0, hout = 0, wout = 0;

  // The three taps along W read inputs w - 1, w and w + 1 of one row.
  bool TapsK3() const { return kw == 3 && pw == 1; }
  // Cache tiles: a work item is the outputs [w0, w0 + tile_w) x [h0, h0 + tile_h) of one plane
  // d, every block; items run d fastest, so a thread sweeps the planes of one tile while the
  // input rows its taps share stay in cache (tile_w a multiple of 96: whole runs of vectors).
  int64_t tile_w = 96, tile_h = 8;
  int64_t TilesW() const { return (wout + tile_w - 1) / tile_w; }
  int64_t TilesH() const { return (hout + tile_h - 1) / tile_h; }
  // Item r = ((b * TilesW() + tw) * TilesH() + th) * dout + d.
  int64_t Items() const { return batch * TilesW() * TilesH() * dout; }
  // Elements from a tap's input row to the one that the next output row (whole-plane tiles,
  // tile_h >= hout) or the next item's plane (smaller tiles, which sweep d) reads there, which
  // the kernel prefetches; 0: no prefetch.
  int64_t prefetch_stride = 0;

  // bfloat16 (RunRowsAvx512Bf16 only): x16, weight_pairs and y16 replace x, weights and y, with
  // the same strides and layouts; Cin is even. Input channels go in pairs (2c, 2c + 1), each
  // vdpbf16ps multiplying 16 lanes of both at once: weight_pairs holds per block
  // [c][i][j][k][o] the bf16 bits of w[o, 2c] (low half) and w[o, 2c + 1] (high half). Sums are
  // float32, rounded to bf16 (to nearest even) on the store.
  const uint16_t* x16 = nullptr;
  const uint32_t* weight_pairs = nullptr;
  uint16_t* y16 = nullptr;

  // Parity pairs (DirectConv3dParityPair): output channel 2c + q is W-parity q of channel c of
  // a stride-2 transposed convolution's parity (pa, pp, q); kw = 2, pw = 0, and channel 2c's
  // second W tap is never multiplied (its weight is zero). The store interleaves each pair
  // along W and writes (adds, with dst_add) row (2d + pa, 2h + pp) of y (y16), which is then
  // (B, Cout / 2, 2 Dout, 2 Hout, 2 Wout); ReLU comes before the add. Blocks are 8, 4 or 2.
  bool pairs = false, dst_add = false;
  int pa = 0, pp = 0;
};

// Computes work items [begin, end) of p. One function per ISA; call only where the CPU has it.
void RunRowsAvx512(const Problem& p, int64_t begin, int64_t end);
void RunRowsAvx2(const Problem& p, int64_t begin, int64_t end);
// The bf16 rows: needs AVX-512F, BW, VL and BF16.
void RunRowsAvx512Bf16(const Problem& p, int64_t begin, int64_t end);

// The weight gradient of that correlation for an upstream gradient g of y's shape:
// dw[o, ic, i, j, k] = sum_{b, d, h, w} g[b, o, d, h, w] x[b, ic, sd d - pd + i, sh h - ph + j,
// w - pw + k] (zero outside x). Work items are runs of rows (b, d, h) of g; each item's rows,
// every (ic, i, j) and every block of output channels keep the OCB x kw sums in registers over
// the item's rows (the g and x rows it reads stay in L2), then add them to dw.
struct WeightGradProblem {
  const float* x = nullptr;                    // (B, Cin, Din, Hin, Win), rows contiguous
  int64_t x_b = 0, x_c = 0, x_d = 0, x_h = 0;  // x's strides in elements
  const float* g = nullptr;                    // (B, Cout, Dout, Hout, Wout), rows contiguous
  int64_t g_b = 0, g_c = 0, g_d = 0, g_h = 0;  // g's strides in elements
  int64_t batch = 0, cin = 0, din = 0, hin = 0, win = 0;
  int64_t cout = 0, dout = 0, hout = 0, wout = 0;
  int kd = 3, kh = 3, kw = 3;
  int pd = 1, ph = 1, pw = 1;
  int sd = 1, sh = 1;  // strides along D and H: the input row of (d, h, i, j) is sd d - pd + i, ...
  int64_t rows_per_item = 16;
  // WeightGradAvx512Bf16 reads x and g as bf16 bits here instead (the same layouts and strides).
  const uint16_t* x_bf16 = nullptr;
  const uint16_t* g_bf16 = nullptr;
  int64_t Rows() const { return batch * dout * hout; }
  int64_t Items() const { return (Rows() + rows_per_item - 1) / rows_per_item; }
};

// Upstream row r as (b, d, h), stepped row by row: a tile visits its rows in order, and the
// divisions of r cost as much as a row's multiply-adds (conv0's weight gradient, 8 outputs).
struct WeightGradRow {
  int64_t b = 0, d = 0, h = 0;
  WeightGradRow(const WeightGradProblem& p, int64_t r)
      : b(r / (p.hout * p.dout)), d((r / p.hout) % p.dout), h(r % p.hout) {}
  void Next(const WeightGradProblem& p) {
    if (++h < p.hout) return;
    h = 0;
    if (++d < p.dout) return;
    d = 0;
    ++b;
  }
};

// Where upstream row (b, d, h) of channel o0 and its input row for taps (i, j) of channel ic
// start, in elements of g and x; false where that input row is padding.
inline bool WeightGradRows(const WeightGradProblem& p,
                           const WeightGradRow& r,
                           int64_t ic,
                           int i,
                           int j,
                           int64_t o0,
                           int64_t& x_at,
                           int64_t& g_at) {
  const int64_t id = r.d * p.sd - p.pd + i, ih = r.h * p.sh - p.ph + j;
  if (id < 0 || id >= p.din || ih < 0 || ih >= p.hin) return false;
  x_at = r.b * p.x_b + ic * p.x_c + id * p.x_d + ih * p.x_h;
  g_at = r.b * p.g_b + o0 * p.g_c + r.d * p.g_d + r.h * p.g_h;
  return true;
}

// Where dw's taps (o, ic, i, j, 0 .. kw - 1) start in dw (Cout, Cin, kD, kH, kW), contiguous.
inline double* WeightGradTaps(
    const WeightGradProblem& p, double* dw, int64_t o, int64_t ic, int i, int j) {
  return dw + (o * p.cin + ic) * (int64_t{p.kd} * p.kh * p.kw) + (i * p.kh + j) * p.kw;
}

// The weight gradient's loop over work items [begin, end): each item's rows, every input channel
// and tap row (i, j), output channels in blocks of 8 (where kMaxBlock >= 8), 4, 2 and 1, each
// block one tiles.Run<OCB>(r0, r1, ic, i, j, o0). Tiles: a type with internal linkage per ISA
// file, so that each file's instantiation is its own.
template <int kMaxBlock, typename Tiles>
inline void ForEachWeightGradTile(const WeightGradProblem& p,
                                  int64_t begin,
                                  int64_t end,
                                  const Tiles& tiles) {
  for (int64_t item = begin; item < end; ++item) {
    const int64_t r0 = item * p.rows_per_item;
    const int64_t r1 = r0 + p.rows_per_item < p.Rows() ? r0 + p.rows_per_item : p.Rows();
    for (int64_t ic = 0; ic < p.cin; ++ic) {
      for (int i = 0; i < p.kd; ++i) {
        for (int j = 0; j < p.kh; ++j) {
          int64_t o0 = 0;
          if constexpr (kMaxBlock >= 8) {
            for (; o0 + 8 <= p.cout; o0 += 8) tiles.template Run<8>(r0, r1, ic, i, j, o0);
          }
          for (; o0 + 4 <= p.cout; o0 += 4) tiles.template Run<4>(r0, r1, ic, i, j, o0);
          for (; o0 + 2 <= p.cout; o0 += 2) tiles.template Run<2>(r0, r1, ic, i, j, o0);
          for (; o0 < p.cout; ++o0) tiles.template Run<1>(r0, r1, ic, i, j, o0);
        }
      }
    }
  }
}

// out[2 i] = a[i], out[2 i + 1] = b[i] for i < n (or += with add): two W-parities of a
// transposed convolution written into one output row, in whole vectors.
void InterleaveRowAvx512(float* out, const float* a, const float* b, int64_t n, bool add);
void InterleaveRowAvx2(float* out, const float* a, const float* b, int64_t n, bool add);
// The same on bf16 bits (AVX-512 with BF16): with add, each sum in float32, rounded to bf16 (to
// nearest even) as ATen's bf16 add.
void InterleaveRowAvx512Bf16(
    uint16_t* out, const uint16_t* a, const uint16_t* b, int64_t n, bool add);
// The inverse, a[i] = in[2 i] and b[i] = in[2 i + 1] for i < n: the interleave's gradient.
void DeinterleaveRowAvx512(float* a, float* b, const float* in, int64_t n);
void DeinterleaveRowAvx2(float* a, float* b, const float* in, int64_t n);
void DeinterleaveRowAvx512Bf16(uint16_t* a, uint16_t* b, const uint16_t* in, int64_t n);

// Adds the share of work items [begin, end) to dw (Cout, Cin, kd, kh, kw), in double.
void WeightGradAvx512(const WeightGradProblem& p, int64_t begin, int64_t end, double* dw);
void WeightGradAvx2(const WeightGradProblem& p, int64_t begin, int64_t end, double* dw);
// The same from bf16 x and g (x_bf16, g_bf16) for kw = 3 and pw = 1 (AVX-512 with BF16): 32
// outputs of a row per step, vdpbf16ps multiplying pairs of adjacent outputs, so each product is
// exact and the sums are float32 per lane (denormal products flush to zero, as vdpbf16ps does).
void WeightGradAvx512Bf16(const WeightGradProblem& p, int64_t begin, int64_t end, double* dw);

}  // namespace m3vs::model::direct_conv
