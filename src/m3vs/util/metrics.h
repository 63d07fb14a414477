// The "within t" convention shared by training's validation metrics (train/trainer.cc) and
// eval-depth (eval/depth_metrics.cc), so that the two report the same numbers on the same errors.
// Header-only and LibTorch-free: util is below both.
#pragma once

#include <cstdint>

namespace m3vs {

// |err| <= t. MVSNet TF's "< 1" / "< 3" interval metrics are <=, and MVSNet_pytorch's
// thres<t>mm_error counts |err| > t, so "% within t" = 1 - it is <= too
// (docs/fusion-and-evaluation.md, depth metrics). A NaN error is never within.
inline bool WithinThreshold(double abs_error, double t) { return abs_error <= t; }

// How many of the n absolute errors are within t.
inline int64_t CountWithin(const float* abs_errors, int64_t n, double t) {
  int64_t count = 0;
  for (int64_t i = 0; i < n; ++i) count += WithinThreshold(abs_errors[i], t);
  return count;
}

}  // namespace m3vs
