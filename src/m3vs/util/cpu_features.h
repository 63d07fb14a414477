// What the host CPU computes natively, read from /proc/cpuinfo (Linux). The precision choice
// (model/precision.h) and `m3vs bench` (which names the CPU beside every figure) use it.
#pragma once

#include <string>

namespace m3vs {

struct CpuFeatures {
  std::string model_name;  // /proc/cpuinfo "model name", e.g. "AMD EPYC"; "" when unknown
  bool avx2 = false;
  bool avx512f = false;
  bool avx512_bf16 = false;  // AVX512-BF16: bf16 dot products (Cooper Lake, Zen 4 and later)
  bool amx_bf16 = false;     // AMX tiles with bf16 (Sapphire Rapids and later)
  // "AMD EPYC (avx2 avx512f avx512_bf16, no amx_bf16)"
  std::string ToString() const;
};

// Parses the text of /proc/cpuinfo (the first processor's "model name" and "flags" lines).
CpuFeatures ParseCpuInfo(const std::string& cpuinfo);
// The host's features, read once. Unreadable /proc/cpuinfo gives all false.
const CpuFeatures& HostCpu();

// Whether bf16 arithmetic runs natively here (AVX512-BF16 or AMX-BF16), so that the bf16 3-D
// U-Net is faster than fp32 (without them oneDNN emulates bf16 and runs 1.6-2.1x slower).
// The environment variable M3VS_CPU_BF16=0 or =1 overrides the detection (read on every call),
// so tests and users can force either answer.
bool HostHasNativeBf16();

}  // namespace m3vs
