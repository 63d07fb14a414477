// Loss speed at the paper's training size: 640x512 images, B = 1, V = 3 (1 reference + 2
// sources), depth at 160x128, DTU-like cameras. Each term is timed alone (forward only, and the
// total also forward + backward), plus the VGG16 forward of all three views (layers 8/15/22,
// random weights: the speed does not depend on them) and its convolutions one by one, ATen's
// against oneDNN's Winograd. See BENCHMARKS.md "Loss" and "Winograd VGG16".
#include <ATen/ATen.h>
#include <benchmark/benchmark.h>
#include <torch/autograd.h>

#include <cstdlib>

#include "m3vs/loss/multi_metric_loss.h"
#include "m3vs/loss/vgg16_winograd.h"
#include "m3vs/util/cpu_allocator.h"
#include "m3vs/util/logging.h"
#include "m3vs/util/system.h"

namespace {

// Intra-op threads: $M3VS_BENCH_THREADS, else every core.
void SetThreads() {
  const char* env = std::getenv("M3VS_BENCH_THREADS");
  m3vs::SetNumThreads(env ? std::atoi(env) : 0);
}

using namespace m3vs::loss;

constexpr int64_t kH = 512;
constexpr int64_t kW = 640;
constexpr int64_t kViews = 3;

struct BenchData {
  at::Tensor images, intrinsics, extrinsics, depth;
  VggFeatures features;
};

m3vs::loss::Vgg16& Vgg() {
  static Vgg16 vgg = [] {
    m3vs::SetLogLevel(m3vs::LogLevel::kError);  // the random-weights warning is expected here
    return MakeVgg16(std::nullopt, 0);
  }();
  return vgg;
}

const BenchData& Data() {
  static const BenchData data = [] {
    at::manual_seed(0);
    BenchData d;
    d.images = at::rand({1, kViews, 3, kH, kW});
    // DTU training K (1/4 grid) scaled to the image resolution.
    const auto k =
        at::tensor(
            {361.54125 * 4, 0.0, 82.900625 * 4, 0.0, 360.3975 * 4, 66.383875 * 4, 0.0, 0.0, 1.0})
            .view({1, 1, 3, 3});
    d.intrinsics = k.expand({1, kViews, 3, 3}).contiguous();
    auto e = at::eye(4).view({1, 1, 4, 4}).repeat({1, kViews, 1, 1});
    e[0][1][0][3] = -60.0;  // 60 mm baselines
    e[0][2][0][3] = 60.0;
    d.extrinsics = e;
    d.depth = 700.0 + 20.0 * at::rand({1, kH / 4, kW / 4});
    d.features = ComputeVggFeatures(Vgg(), d.images, {8, 15, 22});
    return d;
  }();
  return data;
}

LossInputs Inputs(const at::Tensor& depth) {
  const auto& d = Data();
  LossInputs in;
  in.images = d.images;
  in.intrinsics = d.intrinsics;
  in.extrinsics = d.extrinsics;
  in.depth = depth;
  in.features = &d.features;
  return in;
}

enum Term { kPhoto, kSsim, kSmooth, kFeature, kAll };

LossOptions Only(Term t) {
  LossOptions o;
  if (t == kAll) return o;
  o.photo.enabled = t == kPhoto;
  o.ssim.enabled = t == kSsim;
  o.smooth.enabled = t == kSmooth;
  o.feature.enabled = t == kFeature;
  return o;
}

void BM_Term(benchmark::State& state) {
  SetThreads();
  const MultiMetricLoss loss(Only(static_cast<Term>(state.range(0))));
  const auto in = Inputs(Data().depth);
  torch::NoGradGuard no_grad;
  for (auto _ : state) benchmark::DoNotOptimize(loss.Compute(in).total.item<double>());
}
BENCHMARK(BM_Term)
    ->ArgName("term(0=photo,1=ssim,2=smooth,3=feature,4=all)")
    ->DenseRange(0, 4)
    ->Unit(benchmark::kMillisecond);

void BM_TermForwardBackward(benchmark::State& state) {
  SetThreads();
  const MultiMetricLoss loss(Only(static_cast<Term>(state.range(0))));
  for (auto _ : state) {
    auto depth = Data().depth.clone().requires_grad_(true);
    loss.Compute(Inputs(depth)).total.backward();
    benchmark::DoNotOptimize(depth.grad().data_ptr());
  }
}
BENCHMARK(BM_TermForwardBackward)
    ->ArgName("term(0=photo,1=ssim,2=smooth,3=feature,4=all)")
    ->DenseRange(0, 4)
    ->Unit(benchmark::kMillisecond);

// path 1: oneDNN's Winograd convolutions where built (vgg16_winograd.h), 0: ATen's.
void BM_VggForwardThreeViews(benchmark::State& state) {
  SetThreads();
  setenv("M3VS_VGG_WINOGRAD", state.range(0) ? "1" : "0", 1);
  const auto& images = Data().images;
  ComputeVggFeatures(Vgg(), images, {8, 15, 22});  // the oneDNN plan, outside the timing
  for (auto _ : state) {
    const auto f = ComputeVggFeatures(Vgg(), images, {8, 15, 22});
    benchmark::DoNotOptimize(f.maps[2].data_ptr());
  }
  unsetenv("M3VS_VGG_WINOGRAD");
  state.counters["GFLOP/s"] = benchmark::Counter(
      546.979e9 * static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_VggForwardThreeViews)
    ->ArgName("winograd")
    ->DenseRange(0, 1)
    ->Unit(benchmark::kMillisecond)
    ->Iterations(2);

// One VGG16 conv + ReLU on one image at the size it runs at for a 640x512 input, channels-last
// float32: ATen's (oneDNN direct) against VggWinograd's. Args: Cin, Cout, H, W, winograd.
void BM_VggConv(benchmark::State& state) {
  SetThreads();
  const int64_t cin = state.range(0), cout = state.range(1), h = state.range(2), w = state.range(3);
  const auto x = at::rand({1, cin, h, w}).contiguous(at::MemoryFormat::ChannelsLast);
  const std::vector<VggStep> steps{{at::randn({cout, cin, 3, 3}) * 0.05, at::zeros({cout}), true}};
  VggWinograd runner;
  c10::NoGradGuard no_grad;
  auto once = [&] {
    if (state.range(4)) return runner.Run(x, steps).value().front();
    return at::conv2d(x, steps[0].weight, steps[0].bias, 1, 1).relu_();
  };
  if (state.range(4) && !runner.Run(x, steps)) {
    state.SkipWithError("VggWinograd does not run in this build");
    return;
  }
  for (auto _ : state) benchmark::DoNotOptimize(once().data_ptr());
  state.counters["GFLOP/s"] =
      benchmark::Counter(2.0 * 9 * cin * cout * h * w * static_cast<double>(state.iterations()),
                         benchmark::Counter::kIsRate);
}
BENCHMARK(BM_VggConv)
    ->ArgNames({"cin", "cout", "h", "w", "winograd"})
    ->ArgsProduct({{64}, {64}, {512}, {640}, {0, 1}})
    ->ArgsProduct({{128}, {128}, {256}, {320}, {0, 1}})
    ->ArgsProduct({{256}, {256}, {128}, {160}, {0, 1}})
    ->ArgsProduct({{512}, {512}, {64}, {80}, {0, 1}})
    ->Unit(benchmark::kMillisecond)
    ->MinTime(0.5);

}  // namespace

int main(int argc, char** argv) {
  m3vs::InstallCachingCpuAllocator();  // as m3vs train: page faults would dominate otherwise
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  SetThreads();
  Data();  // build the inputs (and their VGG features) outside the timed loops
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
