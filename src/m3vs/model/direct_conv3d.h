// A direct (no im2col, no layout reorder) 3-D convolution for the U-Net's layers with few output
// channels (conv0's 32 -> 8, prob's 8 -> 1, the parity convolutions of conv11), where oneDNN
// pads the output channels to its 16-lane block. float32 on x86-64 CPUs with AVX-512F or
// AVX2 + FMA, chosen at run time, and bf16 (float32 sums) on AVX-512 CPUs with AVX512-BF16.
// Values (inference) and the weight gradient (float32 training, with direct_conv3d_grad.h).
// Design in docs/model.md.
#pragma once

#include <ATen/core/Tensor.h>

#include <array>
#include <cstdint>
#include <string>

namespace m3vs::model {

// Which implementation a stride-1 float32 CPU convolution with few output channels uses.
enum class Conv3dKernel { kAten, kAvx2, kAvx512 };
std::string ToString(Conv3dKernel kernel);

// The host's best kernel: kAvx512 where the CPU has AVX-512F, else kAvx2 where it has AVX2 and
// FMA, else kAten. The environment variable M3VS_CONV3D=aten|avx2|avx512 overrides it (read on
// every call; a choice the CPU lacks falls back to the best it has, with one warning), so tests
// and benchmarks can compare the kernels on one machine.
Conv3dKernel SelectedConv3dKernel();

// Whether DirectConv3d also computes bf16 calls here: kAvx512 selected, the CPU has AVX512-BF16
// (with AVX-512BW and VL), and M3VS_CPU_BF16 (util/cpu_features.h) does not force bf16 off.
bool DirectConv3dTakesBf16();

struct DirectConv3dOptions {
  std::array<int64_t, 3> padding{1, 1, 1};  // zeros before the first input along D, H, W
  // Output size along D, H, W; -1: input + 2 * padding - kernel + 1 (symmetric padding).
  // Larger sizes read zeros past the input's end (the transposed convolution's parities).
  std::array<int64_t, 3> out_size{-1, -1, -1};
  bool relu = false;  // y = max(y, 0), fused into the store
  // Applies to output-channel counts up to this many. The kernel computes any count (blocks of
  // 8, 4, 2, 1); layers.cc's Conv3d asks for 8, where it beats oneDNN (BENCHMARKS.md).
  int64_t max_out_channels = 16;

