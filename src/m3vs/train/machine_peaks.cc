#include "m3vs/train/machine_peaks.h"

#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <c10/core/Device.h>

#include <algorithm>
#include <functional>
#include <limits>
#include <sstream>

#include "m3vs/train/json_text.h"
#include "m3vs/util/cpu_features.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/system.h"

namespace m3vs::train {
namespace {

// Best wall time of `repeats` calls of `body` after one untimed call (primitive caches, pages).
double BestSeconds(int64_t repeats, const c10::Device& device, const std::function<void()>& body) {
  auto sync = [&] {
    if (device.is_cuda()) at::empty({1}, at::TensorOptions().device(device)).cpu();
  };
  body();
  sync();
  double best = std::numeric_limits<double>::infinity();
  for (int64_t i = 0; i < repeats; ++i) {
    Timer t;
    body();
    sync();
    best = std::min(best, t.Seconds());
  }
  return best;
}

}  // namespace

void PeakOptions::Check() const {
  CheckArg(matmul_size >= 16, "PeakOptions.matmul_size must be >= 16");
  CheckArg(stream_mib >= 1, "PeakOptions.stream_mib must be >= 1");
  CheckArg(repeats >= 1, "PeakOptions.repeats must be >= 1");
}

std::string PeakOptions::ToString() const {
  std::ostringstream os;
  os << "matmul_size=" << matmul_size << " stream_mib=" << stream_mib << " repeats=" << repeats
     << " device=" << device;
  return os.str();
}

std::string MachinePeaks::ToString() const {
  std::ostringstream os;
  os.setf(std::ios::fixed);
  os.precision(1);
  os << "machine: " << cpu << ", " << threads << " threads\n"
     << "  sgemm fp32        " << sgemm_gflops << " GFLOP/s\n"
     << "  matmul bf16       " << bf16_matmul_gflops << " GFLOP/s\n"
     << "  conv2d 3x3 256ch  " << conv2d_gflops << " GFLOP/s\n"
     << "  conv3d 3x3x3 32ch " << conv3d_gflops << " GFLOP/s\n"
     << "  copy (STREAM)     " << copy_gbytes_per_s << " GB/s\n"
     << "  fp32 peak         " << Fp32PeakGflops()
     << " GFLOP/s (the fastest fp32 rate above: the % column)";
  return os.str();
}

double MachinePeaks::Fp32PeakGflops() const {
  return std::max({sgemm_gflops, conv2d_gflops, conv3d_gflops});
}

std::string MachinePeaks::ToJson() const {
  return "{\"cpu\":" + JsonString(cpu) + ",\"threads\":" + std::to_string(threads) +
         ",\"sgemm_gflops\":" + JsonNumber(sgemm_gflops) +
         ",\"bf16_matmul_gflops\":" + JsonNumber(bf16_matmul_gflops) +
         ",\"conv2d_gflops\":" + JsonNumber(conv2d_gflops) +
         ",\"conv3d_gflops\":" + JsonNumber(conv3d_gflops) +
         ",\"copy_gbytes_per_s\":" + JsonNumber(copy_gbytes_per_s) +
         ",\"fp32_peak_gflops\":" + JsonNumber(Fp32PeakGflops()) + "}";
}

MachinePeaks MeasureMachinePeaks(const PeakOptions& o) {
  o.Check();
  const c10::Device device(o.device);
  const auto f32 = at::TensorOptions().device(device).dtype(at::kFloat);
  at::NoGradGuard no_grad;
  at::manual_seed(1);
  MachinePeaks p;
  p.cpu = device.is_cuda() ? "CUDA device" : HostCpu().ToString();
  p.threads = at::get_num_threads();

  const int64_t n = o.matmul_size;
  const double mm_flop = 2.0 * n * n * n;
  {
    auto a = at::randn({n, n}, f32), b = at::randn({n, n}, f32), c = at::empty({n, n}, f32);
    p.sgemm_gflops = mm_flop / BestSeconds(o.repeats, device, [&] { at::mm_out(c, a, b); }) / 1e9;
    auto a16 = a.to(at::kBFloat16), b16 = b.to(at::kBFloat16);
    auto c16 = at::empty({n, n}, a16.options());
    p.bf16_matmul_gflops =
        mm_flop / BestSeconds(o.repeats, device, [&] { at::mm_out(c16, a16, b16); }) / 1e9;
  }
  {
    auto x = at::randn({1, 256, 64, 80}, f32), w = at::randn({256, 256, 3, 3}, f32);
    const double flop = 2.0 * 256 * 256 * 9 * 64 * 80;
    p.conv2d_gflops =
        flop / BestSeconds(o.repeats, device, [&] { at::conv2d(x, w, {}, 1, 1); }) / 1e9;
  }
  {
    auto x = at::randn({1, 32, 48, 32, 40}, f32), w = at::randn({32, 32, 3, 3, 3}, f32);
    const double flop = 2.0 * 32 * 32 * 27 * 48 * 32 * 40;
    p.conv3d_gflops =
        flop / BestSeconds(o.repeats, device, [&] { at::conv3d(x, w, {}, 1, 1); }) / 1e9;
  }
  {
    const int64_t elements = o.stream_mib * (1 << 20) / 4;
    auto src = at::rand({elements}, f32), dst = at::empty({elements}, f32);
    const double bytes = 2.0 * 4 * elements;  // read src, write dst
    p.copy_gbytes_per_s = bytes / BestSeconds(o.repeats, device, [&] { dst.copy_(src); }) / 1e9;
  }
  return p;
}

}  // namespace m3vs::train
