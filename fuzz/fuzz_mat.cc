// libFuzzer harness: MATLAB .mat files, the DTU ObsMask and Plane (io::ReadObsMask and
// io::ReadPlane through matio; file-based).
#include "m3vs/io/mat_file.h"
#include "m3vs/util/errors.h"

#include "fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const m3vs::fuzz::ScratchFile file("mat", ".mat", data, size);
  const std::filesystem::path& path = file.path();
  try {
    const m3vs::io::ObsMask mask = m3vs::io::ReadObsMask(path);
    (void)mask.mask.size();
  } catch (const m3vs::Error& e) {
    m3vs::fuzz::Report(e);
  }
  try {
    (void)m3vs::io::ReadPlane(path);
  } catch (const m3vs::Error& e) {
    m3vs::fuzz::Report(e);
  }
  return 0;
}
