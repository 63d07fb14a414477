// Model speed: the 3-D U-Net (GFLOP/s), the variance cost volume (fused vs ATen), and a small full
// forward pass (fp32 and bf16). Results and the commands are in BENCHMARKS.md ("Model").
#include <ATen/ATen.h>
#include <benchmark/benchmark.h>
#include <torch/csrc/autograd/grad_mode.h>

#include <array>
#include <chrono>
#include <cstdlib>
#include <string>
#include <vector>

#include "m3vs/model/batch_norm_relu.h"
#include "m3vs/model/cost_regularization.h"
#include "m3vs/model/cost_volume.h"
#include "m3vs/model/direct_conv3d.h"
#include "m3vs/model/direct_conv3d_grad.h"
#include "m3vs/model/layers.h"
#include "m3vs/model/m3vsnet.h"
#include "m3vs/util/cpu_allocator.h"
#include "m3vs/util/system.h"

namespace {

using m3vs::model::CostRegNet;
using m3vs::model::M3vsNet;
using m3vs::model::M3vsNetOptions;
using m3vs::model::Precision;

// Multiply-adds x 2 of CostRegNet on a (1, 32, D, H, W) volume.
double CostRegNetFlops(int64_t d, int64_t h, int64_t w) {
  const double n0 = double(d) * h * w, n1 = n0 / 8, n2 = n0 / 64, n3 = n0 / 512;
  const double macs =
      27 * (32 * 8 * n0 + 8 * 16 * n1 + 16 * 16 * n1 + 16 * 32 * n2 + 32 * 32 * n2 + 32 * 64 * n3 +
            64 * 64 * n3 + 64 * 32 * n3 + 32 * 16 * n2 + 16 * 8 * n1 + 8 * 1 * n0);
  return 2 * macs;
}

// V cameras 10 mm apart along x with K = (f, 0, cx; 0, f, cy): (1, V, 3, 3) and (1, V, 4, 4).
struct Rig {
  at::Tensor k, e;
};
Rig MakeRig(int64_t v, float f, float cx, float cy) {
  Rig r;
  r.k = at::tensor({f, 0.0f, cx, 0.0f, f, cy, 0.0f, 0.0f, 1.0f})
            .view({1, 1, 3, 3})
            .expand({1, v, 3, 3});
  r.e = at::eye(4).view({1, 1, 4, 4}).repeat({1, v, 1, 1});
  for (int64_t i = 0; i < v; ++i) r.e.select(1, i)[0][0][3] = -10.0f * i;
  return r;
}

void BM_CostRegNet(benchmark::State& state) {
  m3vs::SetNumThreads(0);
  const int64_t d = state.range(0), h = state.range(1), w = state.range(2);
  const bool bf16 = state.range(3) != 0;
  CostRegNet net;
  net->eval();
  torch::InferenceMode guard;
  auto volume = at::rand({1, 32, d, h, w});
  if (bf16) volume = volume.to(at::kBFloat16);
  for (auto _ : state) benchmark::DoNotOptimize(net->forward(volume).data_ptr());
  const double flops = CostRegNetFlops(d, h, w);
  state.counters["GFLOP"] = flops / 1e9;
  state.counters["GFLOP/s"] =
      benchmark::Counter(flops * state.iterations() / 1e9, benchmark::Counter::kIsRate);
  state.SetLabel(std::string(bf16 ? "bf16 " : "fp32 ") + std::to_string(d) + "x" +
                 std::to_string(h) + "x" + std::to_string(w));
}
BENCHMARK(BM_CostRegNet)
    ->Args({48, 32, 40, 0})
    ->Args({48, 32, 40, 1})
    ->Args({192, 32, 40, 0})
    ->Args({192, 128, 160, 0})  // 640x512, D = 192 (M3VS_CONV3D=aten: the oneDNN-only U-Net)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// The machine's fp32 matrix-multiply rate in this run (2048^3 sgemm), the reference for the
// layers' GFLOP/s below.
void BM_Sgemm(benchmark::State& state) {
  m3vs::SetNumThreads(0);
  auto a = at::rand({2048, 2048}), b = at::rand({2048, 2048});
  for (auto _ : state) benchmark::DoNotOptimize(at::mm(a, b).data_ptr());
  state.counters["GFLOP/s"] = benchmark::Counter(
      2.0 * 2048 * 2048 * 2048 * state.iterations() / 1e9, benchmark::Counter::kIsRate);
}
BENCHMARK(BM_Sgemm)->Unit(benchmark::kMillisecond)->UseRealTime();

// One stride-1 k3 layer of the U-Net, (1, Cin, D, H, W) -> Cout, through oneDNN (kernel 0:
// layers' Conv3d with M3VS_CONV3D=aten) or the direct kernel (1: AVX2, 2: AVX-512), which is
// called here for any Cout so that the comparison covers the wide layers too. slab 1: the
// depth-slab form inference uses (D + 2 planes in, no padding along D); slab 0: the whole
// volume with padding 1 (training, and the U-Net's inner layers).
void BM_Conv3dLayer(benchmark::State& state) {
  m3vs::SetNumThreads(0);
  const int64_t cin = state.range(0), cout = state.range(1), d = state.range(2), h = state.range(3),
                w = state.range(4), slab = state.range(5), kernel = state.range(6);
  const char* names[] = {"aten", "avx2", "avx512"};
  setenv("M3VS_CONV3D", names[kernel], 1);
  if (m3vs::model::ToString(m3vs::model::SelectedConv3dKernel()) != names[kernel]) {
    unsetenv("M3VS_CONV3D");
    state.SkipWithError("kernel not available on this CPU");
    return;
  }
  torch::InferenceMode guard;
  auto x = at::rand({1, cin, d + (slab ? 2 : 0), h, w}),
       weight = at::randn({cout, cin, 3, 3, 3}) * 0.1, bias = at::randn({cout});
  m3vs::model::DirectConv3dOptions o;
  o.max_out_channels = cout;
  o.padding = {slab ? 0 : 1, 1, 1};
  for (auto _ : state) {
    auto y = kernel == 0 ? m3vs::model::Conv3d(x, weight, bias, 1, o.padding)
                         : m3vs::model::DirectConv3d(x, weight, bias, o);
    benchmark::DoNotOptimize(y.data_ptr());
  }
  unsetenv("M3VS_CONV3D");
  const double flops = 2.0 * 27 * cin * cout * double(d) * h * w;
  state.counters["GFLOP/s"] =
      benchmark::Counter(flops * state.iterations() / 1e9, benchmark::Counter::kIsRate);
  state.SetLabel(std::string(names[kernel]) + " " + std::to_string(cin) + "->" +
                 std::to_string(cout) + " " + std::to_string(d) + "x" + std::to_string(h) + "x" +
                 std::to_string(w) + (slab ? " slab" : " volume"));
}
// conv0 as a 16-plane slab (640x512 and DTU size) and as a whole 640x512 volume; prob likewise;
// then conv2, conv4 and conv6 (whole volumes at 640x512).
BENCHMARK(BM_Conv3dLayer)
    ->ArgsProduct({{32}, {8}, {16}, {128}, {160}, {1, 0}, {0, 1, 2}})
    ->ArgsProduct({{32}, {8}, {16}, {296}, {400}, {1}, {0, 2}})
    ->ArgsProduct({{32}, {8}, {192}, {128}, {160}, {0}, {0, 2}})
    ->ArgsProduct({{8}, {1}, {16}, {128}, {160}, {1}, {0, 2}})
    ->ArgsProduct({{8}, {1}, {192}, {128}, {160}, {0}, {0, 2}})
    ->ArgsProduct({{16}, {16}, {96}, {64}, {80}, {0}, {0, 2}})
    ->ArgsProduct({{32}, {32}, {48}, {32}, {40}, {0}, {0, 2}})
    ->ArgsProduct({{64}, {64}, {24}, {16}, {20}, {0}, {0, 2}})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// The same layers in bf16 inference as Conv3d routes them: direct = 1 as it is (the direct
// kernel's bf16 rows where the CPU has AVX512-BF16), direct = 0 with M3VS_CPU_BF16=0 (oneDNN's
// bf16 convolution: conv0 in depth pairs, the others as they are), direct = 2 the direct
// kernel on a layer that Conv3d leaves to oneDNN. GFLOP/s of the real multiply-adds.
void BM_Conv3dLayerBf16(benchmark::State& state) {
  m3vs::SetNumThreads(0);
  const int64_t cin = state.range(0), cout = state.range(1), d = state.range(2), h = state.range(3),
                w = state.range(4), slab = state.range(5), direct = state.range(6);
  if (direct >= 1 && !m3vs::model::DirectConv3dTakesBf16()) {
    state.SkipWithError("no AVX512-BF16 direct kernel on this CPU");
    return;
  }
  if (direct == 0) setenv("M3VS_CPU_BF16", "0", 1);
  torch::InferenceMode guard;
  auto x = at::rand({1, cin, d + (slab ? 2 : 0), h, w}).to(at::kBFloat16);
  auto weight = (at::randn({cout, cin, 3, 3, 3}) * 0.1).to(at::kBFloat16);
  auto bias = at::randn({cout}).to(at::kBFloat16);
  const std::vector<int64_t> padding{slab ? 0 : 1, 1, 1};
  m3vs::model::DirectConv3dOptions o;  // direct = 2: the kernel on any channel count
  o.max_out_channels = cout;
  o.padding = {padding[0], padding[1], padding[2]};
  for (auto _ : state) {
    auto y = direct == 2 ? m3vs::model::DirectConv3d(x, weight, bias, o)
                         : m3vs::model::Conv3d(x, weight, bias, 1, padding);
    benchmark::DoNotOptimize(y.data_ptr());
  }
  unsetenv("M3VS_CPU_BF16");
  const double flops = 2.0 * 27 * cin * cout * double(d) * h * w;
  state.counters["GFLOP/s"] =
      benchmark::Counter(flops * state.iterations() / 1e9, benchmark::Counter::kIsRate);
  state.SetLabel(std::string(direct ? "direct bf16 " : "oneDNN bf16 ") + std::to_string(cin) +
                 "->" + std::to_string(cout) + " " + std::to_string(d) + "x" + std::to_string(h) +
                 "x" + std::to_string(w) + (slab ? " slab" : " volume"));
}
// conv0 as a 16-plane slab at 640x512 and at DTU size, prob as a slab, 16 -> 8 at conv11's
// input size (its parities have 1-2 taps per axis), then conv2, conv4 and conv6.
BENCHMARK(BM_Conv3dLayerBf16)
    ->ArgsProduct({{32}, {8}, {16}, {128}, {160}, {1}, {0, 1}})
    ->ArgsProduct({{32}, {8}, {16}, {296}, {400}, {1}, {0, 1}})
    ->ArgsProduct({{8}, {1}, {16}, {128}, {160}, {1}, {0, 1}})
    ->ArgsProduct({{16}, {8}, {96}, {64}, {80}, {0}, {0, 1}})
    ->ArgsProduct({{16}, {16}, {96}, {64}, {80}, {0}, {0, 2}})
    ->ArgsProduct({{32}, {32}, {48}, {32}, {40}, {0}, {0, 2}})
    ->ArgsProduct({{64}, {64}, {24}, {16}, {20}, {0}, {0, 2}})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// A transposed convolution of the U-Net's decoder in inference, added after ReLU into its skip
// sum (ConvTranspose3dStride2ReluAdd). path 0: as the U-Net runs it, each W-parity pair in one
// pass of the direct kernel straight into the sum (DirectConv3dParityPair); 1: the 8 parities
// through the direct kernel, then StoreParityPair adding each pair (conv11 before the pairs);
// 2: M3VS_CONV3D=aten, every parity through oneDNN (conv9 and conv7 before the pairs). range:
// Cin, Cout, D, H, W of the input, bf16, path. GFLOP/s of the real multiply-adds.
void BM_ConvTransposeLayer(benchmark::State& state) {
  m3vs::SetNumThreads(0);
  const int64_t cin = state.range(0), cout = state.range(1), d = state.range(2), h = state.range(3),
                w = state.range(4), path = state.range(6);
  const auto type = state.range(5) != 0 ? at::kBFloat16 : at::kFloat;
  if (type == at::kBFloat16 && !m3vs::model::DirectConv3dTakesBf16()) {
    state.SkipWithError("no AVX512-BF16 direct kernel on this CPU");
    return;
  }
  if (path == 2) setenv("M3VS_CONV3D", "aten", 1);
  torch::InferenceMode guard;
  auto x = at::rand({1, cin, d, h, w}).to(type);
  auto weight = (at::randn({cin, cout, 3, 3, 3}) * 0.1).to(type), bias = at::randn({cout});
  auto sum = at::rand({1, cout, 2 * d, 2 * h, 2 * w}).to(type);
  // path 1: the parities' correlation kernels, (a, p, q) at 4a + 2p + q.
  std::vector<at::Tensor> kernels;
  const auto taps = weight.transpose(0, 1).reshape({cout, cin, 27});
  for (int n = 0; n < 8; ++n) {
    std::vector<int64_t> index;
    const std::vector<int64_t> axis[2] = {{1}, {2, 0}};
    for (int64_t i : axis[n >> 2]) {
      for (int64_t j : axis[(n >> 1) & 1]) {
        for (int64_t k : axis[n & 1]) index.push_back(i * 9 + j * 3 + k);
      }
    }
    kernels.push_back(taps.index_select(2, at::tensor(index))
                          .view({cout, cin, n >> 2 ? 2 : 1, (n >> 1) & 1 ? 2 : 1, n & 1 ? 2 : 1}));
  }
  m3vs::model::DirectConv3dOptions o;
  o.padding = {0, 0, 0};
  o.out_size = {d, h, w};
  o.relu = true;
  o.max_out_channels = cout;
  const auto b = bias.to(type);
  for (auto _ : state) {
    if (path == 1) {
      for (int n = 0; n < 8; n += 2) {
        m3vs::model::StoreParityPair(sum,
                                     n >> 2,
                                     (n >> 1) & 1,
                                     m3vs::model::DirectConv3d(x, kernels[n], b, o),
                                     m3vs::model::DirectConv3d(x, kernels[n + 1], b, o),
                                     /*add=*/true);
      }
    } else {
      m3vs::model::ConvTranspose3dStride2ReluAdd(x, weight, bias, sum);
    }
    benchmark::DoNotOptimize(sum.data_ptr());
  }
  unsetenv("M3VS_CONV3D");
  const double flops = 2.0 * 27 * cin * cout * double(d) * h * w;
  state.counters["GFLOP/s"] =
      benchmark::Counter(flops * state.iterations() / 1e9, benchmark::Counter::kIsRate);
  const char* names[] = {"pairs", "parities+store", "aten"};
  state.SetLabel(std::string(names[path]) + (type == at::kBFloat16 ? " bf16 " : " fp32 ") +
                 std::to_string(cin) + "->" + std::to_string(cout) + " " + std::to_string(d) + "x" +
                 std::to_string(h) + "x" + std::to_string(w));
}
// conv11, conv9 and conv7 at 640x512 (D = 192), then conv11 and conv9 at DTU size.
BENCHMARK(BM_ConvTransposeLayer)
    ->ArgsProduct({{16}, {8}, {96}, {64}, {80}, {0, 1}, {0, 1, 2}})
    ->ArgsProduct({{32}, {16}, {48}, {32}, {40}, {0, 1}, {0, 1, 2}})
    ->ArgsProduct({{64}, {32}, {24}, {16}, {20}, {0, 1}, {0, 1, 2}})
    ->ArgsProduct({{16}, {8}, {96}, {148}, {200}, {0, 1}, {0, 1}})
    ->ArgsProduct({{32}, {16}, {48}, {74}, {100}, {0, 1}, {0, 1}})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// The direct kernel's weight gradient alone (DirectConv3dWeightGrad), k3 with padding 1 on a
// whole (1, Cin, D, H, W) volume: conv0 (32 -> 8) and prob (8 -> 1) at 640x512, D = 192, in
// float32 (range 5 = 0) and conv0 in bf16 (1: bf16 training, where the CPU has AVX512-BF16).
// GFLOP/s of the real multiply-adds.
void BM_WeightGrad(benchmark::State& state) {
  m3vs::SetNumThreads(0);
  const int64_t cin = state.range(0), cout = state.range(1), d = state.range(2), h = state.range(3),
                w = state.range(4);
  const bool bf16 = state.range(5) == 1;
  if (m3vs::model::SelectedConv3dKernel() == m3vs::model::Conv3dKernel::kAten) {
    state.SkipWithError("no AVX2/AVX-512 direct kernel on this CPU");
    return;
  }
  if (bf16 && !m3vs::model::DirectConv3dTakesBf16()) {
    state.SkipWithError("no AVX512-BF16 on this CPU");
    return;
  }
  torch::NoGradGuard no_grad;
  const auto type = bf16 ? at::kBFloat16 : at::kFloat;
  auto x = at::rand({1, cin, d, h, w}).to(type), g = at::randn({1, cout, d, h, w}).to(type);
  m3vs::model::DirectConv3dOptions o;
  o.max_out_channels = cout;
  for (auto _ : state) {
    benchmark::DoNotOptimize(m3vs::model::DirectConv3dWeightGrad(x, g, {3, 3, 3}, o).data_ptr());
  }
  const double flops = 2.0 * 27 * cin * cout * double(d) * h * w;
  state.counters["GFLOP/s"] =
      benchmark::Counter(flops * state.iterations() / 1e9, benchmark::Counter::kIsRate);
  state.SetLabel(std::to_string(cin) + "->" + std::to_string(cout) + " " + std::to_string(d) + "x" +
                 std::to_string(h) + "x" + std::to_string(w) + (bf16 ? " bf16" : " fp32"));
}
BENCHMARK(BM_WeightGrad)
    ->Args({32, 8, 192, 128, 160, 0})
    ->Args({8, 1, 192, 128, 160, 0})
    ->Args({32, 8, 192, 128, 160, 1})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// A 3x3 stride-1 2-D convolution of the feature net (inference, BatchNorm folded, ReLU) on V = 3
// views: direct = 0 through at::conv2d (oneDNN), 1 through the direct kernel on (B, C, 1, H, W)
// views (one plane). range: Cin, Cout, H, W.
void BM_Conv2dLayer(benchmark::State& state) {
  m3vs::SetNumThreads(0);
  const int64_t cin = state.range(0), cout = state.range(1), h = state.range(2), w = state.range(3),
                direct = state.range(4);
  torch::InferenceMode guard;
  auto x = at::rand({3, cin, h, w});
  auto weight = at::randn({cout, cin, 3, 3}) * 0.1, bias = at::randn({cout});
  m3vs::model::DirectConv3dOptions o;
  o.padding = {0, 1, 1};
  o.relu = true;
  o.max_out_channels = cout;
  for (auto _ : state) {
    auto y =
        direct == 1
            ? m3vs::model::DirectConv3d(x.unsqueeze(2), weight.unsqueeze(2), bias, o).squeeze(2)
            : at::conv2d(x, weight, bias, 1, 1).relu_();
    benchmark::DoNotOptimize(y.data_ptr());
  }
  const double flops = 2.0 * 9 * cin * cout * 3.0 * h * w;
  state.counters["GFLOP/s"] =
      benchmark::Counter(flops * state.iterations() / 1e9, benchmark::Counter::kIsRate);
  state.SetLabel(std::string(direct ? "direct " : "oneDNN ") + std::to_string(cin) + "->" +
                 std::to_string(cout) + " 3 x " + std::to_string(h) + "x" + std::to_string(w));
}
// The release feature net's conv0 (3 -> 8) and conv1 (8 -> 8) at 640x512 and at DTU size,
// conv3 (16 -> 16) at half and conv6 (32 -> 32) at a quarter of each.
BENCHMARK(BM_Conv2dLayer)
    ->ArgsProduct({{3}, {8}, {512}, {640}, {0, 1}})
    ->ArgsProduct({{3}, {8}, {1184}, {1600}, {0, 1}})
    ->ArgsProduct({{8}, {8}, {512}, {640}, {0, 1}})
    ->ArgsProduct({{8}, {8}, {1184}, {1600}, {0, 1}})
    ->ArgsProduct({{16}, {16}, {256}, {320}, {0, 1}})
    ->ArgsProduct({{16}, {16}, {592}, {800}, {0, 1}})
    ->ArgsProduct({{32}, {32}, {128}, {160}, {0, 1}})
    ->ArgsProduct({{32}, {32}, {296}, {400}, {0, 1}})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// The same 2-D layers under autograd (no bias, no ReLU: training's conv before its BatchNorm),
// forward + backward into x (except conv0's images) and the weight: direct = 0 at::conv2d
// (oneDNN), 1 DirectConv3dWithGrad on one-plane views.
void BM_Conv2dLayerGrad(benchmark::State& state) {
  m3vs::SetNumThreads(0);
  const int64_t cin = state.range(0), cout = state.range(1), h = state.range(2), w = state.range(3),
                direct = state.range(4);
  auto x = at::rand({3, cin, h, w}).set_requires_grad(cin != 3);
  auto weight = (at::randn({cout, cin, 3, 3}) * 0.1).set_requires_grad(true);
  m3vs::model::DirectConv3dOptions o;
  o.padding = {0, 1, 1};
  o.max_out_channels = cout;
  auto run = [&] {
    return direct == 1
               ? m3vs::model::DirectConv3dWithGrad(x.unsqueeze(2), weight.unsqueeze(2), {}, o)
                     .squeeze(2)
               : at::conv2d(x, weight, {}, 1, 1);
  };
  const auto upstream = at::randn_like(run().detach());
  for (auto _ : state) {
    weight.mutable_grad() = at::Tensor();
    if (x.requires_grad()) x.mutable_grad() = at::Tensor();
    run().backward(upstream);
    benchmark::DoNotOptimize(weight.grad().data_ptr());
  }
  state.SetLabel(std::string(direct ? "direct " : "oneDNN ") + std::to_string(cin) + "->" +
                 std::to_string(cout) + " 3 x " + std::to_string(h) + "x" + std::to_string(w));
}
BENCHMARK(BM_Conv2dLayerGrad)
    ->ArgsProduct({{3}, {8}, {512}, {640}, {0, 1}})
    ->ArgsProduct({{8}, {8}, {512}, {640}, {0, 1}})
    ->ArgsProduct({{16}, {16}, {256}, {320}, {0, 1}})
    ->ArgsProduct({{32}, {32}, {128}, {160}, {0, 1}})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// Times run() then backward of `upstream` per iteration, the gradients of `params` cleared
// first; sets the fwd_ms and bwd_ms counters and returns the backward's seconds per iteration.
template <typename Run>
double TimeForwardBackward(benchmark::State& state,
                           const Run& run,
                           const at::Tensor& upstream,
                           std::vector<at::Tensor> params) {
  double fwd = 0, bwd = 0;
  for (auto _ : state) {
    for (auto& p : params) p.mutable_grad() = at::Tensor();
    const auto t0 = std::chrono::steady_clock::now();
    auto y = run();
    const auto t1 = std::chrono::steady_clock::now();
    y.backward(upstream);
    benchmark::DoNotOptimize(params[0].grad().data_ptr());
    const auto t2 = std::chrono::steady_clock::now();
    fwd += std::chrono::duration<double>(t1 - t0).count();
    bwd += std::chrono::duration<double>(t2 - t1).count();
  }
  const double n = double(state.iterations());
  state.counters["fwd_ms"] = fwd / n * 1e3;
  state.counters["bwd_ms"] = bwd / n * 1e3;
  return bwd / n;
}

// One U-Net layer under autograd, as training runs it: forward, then backward of a random
// upstream gradient into the input and the weight. range: Cin, Cout, D, H, W (the input's) and
// op (0: Conv3d stride 1, 1: Conv3d stride 2, 2: ConvTranspose3dStride2) and bf16 (1: x in
// bf16, the float32 weight cast per call, as bf16 training runs the U-Net). Counters: the
// forward's and backward's ms, and the backward's GFLOP/s (grad input + grad weight: 2x the
// forward's multiply-adds).
void BM_LayerGrad(benchmark::State& state) {
  m3vs::SetNumThreads(0);
  const int64_t cin = state.range(0), cout = state.range(1), d = state.range(2), h = state.range(3),
                w = state.range(4), op = state.range(5), bf16 = state.range(6);
  auto x = at::rand({1, cin, d, h, w});
  if (bf16 == 1) x = x.to(at::kBFloat16);
  x.set_requires_grad(true);
  auto weight = (op == 2 ? at::randn({cin, cout, 3, 3, 3}) : at::randn({cout, cin, 3, 3, 3})) * 0.1;
  weight.set_requires_grad(true);
  auto run = [&] {
    const auto wt = weight.to(x.scalar_type());
    return op == 2 ? m3vs::model::ConvTranspose3dStride2(x, wt, {})
                   : m3vs::model::Conv3d(x, wt, {}, op == 1 ? 2 : 1, {1, 1, 1});
  };
  const auto upstream = at::randn_like(run().detach());
  const double bwd = TimeForwardBackward(state, run, upstream, {x, weight});
  const double out_points = double(upstream.numel()) / cout;
  const double macs = 27.0 * cin * cout * (op == 2 ? out_points / 8 : out_points);
  state.counters["bwd_GFLOP/s"] = 4 * macs / bwd / 1e9;
  const char* names[] = {"conv s1", "conv s2", "deconv s2"};
  state.SetLabel(std::string(names[op]) + " " + std::to_string(cin) + "->" + std::to_string(cout) +
                 " in " + std::to_string(d) + "x" + std::to_string(h) + "x" + std::to_string(w) +
                 (bf16 ? " bf16" : " fp32"));
}
// The training U-Net's layers at 640x512, D = 192 (1/4 features: 128x160), fp32 then bf16.
void UNetTrainingLayers(benchmark::internal::Benchmark* b) {
  const std::vector<std::vector<int64_t>> layers = {
      {32, 8, 192, 128, 160, 0},  // conv0
      {8, 16, 192, 128, 160, 1},  // conv1
      {16, 16, 96, 64, 80, 0},    // conv2
      {16, 32, 96, 64, 80, 1},    // conv3
      {32, 32, 48, 32, 40, 0},    // conv4
      {32, 64, 48, 32, 40, 1},    // conv5
      {64, 64, 24, 16, 20, 0},    // conv6
      {64, 32, 24, 16, 20, 2},    // conv7
      {32, 16, 48, 32, 40, 2},    // conv9
      {16, 8, 96, 64, 80, 2},     // conv11
      {8, 1, 192, 128, 160, 0},   // prob
  };
  for (int64_t bf16 : {0, 1}) {
    for (auto args : layers) {
      args.push_back(bf16);
      b->Args(args);
    }
  }
}
BENCHMARK(BM_LayerGrad)->Apply(UNetTrainingLayers)->Unit(benchmark::kMillisecond)->UseRealTime();

// Training BatchNorm + ReLU on (1, C, D, H, W), forward then backward, as the U-Net's layers run
// it. range: C, D, H, W, fused (0: ATen's batch_norm then relu_, 1: BatchNormReluTraining) and
// bf16 (1: x in bf16 with float32 parameters). Counters: forward and backward ms.
void BM_BatchNormRelu(benchmark::State& state) {
  m3vs::SetNumThreads(0);
  const int64_t c = state.range(0), fused = state.range(4), bf16 = state.range(5);
  auto x = at::randn({1, c, state.range(1), state.range(2), state.range(3)});
  if (bf16 == 1) x = x.to(at::kBFloat16);
  x.set_requires_grad(true);
  auto weight = (at::rand({c}) + 0.5).requires_grad_(),
       bias = (at::rand({c}) - 0.5).requires_grad_();
  auto mean = at::zeros({c}), var = at::ones({c});
  auto run = [&] {
    if (fused == 1) {
      return m3vs::model::BatchNormReluTraining(x, weight, bias, mean, var, 0.1, 1e-5, true);
    }
    return at::batch_norm(x, weight, bias, mean, var, true, 0.1, 1e-5, true).relu_();
  };
  const auto upstream = at::randn_like(run().detach());
  TimeForwardBackward(state, run, upstream, {x, weight, bias});
  state.SetLabel(std::string(fused ? "fused" : "aten") + (bf16 ? " bf16" : " fp32"));
}
void BatchNormReluShapes(benchmark::internal::Benchmark* b) {
  for (int64_t bf16 : {0, 1}) {
    for (const std::vector<int64_t>& shape :
         {std::vector<int64_t>{8, 192, 128, 160}, std::vector<int64_t>{16, 96, 64, 80}}) {
      for (int64_t fused : {0, 1}) {
        auto args = shape;
        args.push_back(fused);
        args.push_back(bf16);
        b->Args(args);
      }
    }
  }
}
BENCHMARK(BM_BatchNormRelu)
    ->Apply(BatchNormReluShapes)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

void BM_VarianceCostVolume(benchmark::State& state) {
  m3vs::SetNumThreads(0);
  const int64_t v = state.range(0), d = state.range(1), h = 32, w = 40;
  torch::InferenceMode guard;
  auto features = at::rand({1, v, 32, h, w});
  const auto [k, e] = MakeRig(v, 36.0f, 20.0f, 16.0f);
  auto depth_values = at::linspace(425.0, 935.0, d).view({1, d});
  for (auto _ : state) {
    benchmark::DoNotOptimize(
        m3vs::model::VarianceCostVolume(features, k, e, depth_values).data_ptr());
  }
  state.SetLabel("V=" + std::to_string(v) + " D=" + std::to_string(d) + " 32x40 grid");
}
BENCHMARK(BM_VarianceCostVolume)
    ->Args({3, 48})
    ->Args({5, 48})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// Fused vs ATen variance cost volume at the training feature size (160x128, C = 32, V = 3).
// range(0) = D, range(1) = 1 for the fused kernel / 0 for ATen, range(2) = 1 for forward +
// backward (w.r.t. the features) instead of a forward without autograd, range(3) = 1 for bf16
// features and volume (the fused forward only, as --precision bf16 runs it).
void BM_CostVolumeKernel(benchmark::State& state) {
  m3vs::SetNumThreads(0);
  const int64_t v = 3, c = 32, h = 128, w = 160, d = state.range(0);
  const bool fused = state.range(1) != 0, backward = state.range(2) != 0;
  const bool bf16 = state.range(3) != 0;
  m3vs::model::CostVolumeOptions options;
  options.kernel =
      fused ? m3vs::model::CostVolumeKernel::kFused : m3vs::model::CostVolumeKernel::kAten;
  auto features = at::rand({1, v, c, h, w}).to(bf16 ? at::kBFloat16 : at::kFloat);
  const auto [k, e] = MakeRig(v, 144.0f, 80.0f, 64.0f);
  auto depth_values = at::linspace(425.0, 935.0, d).view({1, d});
  if (backward) {
    features.set_requires_grad(true);
    auto upstream = at::randn({1, c, d, h, w});
    for (auto _ : state) {
      features.mutable_grad() = at::Tensor();
      m3vs::model::VarianceCostVolume(features, k, e, depth_values, options).backward(upstream);
      benchmark::DoNotOptimize(features.grad().data_ptr());
    }
  } else {
    torch::NoGradGuard no_grad;
    for (auto _ : state) {
      benchmark::DoNotOptimize(
          m3vs::model::VarianceCostVolume(features, k, e, depth_values, options).data_ptr());
    }
  }
  state.SetLabel(std::string(fused ? "fused" : "aten") + (backward ? " fwd+bwd" : " fwd") +
                 (bf16 ? " bf16" : " fp32") + " 160x128 C=32 V=3 D=" + std::to_string(d) +
                 " threads=" + std::to_string(at::get_num_threads()));
}
BENCHMARK(BM_CostVolumeKernel)
    ->ArgNames({"D", "fused", "bwd", "bf16"})
    ->Args({48, 0, 0, 0})
    ->Args({48, 1, 0, 0})
    ->Args({192, 0, 0, 0})
    ->Args({192, 1, 0, 0})
    ->Args({192, 1, 0, 1})
    ->Args({48, 0, 1, 0})
    ->Args({48, 1, 1, 0})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

void BM_Forward(benchmark::State& state) {
  m3vs::SetNumThreads(0);
  const int64_t h = 128, w = 160, v = 3, d = state.range(0);
  M3vsNetOptions options;
  options.precision = state.range(1) ? Precision::kBFloat16 : Precision::kFloat32;
  M3vsNet net(options);
  net->eval();
  torch::InferenceMode guard;
  auto images = at::rand({1, v, 3, h, w});
  const auto [k, e] = MakeRig(v, 144.0f, 80.0f, 64.0f);
  auto depth_values = at::linspace(425.0, 935.0, d).view({1, d});
  for (auto _ : state) {
    auto out = net->forward({images, k, e, depth_values});
    benchmark::DoNotOptimize(out.refined_depth.data_ptr());
  }
  state.SetLabel(std::string(options.precision == Precision::kBFloat16 ? "bf16" : "fp32") +
                 " 160x128 V=3 D=" + std::to_string(d) + " with normal-depth");
}
BENCHMARK(BM_Forward)->Args({48, 0})->Args({48, 1})->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

// As the CLI does: LibTorch's large CPU tensors come from m3vs's caching allocator, so neither
// kernel pays page faults for fresh buffers on every call (oneDNN's reorder buffers otherwise
// cost it a third of conv0's time here).
int main(int argc, char** argv) {
  m3vs::InstallCachingCpuAllocator();
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
