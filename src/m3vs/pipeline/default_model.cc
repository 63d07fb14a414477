#include "m3vs/pipeline/default_model.h"

#include <cstdlib>

namespace m3vs::pipeline {

namespace fs = std::filesystem;

fs::path SourceDir() { return M3VS_SOURCE_DIR; }

fs::path ShippedModel(const char* name) { return SourceDir() / "models" / name; }

fs::path DefaultModel() {
  if (const char* m = std::getenv("M3VS_MODEL"); m && *m) return m;
  const fs::path real = ShippedModel("m3vs-real.ckpt");
  if (fs::exists(real)) return real;
  return ShippedModel("m3vs-synthetic.ckpt");
}

fs::path DefaultSyntheticModel() {
  if (const char* m = std::getenv("M3VS_MODEL"); m && *m) return m;
  return ShippedModel("m3vs-synthetic.ckpt");
}

fs::path RealDemoScan() { return SourceDir() / "data" / "real" / "herz-jesus-p8"; }

}  // namespace m3vs::pipeline
