// libFuzzer harness: PFM depth/confidence maps (io::ReadPfmInfo and io::ReadPfm; file-based, so
// the bytes go to a scratch file of this process).
#include "m3vs/io/pfm.h"
#include "m3vs/util/errors.h"

#include "fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const m3vs::fuzz::ScratchFile file("pfm", ".pfm", data, size);
  const std::filesystem::path& path = file.path();
  try {
    (void)m3vs::io::ReadPfmInfo(path);
  } catch (const m3vs::Error& e) {
    m3vs::fuzz::Report(e);
  }
  try {
    const cv::Mat image = m3vs::io::ReadPfm(path);
    (void)image.total();
  } catch (const m3vs::Error& e) {
    m3vs::fuzz::Report(e);
  }
  return 0;
}
