// DTU evaluation speed at DTU size: a 3 M point reconstruction (noisy, denser than 0.2 mm)
// against a 2.5 M point STL cloud (0.2 mm grid) of a 316 x 316 mm height field, ObsMask at 1 mm.
// See BENCHMARKS.md "Fusion and evaluation".
#include <benchmark/benchmark.h>

#include <cmath>
#include <random>

#include "m3vs/eval/dtu_eval.h"
#include "m3vs/eval/point_sampling.h"

namespace {

using Points = std::vector<Eigen::Vector3f>;

double Height(double x, double y) { return 10.0 * std::sin(x / 30.0) * std::cos(y / 40.0); }

struct BenchData {
  Points pred, stl;
  m3vs::io::ObsMask mask;
  Eigen::Vector4d plane = Eigen::Vector4d(0, 0, 1, 15);  // z > -15
};

const BenchData& Data() {
  static const BenchData data = [] {
    BenchData d;
    const int n = 1580;  // 1580^2 = 2.5 M STL points at 0.2 mm
    for (int i = 0; i < n; ++i)
      for (int j = 0; j < n; ++j) {
        const double x = -158.0 + 0.2 * i, y = -158.0 + 0.2 * j;
        d.stl.emplace_back(x, y, Height(x, y));
      }
    std::mt19937 rng(3);
    std::uniform_real_distribution<double> u(-158.0, 158.0);
    std::normal_distribution<double> noise(0.0, 0.3);
    for (int k = 0; k < 3000000; ++k) {
      const double x = u(rng), y = u(rng);
      d.pred.emplace_back(x, y, Height(x, y) + noise(rng));
    }
    d.mask.bb_min = Eigen::Vector3d(-160, -160, -20);
    d.mask.bb_max = Eigen::Vector3d(160, 160, 20);
    d.mask.resolution = 1.0;
    d.mask.dims = {321, 321, 41};
    d.mask.mask.assign(321 * 321 * 41, 1);
    return d;
  }();
  return data;
}

void BM_EvaluateDtu(benchmark::State& state) {
  const BenchData& d = Data();
  m3vs::eval::DtuEvalOptions o;
  o.threads = static_cast<int>(state.range(0));
  m3vs::eval::DtuResult r;
  for (auto _ : state) r = m3vs::eval::EvaluateDtu(d.pred, d.stl, d.mask, d.plane, o);
  state.counters["acc"] = r.accuracy.mean;
  state.counters["comp"] = r.completeness.mean;
  state.counters["reduced"] = static_cast<double>(r.reduced_points);
}
BENCHMARK(BM_EvaluateDtu)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_ReducePoints(benchmark::State& state) {
  const BenchData& d = Data();
  size_t kept = 0;
  for (auto _ : state)
    kept = m3vs::eval::ReducePoints(d.pred, 0.2, 0, static_cast<int>(state.range(0))).size();
  state.counters["kept"] = static_cast<double>(kept);
}
BENCHMARK(BM_ReducePoints)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
