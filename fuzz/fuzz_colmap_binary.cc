// libFuzzer harness: COLMAP binary models. The first byte picks the file (mod 3: cameras.bin,
// images.bin, points3D.bin), the rest is its content (file-based readers).
#include "m3vs/io/colmap_model.h"
#include "m3vs/util/errors.h"

#include "fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  const m3vs::fuzz::ScratchFile file("colmap", ".bin", data + 1, size - 1);
  const std::filesystem::path& path = file.path();
  try {
    switch (data[0] % 3) {
      case 0:
        (void)m3vs::io::ReadColmapCamerasBinary(path);
        break;
      case 1:
        (void)m3vs::io::ReadColmapImagesBinary(path);
        break;
      default:
        (void)m3vs::io::ReadColmapPoints3DBinary(path);
        break;
    }
  } catch (const m3vs::Error& e) {
    m3vs::fuzz::Report(e);
  }
  return 0;
}