  void Check() const;  // InvalidArgument: padding outside [0, 2], out_size below -1, ...
  std::string ToString() const;
};

// DirectConv3d's output size along `axis` (0: D, 1: H, 2: W): options.out_size where set, else
// x's size + 2 padding - kernel + 1.
int64_t DirectConv3dOutSize(const at::Tensor& x,
                            const at::Tensor& weight,
                            const DirectConv3dOptions& options,
                            int axis);

// Whether DirectConv3d computes this call: a CPU float32 x (B, Cin, D, H, W) whose rows are
// contiguous, or a bf16 one with even Cin where DirectConv3dTakesBf16, weight (Cout, Cin, kD,
// kH, kW) float32 (or bf16 for a bf16 x) with 1 <= k <= 3 and Cout <=
// options.max_out_channels, padding in [0, 2], no autograd recording, and a kernel other than
// kAten selected. Stride 1 only: strided layers stay with oneDNN (BENCHMARKS.md).
bool DirectConv3dApplies(const at::Tensor& x,
                         const at::Tensor& weight,
                         const DirectConv3dOptions& options);

// y[b, o, d, h, w] = bias[o] + sum_{c, i, j, k} weight[o, c, i, j, k] *
//   x[b, c, d - pD + i, h - pH + j, w - pW + k], zero outside x; then ReLU if asked.
//   x (B, Cin, D, H, W), weight (Cout, Cin, kD, kH, kW), bias (Cout) or undefined
//   -> (B, Cout, D', H', W') contiguous, x's dtype. A bf16 call multiplies bf16 values (a float32
//   weight is rounded to bf16 first, as oneDNN's bf16 convolution takes it), sums them and adds
//   the bias in float32, and rounds y to bf16 (to nearest even). Throws InvalidArgument where it
//   does not apply.
at::Tensor DirectConv3d(const at::Tensor& x,
                        const at::Tensor& weight,
                        const at::Tensor& bias,
                        const DirectConv3dOptions& options = {});

// The gradient of DirectConv3d's y w.r.t. its weight, for an upstream gradient g of y's shape:
// dw[o, c, i, j, k] = sum_{b, d, h, w} g[b, o, d, h, w] x[b, c, d - pD + i, h - pH + j, w - pW + k]
// (zero outside x). x as DirectConv3d's, g (B, Cout, D', H', W') of x's dtype with contiguous
// rows (bf16 where DirectConv3dTakesBf16 and kW = 3 with W padding 1: exact products summed in
// float32 per lane), kernel the weight's (kD, kH, kW); options' padding and out_size as in the
// forward call (D', H', W' must be its output size). stride_dh > 1: the forward's stride along D
// and H (x's rows sd d - pD + i, sh h - pH + j; D' and H' as for that stride; W's stride stays 1,
// so a caller with stride 2 along W passes g with zeros between its columns). -> (Cout, Cin, kD,
// kH, kW) float32, summed in double. Throws InvalidArgument where DirectConv3dApplies would be
// false.
at::Tensor DirectConv3dWeightGrad(const at::Tensor& x,
                                  const at::Tensor& g,
                                  std::array<int64_t, 3> kernel,
                                  const DirectConv3dOptions& options = {},
                                  int64_t stride_dh = 1);

// The two W-parities (a, p, 0) and (a, p, 1) of a stride-2 transposed convolution, y0 and y1
// (B, C, D, H, W), stored into (or, with add, added to) dst (B, C, 2D, 2H, 2W) at outputs
// (2d + a, 2h + p, 2w + q), whole rows at a time: ATen's copy or add into the stride-2 parity
// views runs a scalar loop (0.24 s of the DTU-size U-Net). Returns false, touching nothing,
// where it does not apply: float32 CPU tensors (or bf16 where DirectConv3dTakesBf16; a bf16 add
// rounds each float32 sum to bf16, as ATen's), dst contiguous, y0 and y1 contiguous and of that
// shape, and a SIMD kernel selected; the caller then uses the views.
bool StoreParityPair(const at::Tensor& dst,
                     int64_t a,
                     int64_t p,
                     const at::Tensor& y0,
                     const at::Tensor& y1,
                     bool add);

// The inverse of StoreParityPair (its gradient): y0 and y1 (B, C, D, H, W) get the parities
// (a, p, 0) and (a, p, 1) of src (B, C, 2D, 2H, 2W), whole rows at a time (ATen's copy out of
// the stride-2 views, which InterleaveParities' backward made, is a scalar loop: 8 x 3-4 ms for
// conv11 at 640x512). Exact; returns false, touching nothing, where StoreParityPair would.
bool LoadParityPair(
    const at::Tensor& src, int64_t a, int64_t p, const at::Tensor& y0, const at::Tensor& y1);

// The same two W-parities computed in one pass over x and stored (or added) straight into dst,
// without y0 and y1 (DirectConv3d twice and StoreParityPair wrote and read them back: conv11 of
// the 640x512 U-Net moved 0.75 GB that way). y_q = ReLU (if relu) of bias + the correlation of
// x with kq, zeros past x's end:
//   x (B, Cin, D, H, W) as DirectConv3d's; k0 (C, Cin, ka, kp, 1) reads x[w] and k1 (C, Cin,
//   ka, kp, 2) reads x[w] and x[w + 1] along W, both x[d .. d + ka) and x[h .. h + kp); bias (C)
//   or undefined; dst (B, C, 2D, 2H, 2W) contiguous, x's dtype, not overlapping x.
// The values equal DirectConv3d's y0, y1 followed by StoreParityPair, bit for bit (a bf16 y is
// rounded before the add). Returns false, touching nothing, where DirectConv3dApplies would be
// false for x and the (2C, Cin, ka, kp, 2) kernel of both, or dst does not fit.
bool DirectConv3dParityPair(const at::Tensor& x,
                            const at::Tensor& k0,
                            const at::Tensor& k1,
                            const at::Tensor& bias,
                            bool relu,
                            const at::Tensor& dst,
                            int64_t a,
                            int64_t p,
                            bool add);

}  // namespace m3vs::model
