// Precompiled header for every LibTorch translation unit. Sources still include the narrow headers
// they use; this only makes them cheap.
#pragma once

#include <torch/torch.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>
