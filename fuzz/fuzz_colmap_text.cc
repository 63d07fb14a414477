// libFuzzer harness: COLMAP text models. The first byte picks the file (mod 3: cameras.txt,
// images.txt, points3D.txt), the rest is its content (file-based readers).
#include "m3vs/io/colmap_model.h"
#include "m3vs/util/errors.h"

#include "fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  const m3vs::fuzz::ScratchFile file("colmap", ".txt", data + 1, size - 1);
  const std::filesystem::path& path = file.path();
  try {
    switch (data[0] % 3) {
      case 0:
        (void)m3vs::io::ReadColmapCamerasText(path);
        break;
      case 1:
        (void)m3vs::io::ReadColmapImagesText(path);
        break;
      default:
        (void)m3vs::io::ReadColmapPoints3DText(path);
        break;
    }
  } catch (const m3vs::Error& e) {
    m3vs::fuzz::Report(e);
  }
  return 0;
}
