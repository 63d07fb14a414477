#include "m3vs/data/dataset.h"

#include <ATen/Functions.h>

#include <sstream>

#include "m3vs/io/image.h"
#include "m3vs/io/pfm.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"

namespace m3vs::data {
namespace fs = std::filesystem;

std::vector<std::string> ReadScanList(const fs::path& path) {
  std::istringstream in(ReadFileToString(path));
  std::vector<std::string> scans;
  std::string line;
  while (std::getline(in, line)) {
    const size_t b = line.find_first_not_of(" \t\r");
    if (b == std::string::npos || line[b] == '#') continue;
    const size_t e = line.find_last_not_of(" \t\r");
    scans.push_back(line.substr(b, e - b + 1));
  }
  if (scans.empty()) throw DataError(path.string() + ": the scan list is empty");
  return scans;
}

void ViewOptions::Check() const {
  geometry::ViewOptions::Check();
  resolution.Check();
}

std::string ViewOptions::ToString() const {
  std::ostringstream ss;
  ss << "ViewOptions{" << geometry::ViewOptions::ToString() << ", depth_sampling="
     << (depth_sampling == DepthSampling::kFileInterval ? "file_interval" : "fit_range")
     << ", load_depth_gt=" << load_depth_gt << ", " << resolution.ToString() << "}";
  return ss.str();
}

std::optional<std::vector<int>> SelectSources(const io::ViewPair& pair, int n) {
  if (n <= 0) return std::vector<int>{};
  if (pair.sources.empty()) return std::nullopt;
  std::vector<int> out;
  for (int k = 0; k < n; ++k) out.push_back(pair.sources[k % pair.sources.size()].first);
  return out;
}

at::Tensor DepthValuesFor(const io::MvsCamera& cam, const ViewOptions& options) {
  double interval = cam.depth_interval;
  if (options.depth_sampling == DepthSampling::kFitRange && cam.depth_max) {
    interval = (*cam.depth_max - cam.depth_min) / (options.num_depth - 1);
  }
  return MakeDepthValues(cam.depth_min, interval * options.interval_scale, options.num_depth);
}

LoadedView LoadView(const std::filesystem::path& image_path,
                    const Eigen::Matrix3d& K_image,
                    const ResolutionOptions& resolution) {
  const cv::Mat image = io::ReadImage(image_path, io::ImageColor::kRgb);
  LoadedView view;
  view.transform = PlanViewTransform(image.cols, image.rows, resolution);
  view.image = ImageToTensor(TransformImage(image, view.transform));
  view.K = TransformIntrinsics(K_image, view.transform);
  return view;
}

MvsSample AssembleSample(int ref,
                         const std::vector<int>& sources,
                         const std::function<StoredView(int)>& view,
                         const ViewOptions& options,
                         ViewTransform* ref_transform) {
  std::vector<int> views = {ref};
  views.insert(views.end(), sources.begin(), sources.end());
  std::vector<at::Tensor> images, intrinsics, extrinsics;
  fs::path ref_image;
  at::Tensor depth_values;
  io::MvsCamera ref_camera;
  for (size_t v = 0; v < views.size(); ++v) {
    const StoredView stored = view(views[v]);
    LoadedView loaded = LoadView(stored.image, stored.K_image, options.resolution);
    if (v == 0) {
      ref_image = stored.image;
      depth_values = DepthValuesFor(stored.cam, options);
      ref_camera = stored.cam;
      ref_camera.K = loaded.K;
      if (ref_transform) *ref_transform = loaded.transform;
    } else if (!loaded.image.sizes().equals(images.front().sizes())) {
      throw DataError(stored.image.string() + ": image gives " +
                      std::to_string(loaded.image.size(2)) + "x" +
                      std::to_string(loaded.image.size(1)) + " after resizing, the reference " +
                      ref_image.string() + " gives " + std::to_string(images[0].size(2)) + "x" +
                      std::to_string(images[0].size(1)));
    }
    images.push_back(loaded.image);
    intrinsics.push_back(MatrixToTensor(loaded.K));
    extrinsics.push_back(MatrixToTensor(stored.cam.cam_from_world));
  }
  MvsSample sample;
  sample.images = at::stack(images, 0);          // (V, 3, H, W)
  sample.intrinsics = at::stack(intrinsics, 0);  // (V, 3, 3)
  sample.extrinsics = at::stack(extrinsics, 0);  // (V, 4, 4)
  sample.depth_values = depth_values;            // (D)
  sample.ref_camera = ref_camera;
  sample.ref_view = ref;
  sample.src_views = sources;
  return sample;
}

cv::Mat ReadDepthPfm(const fs::path& path) {
  cv::Mat depth = io::ReadPfm(path);
  if (depth.channels() != 1) throw DataError(path.string() + ": expected a 1-channel PFM");
  return depth;
}

void AttachDepthGt(const cv::Mat& depth,
                   const ViewTransform& ref_transform,
                   MaskRule rule,
                   MvsSample* sample,
                   const cv::Mat& visual) {
  const cv::Mat d = TransformDepth(depth, ref_transform, 4);
  sample->depth_gt = DepthToTensor(d);  // (H/4, W/4)
  switch (rule) {
    case MaskRule::kPositive:
      sample->mask = (sample->depth_gt > 0).to(at::kFloat);
      break;
    case MaskRule::kDepthRange: {
      const at::Tensor& dv = sample->depth_values;
      CheckArg(dv.size(0) >= 3, "MaskRule::kDepthRange needs num_depths >= 3");
      const float lo = dv[1].item<float>(), hi = dv[dv.size(0) - 2].item<float>();
      sample->mask = ((sample->depth_gt > lo) & (sample->depth_gt < hi)).to(at::kFloat);
      break;
    }
    case MaskRule::kDepthVisual: {
      CheckArg(visual.type() == CV_32FC1, "MaskRule::kDepthVisual needs a CV_32FC1 mask image");
      sample->mask =
          (DepthToTensor(TransformDepth(visual, ref_transform, 4)) > 0.5f).to(at::kFloat);
      break;
    }
  }
}

}  // namespace m3vs::data
