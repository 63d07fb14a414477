// DirectConv3d (direct_conv3d.h): checks, weight packing and threading; the SIMD rows are in
// direct_conv3d_kernel_impl.h, compiled once per ISA.
#include "m3vs/model/direct_conv3d.h"

#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <c10/core/GradMode.h>

#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <vector>

#include "m3vs/model/direct_conv3d_kernel.h"
#include "m3vs/util/cpu_features.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/logging.h"

namespace m3vs::model {
namespace {

// The compiler's own CPU check, not util/cpu_features.h: running the kernel needs FMA and the
// OS's AVX-512 state as well, which /proc/cpuinfo's flags do not promise.
bool HostHas(Conv3dKernel kernel) {
#if defined(M3VS_HAVE_DIRECT_CONV3D)
  switch (kernel) {
    case Conv3dKernel::kAvx512:
      return __builtin_cpu_supports("avx512f");
    case Conv3dKernel::kAvx2:
      return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
    case Conv3dKernel::kAten:
      return true;
  }
#endif
  return kernel == Conv3dKernel::kAten;
}

Conv3dKernel BestHostKernel() {
  if (HostHas(Conv3dKernel::kAvx512)) return Conv3dKernel::kAvx512;
  if (HostHas(Conv3dKernel::kAvx2)) return Conv3dKernel::kAvx2;
  return Conv3dKernel::kAten;
}

// bf16 weights of (Cout, Cin, kD, kH, kW) in blocks of block_size channels from oc0, packed
// [c][i][j][k][o] per input-channel pair: the bits of w[o, 2c] low, of w[o, 2c + 1] high.
at::Tensor PackBf16Pairs(const at::Tensor& w, int64_t oc0, int64_t block) {
  const auto part = w.narrow(0, oc0, block).to(at::kBFloat16);  // (o, Cin, kd, kh, kw)
  const int64_t cin = part.size(1);
  // (o, c, 2, kd, kh, kw) -> (c, kd, kh, kw, o, 2): the pair's two bf16 values adjacent.
  auto pairs = part.view({block, cin / 2, 2, part.size(2), part.size(3), part.size(4)})
                   .permute({1, 3, 4, 5, 0, 2})
                   .contiguous();
  // One 32-bit word per pair (little-endian: the even channel low). Flat first: a permuted
  // tensor that already counts as contiguous keeps odd strides on its size-1 axes, which
  // view(dtype) refuses.
  return pairs.view(-1).view(at::kInt);
}

}  // namespace

bool DirectConv3dTakesBf16() {
#if defined(M3VS_HAVE_DIRECT_CONV3D)
  return SelectedConv3dKernel() == Conv3dKernel::kAvx512 && __builtin_cpu_supports("avx512bf16") &&
         __builtin_cpu_supports("avx512bw") && __builtin_cpu_supports("avx512vl") &&
         HostHasNativeBf16();
#else
  return false;
#endif
}

std::string ToString(Conv3dKernel kernel) {
  switch (kernel) {
    case Conv3dKernel::kAten:
      return "aten";
    case Conv3dKernel::kAvx2:
      return "avx2";
    case Conv3dKernel::kAvx512:
      return "avx512";
  }
  return "?";
}

Conv3dKernel SelectedConv3dKernel() {
  const char* env = std::getenv("M3VS_CONV3D");
  if (env == nullptr || *env == '\0') return BestHostKernel();
  const std::string v(env);
  Conv3dKernel asked = Conv3dKernel::kAten;
  if (v == "avx512") {
    asked = Conv3dKernel::kAvx512;
  } else if (v == "avx2") {
    asked = Conv3dKernel::kAvx2;
  } else if (v != "aten") {
    static std::atomic<bool> warned{false};
    if (!warned.exchange(true)) {
      LogWarning("M3VS_CONV3D='" + v + "' ignored (expected aten, avx2 or avx512)");
    }
    return BestHostKernel();
  }
  if (HostHas(asked)) return asked;
  static std::atomic<bool> warned_missing{false};
  if (!warned_missing.exchange(true)) {
    LogWarning("M3VS_CONV3D=" + v + ": this CPU lacks it; using " + ToString(BestHostKernel()));
  }
  return BestHostKernel();
}

int64_t DirectConv3dOutSize(const at::Tensor& x,
                            const at::Tensor& weight,
                            const DirectConv3dOptions& o,
                            int axis) {
  if (o.out_size[axis] >= 0) return o.out_size[axis];
  return x.size(2 + axis) + 2 * o.padding[axis] - weight.size(2 + axis) + 1;
}

void DirectConv3dOptions::Check() const {
  for (int axis = 0; axis < 3; ++axis) {
    CheckArg(padding[axis] >= 0 && padding[axis] <= 2,
             "DirectConv3dOptions: padding must be in [0, 2]");
    CheckArg(out_size[axis] >= -1, "DirectConv3dOptions: out_size must be -1 (auto) or >= 0");
  }
  CheckArg(max_out_channels >= 1, "DirectConv3dOptions: max_out_channels must be >= 1");
}

std::string DirectConv3dOptions::ToString() const {
  auto triple = [](const std::array<int64_t, 3>& v) {
    return "(" + std::to_string(v[0]) + "," + std::to_string(v[1]) + "," + std::to_string(v[2]) +
           ")";
  };
  return "padding=" + triple(padding) +
         " out_size=" + (out_size[0] < 0 ? std::string("auto") : triple(out_size)) +
         " relu=" + (relu ? "1" : "0") + " max_out_channels=" + std::to_string(max_out_channels);
}

bool DirectConv3dApplies(const at::Tensor& x,
                         const at::Tensor& weight,
                         const DirectConv3dOptions& options) {
  if (c10::GradMode::is_enabled() || SelectedConv3dKernel() == Conv3dKernel::kAten) return false;
  if (!x.defined() || !weight.defined() || x.dim() != 5 || weight.dim() != 5) return false;
  if (!x.device().is_cpu() || !weight.device().is_cpu() || x.is_mkldnn()) return false;
  const bool fp32 = x.scalar_type() == at::kFloat && weight.scalar_type() == at::kFloat;
  const bool bf16 = x.scalar_type() == at::kBFloat16 &&
                    (weight.scalar_type() == at::kBFloat16 || weight.scalar_type() == at::kFloat) &&
                    x.size(1) % 2 == 0 && DirectConv3dTakesBf16();
  if (!fp32 && !bf16) return false;
  if (x.stride(4) != 1 || weight.size(1) != x.size(1) || weight.size(0) < 1 ||
      weight.size(0) > options.max_out_channels) {
    return false;
  }
  for (int axis = 0; axis < 3; ++axis) {
    const int64_t k = weight.size(2 + axis), pad = options.padding[axis];
    if (k < 1 || k > 3 || pad < 0 || pad > 2 || DirectConv3dOutSize(x, weight, options, axis) < 1) {
      return false;
    }
  }
  return true;
}

namespace {

// A DirectConv3d call's Problem and the tensors it points into (weights packed per block). The
// output (y or y16) is the caller's to set.
struct Prepared {
  direct_conv::Problem p;
  std::vector<int64_t> oc0, offset;
  std::vector<int> size;
  at::Tensor weights, bias;
  int64_t out[3] = {0, 0, 0};
};

// Fills `prep` for a call that DirectConv3dApplies to (the caller has checked).
void Prepare(const at::Tensor& x,
             const at::Tensor& weight,
             const at::Tensor& bias,
             const DirectConv3dOptions& options,
             Prepared& prep) {
  const int64_t cout = weight.size(0), cin = weight.size(1);
  const bool bf16 = x.scalar_type() == at::kBFloat16;
  auto& p = prep.p;
  if (bf16) {
    p.x16 = reinterpret_cast<const uint16_t*>(x.data_ptr<at::BFloat16>());
  } else {
    p.x = x.data_ptr<float>();
  }
  p.x_b = x.stride(0);
  p.x_c = x.stride(1);
  p.x_d = x.stride(2);
  p.x_h = x.stride(3);
  p.batch = x.size(0);
  p.cin = cin;
  p.din = x.size(2);
  p.hin = x.size(3);
  p.win = x.size(4);
  p.kd = static_cast<int>(weight.size(2));
  p.kh = static_cast<int>(weight.size(3));
  p.kw = static_cast<int>(weight.size(4));
  p.pd = static_cast<int>(options.padding[0]);
  p.ph = static_cast<int>(options.padding[1]);
  p.pw = static_cast<int>(options.padding[2]);
  int64_t* out = prep.out;
  for (int axis = 0; axis < 3; ++axis) out[axis] = DirectConv3dOutSize(x, weight, options, axis);
  // Output-channel blocks of 8, then 4, 2, 1; each block's weights as [ic][i][j][k][o] (bf16:
  // per input-channel pair, PackBf16Pairs).
  std::vector<at::Tensor> packed;
  int64_t at_channel = 0, at_offset = 0;
  const auto w = weight.contiguous();
  for (int block = direct_conv::kMaxBlock; block >= 1; block /= 2) {
    while (cout - at_channel >= block) {
      auto part =
          bf16 ? PackBf16Pairs(w, at_channel, block)
               : w.narrow(0, at_channel, block).permute({1, 2, 3, 4, 0}).contiguous().view(-1);
      prep.oc0.push_back(at_channel);
      prep.size.push_back(block);
      prep.offset.push_back(at_offset);
      at_offset += part.numel();
      at_channel += block;
      packed.push_back(std::move(part));
    }
  }
  prep.weights = at::cat(packed);
  prep.bias = bias.defined() ? bias.to(at::kFloat).contiguous() : at::Tensor();
  p.nblocks = static_cast<int>(prep.oc0.size());
  p.block_oc0 = prep.oc0.data();
  p.block_size = prep.size.data();
  p.block_offset = prep.offset.data();
  if (bf16) {
    p.weight_pairs = reinterpret_cast<const uint32_t*>(prep.weights.data_ptr<int32_t>());
  } else {
    p.weights = prep.weights.data_ptr<float>();
  }
  p.bias = prep.bias.defined() ? prep.bias.data_ptr<float>() : nullptr;
  p.relu = options.relu;
  p.cout = cout;
  p.dout = out[0];
  p.hout = out[1];
  p.wout = out[2];
  // Cache tiles (measured, BENCHMARKS.md "Direct 3-D convolution" and "OpenMP"): where the
  // input rows that one output row's taps read fit in 256 KB (a share of L2), whole planes, each
  // thread taking a range of d and reusing rows from h to h + 1, the next row prefetched; wider
  // rows (conv0 at DTU size) one whole row per item, each thread sweeping d through it, the next
  // plane prefetched. At DTU size the whole rows ran conv0 at 436 GFLOP/s, tiles of 96 x 1 at 386.
  const int64_t row_bytes = (p.win + p.kw) * (bf16 ? 2 : 4);
  if (p.kd * p.kh * cin * row_bytes <= (256 << 10)) {
    p.tile_w = (out[2] + 95) / 96 * 96;
    p.tile_h = out[1];
  } else {
    p.tile_w = out[2];
    p.tile_h = 1;
  }
  p.prefetch_stride = p.tile_h >= p.hout ? p.x_h : p.x_d;
  if (p.dout == 1 && p.tile_h > 16) {
    // One plane (a 2-D convolution on (B, C, 1, H, W) views): whole planes would be B items for
    // all the threads (3 views: 3 items on 2 threads), so 16-row tiles, which sweep their rows
    // in cache without a prefetch (the feature net's 8 -> 8 at DTU size: 20.1 -> 18.7 ms).
    p.tile_h = 16;
    p.prefetch_stride = 0;
  }
}

void RunPrepared(const direct_conv::Problem& p) {
#if defined(M3VS_HAVE_DIRECT_CONV3D)
  const auto run = p.x16 != nullptr ? direct_conv::RunRowsAvx512Bf16
                   : SelectedConv3dKernel() == Conv3dKernel::kAvx512 ? direct_conv::RunRowsAvx512
                                                                     : direct_conv::RunRowsAvx2;
  at::parallel_for(0, p.Items(), 1, [&](int64_t begin, int64_t end) { run(p, begin, end); });
#else
  (void)p;
#endif
}

}  // namespace

at::Tensor DirectConv3d(const at::Tensor& x,
                        const at::Tensor& weight,
                        const at::Tensor& bias,
                        const DirectConv3dOptions& options) {
  options.Check();
  CheckArg(DirectConv3dApplies(x, weight, options),
           "DirectConv3d: not applicable to x " + std::to_string(x.dim()) + "-D, " +
               options.ToString() +
               " (CPU float32 x (B, Cin, D, H, W) with contiguous rows, or bf16 with even Cin "
               "where DirectConv3dTakesBf16, "
               "weight (Cout <= " +
               std::to_string(options.max_out_channels) +
               ", Cin, k <= 3, ...), padding <= 2, no autograd, a SIMD kernel selected)");
  CheckArg(!bias.defined() || (bias.dim() == 1 && bias.size(0) == weight.size(0)),
           "DirectConv3d: bias must be (Cout)");
  Prepared prep;
  Prepare(x, weight, bias, options, prep);
  auto y =
      at::empty({x.size(0), weight.size(0), prep.out[0], prep.out[1], prep.out[2]}, x.options());
  if (x.scalar_type() == at::kBFloat16) {
    prep.p.y16 = reinterpret_cast<uint16_t*>(y.data_ptr<at::BFloat16>());
  } else {
    prep.p.y = y.data_ptr<float>();
  }
  RunPrepared(prep.p);
  return y;
}

bool DirectConv3dParityPair(const at::Tensor& x,
                            const at::Tensor& k0,
                            const at::Tensor& k1,
                            const at::Tensor& bias,
                            bool relu,
                            const at::Tensor& dst,
                            int64_t a,
                            int64_t p,
                            bool add) {
  if (!x.defined() || !k0.defined() || !k1.defined() || !dst.defined() || x.dim() != 5 ||
      k0.dim() != 5 || k1.dim() != 5 || dst.dim() != 5 || k0.size(4) != 1 || k1.size(4) != 2 ||
      k0.sizes().slice(0, 4) != k1.sizes().slice(0, 4) || a < 0 || a > 1 || p < 0 || p > 1) {
    return false;
  }
  const int64_t c = k1.size(0);
  if (bias.defined() && (bias.dim() != 1 || bias.size(0) != c)) return false;
  if (!dst.device().is_cpu() || dst.scalar_type() != x.scalar_type() || !dst.is_contiguous() ||
      dst.size(0) != x.size(0) || dst.size(1) != c) {
    return false;
  }
  for (int axis = 0; axis < 3; ++axis) {
    if (dst.size(2 + axis) != 2 * x.size(2 + axis)) return false;
  }
  DirectConv3dOptions o;
  o.padding = {0, 0, 0};
  o.out_size = {x.size(2), x.size(3), x.size(4)};
  o.relu = relu;
  o.max_out_channels = 2 * c;
  // (2C, Cin, ka, kp, 2): channel 2c + q is parity q, parity 0's kernel with a zero second tap.
  const auto combined = at::stack({at::constant_pad_nd(k0.to(k1.scalar_type()), {0, 1}), k1}, 1)
                            .reshape({2 * c, k1.size(1), k1.size(2), k1.size(3), 2});
  if (!DirectConv3dApplies(x, combined, o)) return false;
  const auto pair_bias = bias.defined() ? bias.view({c, 1}).expand({c, 2}).reshape({2 * c}) : bias;
  Prepared prep;
  Prepare(x, combined, pair_bias, o, prep);
  prep.p.pairs = true;
  prep.p.dst_add = add;
  prep.p.pa = static_cast<int>(a);
  prep.p.pp = static_cast<int>(p);
  if (x.scalar_type() == at::kBFloat16) {
    prep.p.y16 = reinterpret_cast<uint16_t*>(dst.data_ptr<at::BFloat16>());
  } else {
    prep.p.y = dst.data_ptr<float>();
  }
  RunPrepared(prep.p);
  return true;
}

at::Tensor DirectConv3dWeightGrad(const at::Tensor& x,
                                  const at::Tensor& g,
                                  std::array<int64_t, 3> kernel,
                                  const DirectConv3dOptions& options,
                                  int64_t stride_dh) {
  options.Check();
  CheckArg(stride_dh == 1 || stride_dh == 2, "DirectConv3dWeightGrad: stride_dh must be 1 or 2");
  CheckArg(g.defined() && g.dim() == 5 && x.defined() && x.dim() == 5,
           "DirectConv3dWeightGrad: x and g must be 5-D");
  DirectConv3dOptions o = options;
  o.max_out_channels = std::max<int64_t>(1, g.size(1));
  const auto probe = at::empty({g.size(1), x.size(1), kernel[0], kernel[1], kernel[2]},
                               x.options().dtype(at::kFloat));
  c10::AutoGradMode no_grad(false);  // a gradient, not itself differentiated
  CheckArg(
      DirectConv3dApplies(x, probe, o),
      "DirectConv3dWeightGrad: not applicable (" + o.ToString() + "; see DirectConv3dApplies)");
  const bool bf16 = x.scalar_type() == at::kBFloat16;
  CheckArg(!bf16 || (DirectConv3dTakesBf16() && kernel[2] == 3 && o.padding[2] == 1),
           "DirectConv3dWeightGrad: bf16 needs AVX512-BF16 and kW = 3 with W padding 1");
  CheckArg((x.scalar_type() == at::kFloat || bf16) && g.device().is_cpu() &&
               g.scalar_type() == x.scalar_type() && g.stride(4) == 1 && g.size(0) == x.size(0),
           "DirectConv3dWeightGrad: g must be a CPU (B, Cout, D', H', W') of x's dtype (float32, "
           "or bf16) with contiguous rows");
  for (int axis = 0; axis < 3; ++axis) {
    const int64_t stride = axis < 2 ? stride_dh : 1;
    const int64_t out = stride == 1
                            ? DirectConv3dOutSize(x, probe, o, axis)
                            : (x.size(2 + axis) + 2 * o.padding[axis] - kernel[axis]) / 2 + 1;
    CheckArg(g.size(2 + axis) == out,
             "DirectConv3dWeightGrad: g's size must be the forward's output size");
  }
  direct_conv::WeightGradProblem p;
  if (bf16) {
    p.x_bf16 = reinterpret_cast<const uint16_t*>(x.data_ptr<at::BFloat16>());
    p.g_bf16 = reinterpret_cast<const uint16_t*>(g.data_ptr<at::BFloat16>());
  } else {
    p.x = x.data_ptr<float>();
    p.g = g.data_ptr<float>();
  }
  p.x_b = x.stride(0);
  p.x_c = x.stride(1);
  p.x_d = x.stride(2);
  p.x_h = x.stride(3);
  p.g_b = g.stride(0);
  p.g_c = g.stride(1);
  p.g_d = g.stride(2);
  p.g_h = g.stride(3);
  p.batch = x.size(0);
  p.cin = x.size(1);
  p.din = x.size(2);
  p.hin = x.size(3);
  p.win = x.size(4);
  p.cout = g.size(1);
  p.dout = g.size(2);
  p.hout = g.size(3);
  p.wout = g.size(4);
  p.kd = static_cast<int>(kernel[0]);
  p.kh = static_cast<int>(kernel[1]);
  p.kw = static_cast<int>(kernel[2]);
  p.pd = static_cast<int>(o.padding[0]);
  p.ph = static_cast<int>(o.padding[1]);
  p.pw = static_cast<int>(o.padding[2]);
  p.sd = p.sh = static_cast<int>(stride_dh);
  // One partial sum per chunk of items, one chunk per thread, added at the end: no atomics, a
  // fixed order per thread count, and no reliance on which thread runs which chunk.
  const int64_t items = p.Items();
  const int64_t chunks = std::max<int64_t>(1, std::min<int64_t>(at::get_num_threads(), items));
  auto partial = at::zeros({chunks, probe.numel()}, x.options().dtype(at::kDouble));
#if defined(M3VS_HAVE_DIRECT_CONV3D)
  const auto run = bf16 ? direct_conv::WeightGradAvx512Bf16
                   : SelectedConv3dKernel() == Conv3dKernel::kAvx512 ? direct_conv::WeightGradAvx512
                                                                     : direct_conv::WeightGradAvx2;
  double* base = partial.data_ptr<double>();
  at::parallel_for(0, chunks, 1, [&](int64_t chunk_begin, int64_t chunk_end) {
    for (int64_t c = chunk_begin; c < chunk_end; ++c) {
      run(p, items * c / chunks, items * (c + 1) / chunks, base + c * probe.numel());
    }
  });
#endif
  return partial.sum(0).to(at::kFloat).view(probe.sizes());
}

namespace {

// Whether full (B, C, 2D, 2H, 2W) and the parities y0, y1 (B, C, D, H, W) suit the row kernels:
// float32 CPU tensors (or bf16 where DirectConv3dTakesBf16), all contiguous, a SIMD kernel
// selected, a and p in {0, 1}.
bool ParityPairFits(
    const at::Tensor& full, int64_t a, int64_t p, const at::Tensor& y0, const at::Tensor& y1) {
  if (SelectedConv3dKernel() == Conv3dKernel::kAten || !full.defined() || !y0.defined() ||
      !y1.defined() || full.dim() != 5 || y0.dim() != 5 || y0.sizes() != y1.sizes()) {
    return false;
  }
  const auto type = full.scalar_type();
  if (type != at::kFloat && !(type == at::kBFloat16 && DirectConv3dTakesBf16())) return false;
  for (const auto* t : {&full, &y0, &y1}) {
    if (!t->device().is_cpu() || t->scalar_type() != type || !t->is_contiguous()) return false;
  }
  for (int axis = 0; axis < 5; ++axis) {
    if (full.size(axis) != (axis < 2 ? 1 : 2) * y0.size(axis)) return false;
  }
  return a >= 0 && a <= 1 && p >= 0 && p <= 1;
}

// Calls row(r, at) for every row r of the parities (B, C, D, H, W), in parallel, with `at` the
// element offset of its row (2d + a, 2h + p) in the full tensor.
template <typename Row>
void ForEachParityRow(const at::Tensor& y0, int64_t a, int64_t p, Row row) {
  const int64_t depth = y0.size(2), height = y0.size(3), width = y0.size(4);
  const int64_t rows = y0.size(0) * y0.size(1) * depth * height;
  at::parallel_for(0, rows, 64, [&](int64_t begin, int64_t end) {
    for (int64_t r = begin; r < end; ++r) {
      const int64_t h = r % height, d = (r / height) % depth, bc = r / (height * depth);
      row(r, ((bc * 2 * depth + 2 * d + a) * 2 * height + 2 * h + p) * 2 * width);
    }
  });
}

}  // namespace

bool StoreParityPair(const at::Tensor& dst,
                     int64_t a,
                     int64_t p,
                     const at::Tensor& y0,
                     const at::Tensor& y1,
                     bool add) {
  if (!ParityPairFits(dst, a, p, y0, y1)) return false;
#if defined(M3VS_HAVE_DIRECT_CONV3D)
  const int64_t width = y0.size(4);
  if (dst.scalar_type() == at::kBFloat16) {
    auto* out = reinterpret_cast<uint16_t*>(dst.data_ptr<at::BFloat16>());
    const auto* even = reinterpret_cast<const uint16_t*>(y0.data_ptr<at::BFloat16>());
    const auto* odd = reinterpret_cast<const uint16_t*>(y1.data_ptr<at::BFloat16>());
    ForEachParityRow(y0, a, p, [&](int64_t r, int64_t at) {
      direct_conv::InterleaveRowAvx512Bf16(out + at, even + r * width, odd + r * width, width, add);
    });
    return true;
  }
  const auto run = SelectedConv3dKernel() == Conv3dKernel::kAvx512
                       ? direct_conv::InterleaveRowAvx512
                       : direct_conv::InterleaveRowAvx2;
  float* out = dst.data_ptr<float>();
  const float *even = y0.data_ptr<float>(), *odd = y1.data_ptr<float>();
  ForEachParityRow(y0, a, p, [&](int64_t r, int64_t at) {
    run(out + at, even + r * width, odd + r * width, width, add);
  });
  return true;
#else
  return false;
#endif
}

bool LoadParityPair(
    const at::Tensor& src, int64_t a, int64_t p, const at::Tensor& y0, const at::Tensor& y1) {
  if (!ParityPairFits(src, a, p, y0, y1)) return false;
#if defined(M3VS_HAVE_DIRECT_CONV3D)
  const int64_t width = y0.size(4);
  if (src.scalar_type() == at::kBFloat16) {
    const auto* in = reinterpret_cast<const uint16_t*>(src.data_ptr<at::BFloat16>());
    auto* even = reinterpret_cast<uint16_t*>(y0.data_ptr<at::BFloat16>());
    auto* odd = reinterpret_cast<uint16_t*>(y1.data_ptr<at::BFloat16>());
    ForEachParityRow(y0, a, p, [&](int64_t r, int64_t at) {
      direct_conv::DeinterleaveRowAvx512Bf16(even + r * width, odd + r * width, in + at, width);
    });
    return true;
  }
  const auto run = SelectedConv3dKernel() == Conv3dKernel::kAvx512
                       ? direct_conv::DeinterleaveRowAvx512
                       : direct_conv::DeinterleaveRowAvx2;
  const float* in = src.data_ptr<float>();
  float *even = y0.data_ptr<float>(), *odd = y1.data_ptr<float>();
  ForEachParityRow(y0, a, p, [&](int64_t r, int64_t at) {
    run(even + r * width, odd + r * width, in + at, width);
  });
  return true;
#else
  return false;
#endif
}

}  // namespace m3vs::model
