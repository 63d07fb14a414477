// Minimal JSON text for the train module's reports (profile.h ToJson, machine_peaks.h ToJson),
// which must build with LibTorch alone (no JSON library in the M3VS_TORCH_ONLY build).
#pragma once

#include <string>

namespace m3vs::train {

// "%.6g", or null for NaN/Inf (JSON has no non-finite numbers).
std::string JsonNumber(double v);
// A quoted string with '"', '\' and control characters escaped.
std::string JsonString(const std::string& s);

}  // namespace m3vs::train
