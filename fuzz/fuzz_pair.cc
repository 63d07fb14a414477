// libFuzzer harness: MVSNet pair.txt (io::ParsePairFile, in memory).
#include "m3vs/io/mvsnet_cam.h"
#include "m3vs/util/errors.h"

#include "fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    const m3vs::io::PairFile pairs =
        m3vs::io::ParsePairFile(m3vs::fuzz::AsString(data, size), "fuzz/pair.txt");
    (void)pairs.Find(0);
  } catch (const m3vs::Error& e) {
    m3vs::fuzz::Report(e);
  }
  return 0;
}
