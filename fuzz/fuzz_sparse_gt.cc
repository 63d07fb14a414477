// libFuzzer harness: eval-sparse's sparse_gt.txt / sparse_gt_tracks.txt observations
// (eval::ReadSparseObservations; file-based).
#include "m3vs/eval/sparse_eval.h"
#include "m3vs/util/errors.h"

#include "fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const m3vs::fuzz::ScratchFile file("sparse", ".txt", data, size);
  const std::filesystem::path& path = file.path();
  try {
    (void)m3vs::eval::ReadSparseObservations(path);
  } catch (const m3vs::Error& e) {
    m3vs::fuzz::Report(e);
  }
  return 0;
}
