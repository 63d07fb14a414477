// Fusion speed on a DTU-sized problem: 49 views, 400x296 depth maps (K given at 1600x1184),
// 10 pair.txt sources each, exact depths of an analytic scene and a confidence map that 52% of
// the pixels pass (about 3 M points, as for a DTU scan). See BENCHMARKS.md "Fusion and evaluation".
#include <benchmark/benchmark.h>

#include <random>

#include "m3vs/fusion/depth_fusion.h"

#include "tests/fixtures/fusion_test_scene.h"

namespace {

using namespace m3vs::fusion;

struct BenchScene {
  std::vector<FusionView> views;
  m3vs::io::PairFile pairs;
};

const BenchScene& Scene() {
  static const BenchScene scene = [] {
    BenchScene s;
    testing::AnalyticScene geometry;
    geometry.plane_half = 6.0;  // the background fills every view
    const auto cams = testing::CapCameras(7, 7, 5.0, 0.3, 1400.0, 800.0, 592.0);
    for (size_t i = 0; i < cams.size(); ++i)
      s.views.push_back(testing::RenderView(
          geometry, cams[i], static_cast<int>(i), {1600, 1184}, {400, 296}, false, true));
    s.pairs = testing::NearestPairs(cams, 10);
    // Like a DTU confidence map: 52% of the pixels pass conf > 0.8, so about 3 M points result.
    std::mt19937 rng(1);
    std::uniform_real_distribution<float> uniform(0.f, 1.f);
    for (FusionView& v : s.views)
      for (int y = 0; y < v.confidence.rows; ++y)
        for (int x = 0; x < v.confidence.cols; ++x)
          v.confidence.at<float>(y, x) = uniform(rng) < 0.52f ? 0.9f : 0.5f;
    return s;
  }();
  return scene;
}

void BM_Fuse(benchmark::State& state) {
  const BenchScene& s = Scene();
  FusionOptions o;
  o.method = state.range(0) ? FusionMethod::kDynamic : FusionMethod::kMvsnet;
  o.show_progress = false;
  o.threads = static_cast<int>(state.range(1));  // 0 = every core
  size_t points = 0;
  for (auto _ : state) {
    const FusionResult r = FuseDepthMaps(s.views, s.pairs, o);
    points = r.cloud.size();
    benchmark::DoNotOptimize(r.cloud.points.data());
  }
  state.counters["points"] = static_cast<double>(points);
  state.SetLabel(o.method == FusionMethod::kMvsnet ? "mvsnet" : "dypcd");
}
// Args: method (0 mvsnet, 1 dypcd), threads (0 = every core; 1 gives the CPU time of the work on
// a loaded machine).
BENCHMARK(BM_Fuse)
    ->Args({0, 0})
    ->Args({1, 0})
    ->Args({0, 1})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
