#include "m3vs/util/tensor_checks.h"

#include <sstream>
#include <vector>

#include "m3vs/util/errors.h"

namespace m3vs {
namespace {

std::string ShapeString(const std::vector<int64_t>& s) {
  std::ostringstream os;
  os << "(";
  for (size_t i = 0; i < s.size(); ++i) {
    os << (i ? ", " : "") << (s[i] == kAnyDim ? std::string("*") : std::to_string(s[i]));
  }
  os << ")";
  return os.str();
}

}  // namespace

void CheckDefined(const at::Tensor& t, const std::string& name) {
  if (!t.defined()) throw InvalidArgument(name + ": tensor is undefined");
}

void CheckShape(const at::Tensor& t,
                std::initializer_list<int64_t> expected,
                const std::string& name) {
  CheckDefined(t, name);
  const std::vector<int64_t> want(expected);
  const std::vector<int64_t> got(t.sizes().begin(), t.sizes().end());
  bool ok = want.size() == got.size();
  for (size_t i = 0; ok && i < want.size(); ++i) ok = want[i] == kAnyDim || want[i] == got[i];
  if (!ok) {
    throw InvalidArgument(name + ": expected shape " + ShapeString(want) + ", got " +
                          ShapeString(got));
  }
}

void CheckFloating(const at::Tensor& t, const std::string& name) {
  CheckDefined(t, name);
  if (!t.is_floating_point()) {
    throw InvalidArgument(name + ": expected a floating-point tensor, got " +
                          std::string(c10::toString(t.scalar_type())));
  }
}

void CheckSameDevice(const at::Tensor& reference, const at::Tensor& t, const std::string& name) {
  if (reference.device() != t.device()) {
    throw InvalidArgument(name + ": on " + t.device().str() + ", expected " +
                          reference.device().str());
  }
}

}  // namespace m3vs
