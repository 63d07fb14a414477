#include "m3vs/data/sample.h"

#include <ATen/Functions.h>

#include "m3vs/util/errors.h"
#include "m3vs/util/tensor_checks.h"

namespace m3vs::data {

namespace {

std::string ShapeString(const at::Tensor& t) {
  std::string s = "(";
  for (int64_t i = 0; i < t.dim(); ++i) s += (i ? ", " : "") + std::to_string(t.size(i));
  return s + ")";
}

void CheckFloat32(const at::Tensor& t, const std::string& name) {
  CheckDefined(t, name);
  CheckArg(t.scalar_type() == at::kFloat, name + " must be float32");
}

at::Tensor StackField(const std::vector<MvsSample>& samples,
                      at::Tensor MvsSample::*field,
                      const char* name) {
  std::vector<at::Tensor> parts;
  parts.reserve(samples.size());
  for (const MvsSample& s : samples) {
    const at::Tensor& t = s.*field;
    if (!parts.empty() && !t.sizes().equals(parts.front().sizes())) {
      throw InvalidArgument(std::string("Collate: ") + name + " of sample " +
                            std::to_string(parts.size()) + " (" + s.scan + " ref " +
                            std::to_string(s.ref_view) + ") is " + ShapeString(t) +
                            ", sample 0 has " + ShapeString(parts.front()));
    }
    parts.push_back(t);
  }
  return at::stack(parts, 0);
}

}  // namespace

void CheckSample(const MvsSample& sample) {
  CheckFloat32(sample.images, "images");
  CheckShape(sample.images, {kAnyDim, 3, kAnyDim, kAnyDim}, "images");
  const int64_t v = sample.images.size(0);
  CheckFloat32(sample.intrinsics, "intrinsics");
  CheckShape(sample.intrinsics, {v, 3, 3}, "intrinsics");
  CheckFloat32(sample.extrinsics, "extrinsics");
  CheckShape(sample.extrinsics, {v, 4, 4}, "extrinsics");
  CheckFloat32(sample.depth_values, "depth_values");
  CheckShape(sample.depth_values, {kAnyDim}, "depth_values");
  CheckArg(static_cast<int64_t>(sample.src_views.size()) == v - 1,
           "src_views must list V - 1 views");
  CheckArg(sample.depth_gt.defined() == sample.mask.defined(),
           "depth_gt and mask must both be defined or both undefined");
  if (sample.depth_gt.defined()) {
    const int64_t h4 = sample.images.size(2) / 4, w4 = sample.images.size(3) / 4;
    CheckFloat32(sample.depth_gt, "depth_gt");
    CheckShape(sample.depth_gt, {h4, w4}, "depth_gt");
    CheckFloat32(sample.mask, "mask");
    CheckShape(sample.mask, {h4, w4}, "mask");
  }
}

MvsBatch MvsBatch::To(const c10::Device& device) const {
  MvsBatch out = *this;
  for (at::Tensor* t : {&out.images,
                        &out.intrinsics,
                        &out.extrinsics,
                        &out.depth_values,
                        &out.depth_gt,
                        &out.mask}) {
    if (t->defined()) *t = t->to(device, /*non_blocking=*/t->is_pinned());
  }
  return out;
}

MvsBatch Collate(const std::vector<MvsSample>& samples) {
  CheckArg(!samples.empty(), "Collate: no samples");
  const bool gt = samples.front().has_depth_gt();
  for (const MvsSample& s : samples) {
    CheckArg(s.has_depth_gt() == gt,
             "Collate: some samples have depth_gt and others do not (" + s.scan + ")");
  }
  MvsBatch batch;
  batch.images = StackField(samples, &MvsSample::images, "images");
  batch.intrinsics = StackField(samples, &MvsSample::intrinsics, "intrinsics");
  batch.extrinsics = StackField(samples, &MvsSample::extrinsics, "extrinsics");
  batch.depth_values = StackField(samples, &MvsSample::depth_values, "depth_values");
  if (gt) {
    batch.depth_gt = StackField(samples, &MvsSample::depth_gt, "depth_gt");
    batch.mask = StackField(samples, &MvsSample::mask, "mask");
  }
  for (const MvsSample& s : samples) {
    batch.scans.push_back(s.scan);
    batch.ref_views.push_back(s.ref_view);
    batch.src_views.push_back(s.src_views);
    batch.lights.push_back(s.light);
  }
  return batch;
}

at::Tensor MakeDepthValues(double depth_min, double interval, int num_depths) {
  CheckArg(num_depths >= 1, "MakeDepthValues: num_depths must be >= 1");
  at::Tensor values = at::empty({num_depths}, at::kFloat);
  float* p = values.data_ptr<float>();
  for (int k = 0; k < num_depths; ++k) p[k] = static_cast<float>(depth_min + k * interval);
  return values;
}

}  // namespace m3vs::data
