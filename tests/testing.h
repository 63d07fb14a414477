// Shared test helpers: the gtest main (seeds torch and std RNGs before every test), temporary
// directories, and tensor comparison that prints the largest difference.
#pragma once

#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <optional>
#include <string>

namespace m3vs::testing {

// A fresh, empty directory for the current test: $TMPDIR/m3vs_test/<suite>.<name>.
std::filesystem::path CreateTestDir();

// The repository root (for tests/data fixtures and tools/ scripts).
std::filesystem::path SourceDir();

// True when a CUDA device can be used; CUDA tests call GTEST_SKIP() otherwise.
bool CudaAvailable();

// gtest assertion: `actual` and `expected` have equal shapes and are close (torch.allclose
// semantics). On failure it prints the max absolute difference and where it occurs.
::testing::AssertionResult AllClose(const at::Tensor& actual,
                                    const at::Tensor& expected,
                                    double rtol = 1e-5,
                                    double atol = 1e-6);

// Sets (or, with nullptr, unsets) an environment variable for one scope and restores it after.
class ScopedEnv {
 public:
  ScopedEnv(const char* name, const char* value);
  ~ScopedEnv();
  ScopedEnv(const ScopedEnv&) = delete;
  ScopedEnv& operator=(const ScopedEnv&) = delete;

 private:
  std::string name_;
  std::optional<std::string> old_;
};

}  // namespace m3vs::testing

#define EXPECT_ALLCLOSE(a, b, rtol, atol) \
  EXPECT_TRUE(::m3vs::testing::AllClose((a), (b), (rtol), (atol)))
