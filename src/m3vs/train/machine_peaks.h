// This machine's own ceilings, measured in the same process as `m3vs bench` (issue 15): so that
// every stage can be shown as a share of what this CPU reaches, not of a figure from another one.
#pragma once

#include <cstdint>
#include <string>

namespace m3vs::train {

struct PeakOptions {
  int64_t matmul_size = 1024;  // n of the n x n x n matmuls
  int64_t stream_mib = 256;    // bytes per copy buffer (well past the last-level cache)
  int64_t repeats = 5;         // best of this many timed calls (after one untimed)
  std::string device = "cpu";

  void Check() const;
  std::string ToString() const;
};

struct MachinePeaks {
  std::string cpu;                // HostCpu().ToString(): model name and the relevant flags
  int threads = 0;                // at::get_num_threads()
  double sgemm_gflops = 0;        // fp32 n x n matmul (BLAS)
  double bf16_matmul_gflops = 0;  // bf16 n x n matmul (oneDNN/BLAS; emulated without native bf16)
  double conv2d_gflops = 0;       // fp32 3x3 conv2d, 256 -> 256 channels, 64 x 80 (oneDNN)
  double conv3d_gflops = 0;       // fp32 3x3x3 conv3d, 32 -> 32 channels, 48 x 32 x 40
  double copy_gbytes_per_s = 0;   // STREAM-style copy: bytes read + written per second

  // The fp32 peak of the % columns: the fastest of sgemm, conv2d and conv3d. OpenBLAS's sgemm
  // alone varied from 207 to 365 GFLOP/s within a day on one VM, where oneDNN's conv2d stayed at
  // 410-422.
  double Fp32PeakGflops() const;

  std::string ToString() const;  // one line per figure
  std::string ToJson() const;    // {"cpu": ..., "sgemm_gflops": ..., ...}
};

// Runs each kernel on random data (seeded) and keeps the best of `repeats` timings.
MachinePeaks MeasureMachinePeaks(const PeakOptions& options = {});

}  // namespace m3vs::train
