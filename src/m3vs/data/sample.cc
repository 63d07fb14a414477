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

geometry::ViewBatch AsBatch(const MvsSample& sample) {
  const auto one = [](const at::Tensor& t) { return t.defined() ? t.unsqueeze(0) : t; };
  return {one(sample.images),
          one(sample.intrinsics),
          one(sample.extrinsics),
          one(sample.depth_values),
          one(sample.depth_gt),
          one(sample.mask)};
}

void CheckSample(const MvsSample& sample) {
  const geometry::ViewBatch views = AsBatch(sample);
  views.Check();
  CheckArg(static_cast<int64_t>(sample.src_views.size()) == views.num_views() - 1,
           "src_views must list V - 1 views");
}

MvsBatch Collate(const std::vector<MvsSample>& samples) {
  CheckArg(!samples.empty(), "Collate: no samples");
  const bool gt = samples.front().has_depth_gt();
  for (const MvsSample& s : samples) {
    CheckArg(s.has_depth_gt() == gt,
             "Collate: some samples have depth_gt and others do not (" + s.scan + ")");
  }
  MvsBatch batch;
  geometry::ViewBatch& v = batch.views;
  v.images = StackField(samples, &MvsSample::images, "images");
  v.intrinsics = StackField(samples, &MvsSample::intrinsics, "intrinsics");
  v.extrinsics = StackField(samples, &MvsSample::extrinsics, "extrinsics");
  v.depth_values = StackField(samples, &MvsSample::depth_values, "depth_values");
  if (gt) {
    v.depth_gt = StackField(samples, &MvsSample::depth_gt, "depth_gt");
    v.mask = StackField(samples, &MvsSample::mask, "mask");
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
