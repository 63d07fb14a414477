// libFuzzer harness: MVSNet cam.txt (io::ParseMvsCamera, in memory).
#include "m3vs/io/mvsnet_cam.h"
#include "m3vs/util/errors.h"

#include "fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    const m3vs::io::MvsCamera cam =
        m3vs::io::ParseMvsCamera(m3vs::fuzz::AsString(data, size), "fuzz/cam.txt");
    (void)cam.Center();
  } catch (const m3vs::Error& e) {
    m3vs::fuzz::Report(e);
  }
  return 0;
}
