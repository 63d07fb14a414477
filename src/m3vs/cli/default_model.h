// The shipped models (models/ of the source tree) that commands use when --checkpoint is not
// given: $M3VS_MODEL, else models/m3vs-real.ckpt (trained without labels on real photographs),
// else models/m3vs-synthetic.ckpt.
#pragma once

#include <cstdlib>
#include <filesystem>

namespace m3vs::cli {

inline std::filesystem::path ShippedModel(const char* name) {
  return std::filesystem::path(M3VS_SOURCE_DIR) / "models" / name;
}

inline std::filesystem::path DefaultModel() {
  if (const char* m = std::getenv("M3VS_MODEL"); m && *m) return m;
  const auto real = ShippedModel("m3vs-real.ckpt");
  if (std::filesystem::exists(real)) return real;
  return ShippedModel("m3vs-synthetic.ckpt");
}

}  // namespace m3vs::cli
