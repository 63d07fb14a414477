// io throughput on DTU-sized data: a 3 M point fused cloud (PLY, binary and ASCII), a
// 1600x1200 depth map (PFM), cam.txt / pair.txt parsing and image size probing. Files live in
// $TMPDIR/m3vs_io_bench. See BENCHMARKS.md "io".
#include <benchmark/benchmark.h>
#include <opencv2/core.hpp>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <random>

#include "m3vs/io/image.h"
#include "m3vs/io/mvsnet_cam.h"
#include "m3vs/io/pfm.h"
#include "m3vs/io/ply.h"

namespace {

namespace fs = std::filesystem;
using namespace m3vs::io;

fs::path BenchDir() {
  const char* tmp = std::getenv("TMPDIR");
  const fs::path dir = fs::path(tmp ? tmp : "/tmp") / "m3vs_io_bench";
  fs::create_directories(dir);
  return dir;
}

PointCloud Cloud(size_t n) {
  std::mt19937 rng(0);
  std::uniform_real_distribution<float> u(-300.f, 300.f);
  PointCloud cloud;
  cloud.points.resize(n);
  cloud.colors.resize(n);
  for (size_t i = 0; i < n; ++i) {
    cloud.points[i] = Eigen::Vector3f(u(rng), u(rng), u(rng) + 700.f);
    cloud.colors[i] = {uint8_t(i), uint8_t(i >> 8), uint8_t(i >> 16)};
  }
  return cloud;
}

void BM_WritePlyBinary(benchmark::State& state) {
  const PointCloud cloud = Cloud(state.range(0));
  const fs::path path = BenchDir() / "w.ply";
  for (auto _ : state) {
    state.PauseTiming();
    fs::remove(path);  // a fresh file each time, as fusion writes one
    state.ResumeTiming();
    WritePly(path, cloud);
  }
  state.SetItemsProcessed(state.iterations() * state.range(0));
  state.SetBytesProcessed(state.iterations() * state.range(0) * 15);
}
BENCHMARK(BM_WritePlyBinary)->Arg(3'000'000)->Unit(benchmark::kMillisecond);

void BM_ReadPlyBinary(benchmark::State& state) {
  const fs::path path = BenchDir() / "r.ply";
  WritePly(path, Cloud(state.range(0)));
  for (auto _ : state) benchmark::DoNotOptimize(ReadPly(path));
  state.SetItemsProcessed(state.iterations() * state.range(0));
  state.SetBytesProcessed(state.iterations() * state.range(0) * 15);
}
BENCHMARK(BM_ReadPlyBinary)->Arg(3'000'000)->Unit(benchmark::kMillisecond);

void BM_ReadPlyAscii(benchmark::State& state) {
  const fs::path path = BenchDir() / "r_ascii.ply";
  const PointCloud cloud = Cloud(state.range(0));
  {
    std::ofstream out(path);
    out << "ply\nformat ascii 1.0\nelement vertex " << cloud.size()
        << "\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\n"
           "property uchar green\nproperty uchar blue\nend_header\n";
    for (size_t i = 0; i < cloud.size(); ++i) {
      out << cloud.points[i].x() << " " << cloud.points[i].y() << " " << cloud.points[i].z() << " "
          << int(cloud.colors[i][0]) << " " << int(cloud.colors[i][1]) << " "
          << int(cloud.colors[i][2]) << "\n";
    }
  }
  for (auto _ : state) benchmark::DoNotOptimize(ReadPly(path));
  state.SetItemsProcessed(state.iterations() * state.range(0));
}
BENCHMARK(BM_ReadPlyAscii)->Arg(300'000)->Unit(benchmark::kMillisecond);

void BM_WritePfm(benchmark::State& state) {
  cv::Mat depth(1200, 1600, CV_32FC1);
  cv::randu(depth, 425.0, 935.0);
  const fs::path path = BenchDir() / "w.pfm";
  for (auto _ : state) {
    state.PauseTiming();
    fs::remove(path);
    state.ResumeTiming();
    WritePfm(path, depth);
  }
  state.SetBytesProcessed(state.iterations() * depth.total() * 4);
}
BENCHMARK(BM_WritePfm)->Unit(benchmark::kMillisecond);

void BM_ReadPfm(benchmark::State& state) {
  cv::Mat depth(1200, 1600, CV_32FC1);
  cv::randu(depth, 425.0, 935.0);
  const fs::path path = BenchDir() / "r.pfm";
  WritePfm(path, depth);
  for (auto _ : state) benchmark::DoNotOptimize(ReadPfm(path));
  state.SetBytesProcessed(state.iterations() * depth.total() * 4);
}
BENCHMARK(BM_ReadPfm)->Unit(benchmark::kMillisecond);

void BM_ReadMvsCamera(benchmark::State& state) {
  MvsCamera cam;
  cam.K << 2892.33, 0, 823.205, 0, 2883.18, 619.071, 0, 0, 1;
  cam.depth_min = 425;
  cam.depth_interval = 2.5;
  const fs::path path = BenchDir() / "00000000_cam.txt";
  WriteMvsCamera(path, cam);
  for (auto _ : state) benchmark::DoNotOptimize(ReadMvsCamera(path));
}
BENCHMARK(BM_ReadMvsCamera)->Unit(benchmark::kMicrosecond);

void BM_ImageSizeVsDecode(benchmark::State& state) {
  cv::Mat image(1200, 1600, CV_8UC3);
  cv::randu(image, 0, 255);
  const fs::path path = BenchDir() / "i.jpg";
  WriteImage(path, image);
  for (auto _ : state) {
    if (state.range(0) == 0) {
      benchmark::DoNotOptimize(ReadImageSize(path));
    } else {
      benchmark::DoNotOptimize(ReadImage(path));
    }
  }
  state.SetLabel(state.range(0) == 0 ? "ReadImageSize" : "ReadImage (decode)");
}
BENCHMARK(BM_ImageSizeVsDecode)->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond);

}  // namespace

BENCHMARK_MAIN();
