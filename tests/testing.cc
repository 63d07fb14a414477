#include "tests/testing.h"

#include <ATen/Context.h>
#include <ATen/Functions.h>
#include <torch/cuda.h>

#include <cstdlib>
#include <random>
#include <sstream>

namespace m3vs::testing {
namespace {

// Re-seeds before every test so each test is deterministic on its own (COLMAP gtest_main).
class SeedListener : public ::testing::EmptyTestEventListener {
  void OnTestStart(const ::testing::TestInfo&) override {
    at::manual_seed(0);
    std::srand(0);
  }
};

}  // namespace

std::filesystem::path CreateTestDir() {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  std::string name = info ? std::string(info->test_suite_name()) + "." + info->name() : "global";
  for (char& c : name) {
    if (c == '/') c = '_';
  }
  const char* tmp = std::getenv("TMPDIR");
  auto dir = std::filesystem::path(tmp ? tmp : "/tmp") / "m3vs_test" / name;
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

std::filesystem::path SourceDir() {
  if (const char* s = std::getenv("M3VS_SOURCE_DIR")) return s;
  return std::filesystem::current_path();
}

bool CudaAvailable() { return torch::cuda::is_available(); }

::testing::AssertionResult AllClose(const at::Tensor& actual,
                                    const at::Tensor& expected,
                                    double rtol,
                                    double atol) {
  if (actual.sizes() != expected.sizes()) {
    std::ostringstream os;
    os << "shape mismatch: actual " << actual.sizes() << " vs expected " << expected.sizes();
    return ::testing::AssertionFailure() << os.str();
  }
  auto a = actual.detach().to(at::kCPU, at::kDouble);
  auto e = expected.detach().to(at::kCPU, at::kDouble);
  if (a.numel() == 0 || at::allclose(a, e, rtol, atol)) return ::testing::AssertionSuccess();
  auto diff = (a - e).abs();
  auto flat_idx = diff.reshape(-1).argmax().item<int64_t>();
  std::ostringstream os;
  os << "max |actual - expected| = " << diff.max().item<double>() << " at flat index " << flat_idx
     << " (actual " << a.reshape(-1)[flat_idx].item<double>() << ", expected "
     << e.reshape(-1)[flat_idx].item<double>() << "), rtol " << rtol << ", atol " << atol;
  return ::testing::AssertionFailure() << os.str();
}

ScopedEnv::ScopedEnv(const char* name, const char* value) : name_(name) {
  if (const char* old = std::getenv(name)) old_ = old;
  if (value != nullptr) {
    setenv(name, value, 1);
  } else {
    unsetenv(name);
  }
}

ScopedEnv::~ScopedEnv() {
  if (old_) {
    setenv(name_.c_str(), old_->c_str(), 1);
  } else {
    unsetenv(name_.c_str());
  }
}

}  // namespace m3vs::testing

int main(int argc, char** argv) {
  ::testing::InitGoogleTest(&argc, argv);
  ::testing::UnitTest::GetInstance()->listeners().Append(new m3vs::testing::SeedListener);
  return RUN_ALL_TESTS();
}
