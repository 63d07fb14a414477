#include "m3vs/model/precision.h"

#include <atomic>

#include "m3vs/util/cpu_features.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/logging.h"

namespace m3vs::model {

std::string ToString(Precision precision) {
  switch (precision) {
    case Precision::kAuto:
      return "auto";
    case Precision::kFloat32:
      return "fp32";
    case Precision::kBFloat16:
      return "bf16";
    case Precision::kFloat16:
      return "fp16";
  }
  return "fp32";
}

Precision ParsePrecision(const std::string& name) {
  if (name == "auto") return Precision::kAuto;
  if (name == "fp32") return Precision::kFloat32;
  if (name == "bf16") return Precision::kBFloat16;
  if (name == "fp16") return Precision::kFloat16;
  throw InvalidArgument("unknown precision '" + name + "' (expected auto, fp32, bf16 or fp16)");
}

at::ScalarType UNetDtype(Precision precision) {
  switch (precision) {
    case Precision::kBFloat16:
      return at::kBFloat16;
    case Precision::kFloat16:
      return at::kHalf;
    case Precision::kAuto:
    case Precision::kFloat32:
      break;
  }
  return at::kFloat;
}

Precision ResolvePrecision(Precision precision, c10::DeviceType device) {
  const bool cpu = device == c10::DeviceType::CPU;
  if (precision == Precision::kAuto) {
    const bool native = !cpu || HostHasNativeBf16();
    const Precision chosen = native ? Precision::kBFloat16 : Precision::kFloat32;
    static std::atomic<bool> logged{false};
    if (!logged.exchange(true)) {
      LogInfo("precision auto -> " + ToString(chosen) +
              (cpu ? " (" + HostCpu().ToString() + (native ? ": native bf16)" : ": no native bf16)")
                   : " (CUDA)"));
    }
    return chosen;
  }
  if (precision == Precision::kBFloat16 && cpu && !HostHasNativeBf16()) {
    static std::atomic<bool> warned{false};
    if (!warned.exchange(true)) {
      LogWarning("precision bf16 on a CPU without AVX512-BF16 or AMX (" + HostCpu().ToString() +
                 "): oneDNN emulates bf16 there, 1.6-2.1x slower than fp32 (BENCHMARKS.md); "
                 "--precision auto picks fp32 on this CPU");
    }
  }
  return precision;
}

}  // namespace m3vs::model
