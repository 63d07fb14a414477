// The compute precision of the 3-D U-Net, and the automatic choice by the hardware.
#pragma once

#include <c10/core/DeviceType.h>
#include <c10/core/ScalarType.h>

#include <string>

namespace m3vs::model {

enum class Precision {
  kAuto,      // ResolvePrecision: bf16 where the hardware computes it natively (CUDA, or a CPU
              // with AVX512-BF16 or AMX), otherwise fp32. The default of infer, train and demo.
  kFloat32,   // everything in float32
  kBFloat16,  // the 3-D U-Net computes in bfloat16 (AVX-512-BF16/AMX through oneDNN) on a bf16
              // cost volume; the feature net, geometry, variance accumulation, softmax, depth and
              // normal-depth stay float32.
              // Parameters stay float32 (master weights): training casts them per call, so
              // gradients and Adam are float32.
  kFloat16,   // CUDA only: the 3-D U-Net in float16 on a float16 volume (built in float32);
              // otherwise as kBFloat16. Refused on the CPU.
};
std::string ToString(Precision precision);
Precision ParsePrecision(const std::string& name);  // "auto" / "fp32" / "bf16" / "fp16"
// The dtype the 3-D U-Net computes in: float32, bfloat16 or float16 (kAuto: float32; resolve
// it first).
at::ScalarType UNetDtype(Precision precision);

// The concrete precision for `device`: kAuto becomes bf16 on CUDA and on CPUs with native bf16
// (m3vs::HostHasNativeBf16(), overridable with M3VS_CPU_BF16=0/1), fp32 otherwise. Explicit
// choices are kept; an explicit bf16 on a CPU without native bf16 logs a warning (once per
// process) that it runs slower than fp32. Logs the automatic choice once per process.
Precision ResolvePrecision(Precision precision, c10::DeviceType device);

}  // namespace m3vs::model
