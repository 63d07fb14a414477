// Fuzzes the checkpoint readers: model::DetectModelFileFormat and model::LoadAnyModel (native model
// file, training checkpoint, the release's state dict; model/model_file.h) and
// train::ReadTrainState (train/checkpoint.h), on the same scratch file. The input is the whole
// file (a zip container: LibTorch's reader and unpickler run behind m3vs's pre-check).
#include <cstddef>
#include <cstdint>

#include "m3vs/model/model_file.h"
#include "m3vs/train/checkpoint.h"

#include "fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  m3vs::fuzz::ScratchFile file("checkpoint", ".ckpt", data, size);
  bool detected = false;
  try {
    (void)m3vs::model::DetectModelFileFormat(file.path());
    detected = true;
  } catch (const m3vs::Error& e) {
    m3vs::fuzz::Report(e);
  }
  if (detected) {  // a refused file is refused again by LoadAnyModel: skip the repeat
    try {
      (void)m3vs::model::LoadAnyModel(file.path());
    } catch (const m3vs::Error& e) {
      m3vs::fuzz::Report(e);
    }
  }
  try {
    (void)m3vs::train::ReadTrainState(file.path());
  } catch (const m3vs::Error& e) {
    m3vs::fuzz::Report(e);
  }
  return 0;
}
