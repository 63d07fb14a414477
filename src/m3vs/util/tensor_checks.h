// Shape and dtype contracts for public tensor arguments (after Open3D's AssertTensorShape).
// CheckShape(K, {kAnyDim, 3, 3}, "K") throws InvalidArgument with the expected and actual shapes.
#pragma once

#include <ATen/core/Tensor.h>

#include <cstdint>
#include <initializer_list>
#include <string>

namespace m3vs {

constexpr int64_t kAnyDim = -1;

void CheckShape(const at::Tensor& t,
                std::initializer_list<int64_t> expected,
                const std::string& name);
void CheckDefined(const at::Tensor& t, const std::string& name);
void CheckFloating(const at::Tensor& t, const std::string& name);
// All tensors on the same device as `reference`.
void CheckSameDevice(const at::Tensor& reference, const at::Tensor& t, const std::string& name);

}  // namespace m3vs
