// Synthesis speed: rendering one DTU-size view (1600x1200, 2x2 supersampling, 1 light), the GT
// depth of one view, the 7-light 640x512 training view, and the whole 49-view scan layout.
// Results and the commands are in BENCHMARKS.md ("Synthesis").
#include <benchmark/benchmark.h>

#include <filesystem>
#include <string>
#include <system_error>

#include "m3vs/synth/synthesize.h"

namespace {

using m3vs::synth::SynthOptions;

void BM_RenderScanView(benchmark::State& state) {
  SynthOptions o;
  o.render.supersampling = static_cast<int>(state.range(0));
  const auto cams = m3vs::synth::ScanCameras(o);
  const auto scene = m3vs::synth::ScanScene(o, 1);
  const auto lights = m3vs::synth::MakeLightingConditions(o.seed);
  for (auto _ : state) {
    auto images =
        m3vs::synth::RenderImages(scene, cams[0], o.ScanImageSize(), {lights[3]}, o.render);
    benchmark::DoNotOptimize(images[0].data);
  }
  state.SetItemsProcessed(state.iterations() * 1600 * 1200);
  state.SetLabel("1600x1200, " + std::to_string(o.render.supersampling) + "x" +
                 std::to_string(o.render.supersampling) + " samples, 1 light");
}
BENCHMARK(BM_RenderScanView)->Arg(1)->Arg(2)->Arg(3)->Unit(benchmark::kMillisecond);

void BM_RenderGtDepth(benchmark::State& state) {
  SynthOptions o;
  const auto cams = m3vs::synth::ScanCameras(o);
  const auto scene = m3vs::synth::ScanScene(o, 1);
  for (auto _ : state) {
    auto depth = m3vs::synth::RenderDepth(scene, cams[0], o.ScanImageSize(), o.ValidDepthRange());
    benchmark::DoNotOptimize(depth.depth.data);
  }
  state.SetLabel("1600x1200 z-depth at pixel centres");
}
BENCHMARK(BM_RenderGtDepth)->Unit(benchmark::kMillisecond);

void BM_RenderTrainingView(benchmark::State& state) {
  SynthOptions o;
  const auto cams = m3vs::synth::TrainingImageCameras(o);
  const auto scene = m3vs::synth::ScanScene(o, 1);
  const auto lights = m3vs::synth::MakeLightingConditions(o.seed);
  for (auto _ : state) {
    auto images =
        m3vs::synth::RenderImages(scene, cams[0], o.TrainingImageSize(), lights, o.render);
    benchmark::DoNotOptimize(images[0].data);
  }
  state.SetLabel("640x512, 2x2 samples, 7 lights");
}
BENCHMARK(BM_RenderTrainingView)->Unit(benchmark::kMillisecond);

// The whole scan layout of one scan: 49 views at 1600x1200 (2x2), cams, pair.txt, GT depth PFMs
// (arg 1) or not (arg 0), GT points at 0.2 mm, ObsMask, Plane; written to a temporary folder.
void BM_SynthesizeScan(benchmark::State& state) {
  SynthOptions o;
  o.layout = m3vs::synth::SynthLayout::kScan;
  o.write_depth_gt = state.range(0) != 0;
  o.progress = false;
  const auto dir = std::filesystem::temp_directory_path() / "m3vs_synth_bench";
  for (auto _ : state) {
    std::error_code ec;
    std::filesystem::remove_all(dir, ec);
    auto result = m3vs::synth::Synthesize(o, dir);
    benchmark::DoNotOptimize(result.scans.size());
  }
  std::error_code ec;
  std::filesystem::remove_all(dir, ec);
  state.SetLabel(std::string("49 views 1600x1200 2x2, ") + (o.write_depth_gt ? "with" : "without") +
                 " depth_gt");
}
BENCHMARK(BM_SynthesizeScan)->Arg(0)->Arg(1)->Unit(benchmark::kSecond)->Iterations(1);

}  // namespace

BENCHMARK_MAIN();
