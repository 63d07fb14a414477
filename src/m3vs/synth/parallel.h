// Load-balanced parallel loops for the renderer: item i goes to worker i % workers, so that cheap
// and expensive image rows (backdrop vs objects) are spread evenly. Results stay deterministic
// because every item is computed independently.
#pragma once

#include <algorithm>
#include <cstdint>
#include <functional>

#include "m3vs/util/system.h"

namespace m3vs::synth {

inline void ParallelInterleaved(int64_t n,
                                const std::function<void(int64_t)>& body,
                                int threads = 0) {
  const int64_t workers =
      std::max<int64_t>(1, std::min<int64_t>(n, threads > 0 ? threads : HardwareThreads()));
  ParallelFor(
      0,
      workers,
      [&](int64_t w) {
        for (int64_t i = w; i < n; i += workers) body(i);
      },
      static_cast<int>(workers));
}

}  // namespace m3vs::synth
