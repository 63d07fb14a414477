// libFuzzer harness: PLY clouds, ASCII and binary (io::ReadPly; file-based).
#include "m3vs/io/ply.h"
#include "m3vs/util/errors.h"

#include "fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const m3vs::fuzz::ScratchFile file("ply", ".ply", data, size);
  const std::filesystem::path& path = file.path();
  try {
    const m3vs::io::PointCloud cloud = m3vs::io::ReadPly(path);
    (void)cloud.size();
  } catch (const m3vs::Error& e) {
    m3vs::fuzz::Report(e);
  }
  return 0;
}
