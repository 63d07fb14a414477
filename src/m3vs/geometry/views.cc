#include "m3vs/geometry/views.h"

#include <ATen/ATen.h>

#include <sstream>
#include <utility>

#include "m3vs/util/errors.h"
#include "m3vs/util/tensor_checks.h"

namespace m3vs::geometry {
namespace {

void CheckFloat32(const at::Tensor& t, const std::string& name) {
  CheckDefined(t, name);
  if (t.scalar_type() != at::kFloat) {
    throw InvalidArgument(name + ": expected float32, got " +
                          std::string(c10::toString(t.scalar_type())));
  }
}

}  // namespace

void ViewOptions::Check() const {
  CheckArg(num_views >= 1, "ViewOptions: num_views must be >= 1");
  CheckArg(num_depth >= 2, "ViewOptions: num_depth must be >= 2");
  CheckArg(interval_scale > 0.0, "ViewOptions: interval_scale must be > 0");
}

std::string ViewOptions::ToString() const {
  std::ostringstream ss;
  ss << "num_views=" << num_views << ", num_depth=" << num_depth
     << ", interval_scale=" << interval_scale;
  return ss.str();
}

void ViewBatch::Check() const {
  CheckShape(images, {kAnyDim, kAnyDim, 3, kAnyDim, kAnyDim}, "ViewBatch.images");
  CheckFloat32(images, "ViewBatch.images");
  const int64_t b = images.size(0), v = images.size(1);
  CheckShape(intrinsics, {b, v, 3, 3}, "ViewBatch.intrinsics");
  CheckFloat32(intrinsics, "ViewBatch.intrinsics");
  CheckShape(extrinsics, {b, v, 4, 4}, "ViewBatch.extrinsics");
  CheckFloat32(extrinsics, "ViewBatch.extrinsics");
  CheckShape(depth_values, {b, kAnyDim}, "ViewBatch.depth_values");
  CheckFloat32(depth_values, "ViewBatch.depth_values");
  CheckSameDevice(images, intrinsics, "ViewBatch.intrinsics");
  CheckSameDevice(images, extrinsics, "ViewBatch.extrinsics");
  CheckSameDevice(images, depth_values, "ViewBatch.depth_values");
  CheckArg(depth_gt.defined() == mask.defined(),
           "ViewBatch: depth_gt and mask must both be defined or both undefined");
  if (!depth_gt.defined()) return;
  const int64_t h4 = height() / 4, w4 = width() / 4;
  for (const auto& [t, name] :
       {std::pair{&depth_gt, "ViewBatch.depth_gt"}, std::pair{&mask, "ViewBatch.mask"}}) {
    CheckShape(*t, {b, h4, w4}, name);
    CheckFloat32(*t, name);
    CheckSameDevice(images, *t, name);
  }
}

std::string ViewBatch::ToString() const {
  if (!images.defined()) return "B=0";
  std::ostringstream os;
  os << "B=" << size();
  if (images.dim() == 5) {
    os << " V=" << num_views() << " H=" << height() << " W=" << width();
  }
  if (depth_values.defined() && depth_values.dim() == 2) os << " D=" << num_depth();
  os << " depth_gt=" << has_depth_gt() << " device=" << images.device().str();
  return os.str();
}

ViewBatch ViewBatch::To(const c10::Device& device, bool non_blocking) const {
  ViewBatch out = *this;
  for (at::Tensor* t : {&out.images,
                        &out.intrinsics,
                        &out.extrinsics,
                        &out.depth_values,
                        &out.depth_gt,
                        &out.mask}) {
    if (t->defined()) *t = t->to(device, /*non_blocking=*/non_blocking && t->is_pinned());
  }
  return out;
}

}  // namespace m3vs::geometry
