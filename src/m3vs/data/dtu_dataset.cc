#include "m3vs/data/dtu_dataset.h"

#include <set>
#include <sstream>

#include "m3vs/io/image.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"

namespace m3vs::data {
namespace fs = std::filesystem;

void DtuTrainingOptions::Check() const {
  CheckArg(!root.empty(), "DtuTrainingOptions: root is empty");
  CheckArg(!scans.empty() || !list_file.empty() || split == "train" || split == "val" ||
               split == "test" || split == "all",
           "DtuTrainingOptions: split must be train, val, test or all");
  CheckArg(!lights.empty(), "DtuTrainingOptions: no lights");
  for (int l : lights) CheckArg(l >= 0 && l <= 6, "DtuTrainingOptions: lights are 0..6");
  views.Check();
}

std::string DtuTrainingOptions::ToString() const {
  std::ostringstream ss;
  ss << "DtuTrainingOptions{root=" << root.string() << ", split=" << split;
  if (!list_file.empty()) ss << ", list=" << list_file.string();
  ss << ", scans=" << scans.size() << ", lights=" << lights.size() << ", mask_rule="
     << (mask_rule == MaskRule::kPositive     ? "positive"
         : mask_rule == MaskRule::kDepthRange ? "depth_range"
                                              : "depth_visual")
     << ", " << views.ToString() << "}";
  return ss.str();
}

DtuTrainingDataset::DtuTrainingDataset(DtuTrainingOptions options)
    : options_(std::move(options)), layout_{options_.root} {
  options_.Check();
  RequireDirectory(options_.root);
  if (!options_.scans.empty()) {
    scans_ = options_.scans;
  } else if (!options_.list_file.empty()) {
    scans_ = ReadScanList(options_.list_file);
  } else if (options_.split == "all") {
    scans_ = io::ListTrainingScans(layout_);
  } else {
    scans_ = ReadScanList(layout_.ListPath(options_.split));
  }
  const io::PairFile pairs = io::ReadPairFile(layout_.PairPath());
  std::set<int> needed;
  std::vector<std::pair<int, std::vector<int>>> refs;
  for (const io::ViewPair& view : pairs.views) {
    const auto sources = SelectSources(view, options_.views.num_views - 1);
    if (!sources) continue;  // a reference without sources
    refs.emplace_back(view.ref_id, *sources);
    needed.insert(view.ref_id);
    needed.insert(sources->begin(), sources->end());
  }
  for (int view : needed) cams_[view] = io::ReadMvsCamera(layout_.CameraPath(view));
  for (int s = 0; s < static_cast<int>(scans_.size()); ++s) {
    RequireDirectory(layout_.ImagePath(scans_[s], 0, 0).parent_path());
    for (const auto& [ref, sources] : refs) {
      for (int light : options_.lights) items_.push_back({s, ref, light, sources});
    }
  }
  if (items_.empty()) throw DataError(options_.root.string() + ": no DTU training samples");
}

std::string DtuTrainingDataset::Describe(int64_t index) const {
  const Item& item = items_.at(index);
  return scans_[item.scan] + " ref " + std::to_string(item.ref) + " light " +
         std::to_string(item.light);
}

MvsSample DtuTrainingDataset::Get(int64_t index) const {
  CheckArg(index >= 0 && index < size(), "DtuTrainingDataset: index out of range");
  const Item& item = items_[index];
  const std::string& scan = scans_[item.scan];
  ViewTransform ref_transform;
  MvsSample sample = AssembleSample(
      item.ref,
      item.sources,
      [&](int v) {
        const io::MvsCamera& cam = cams_.at(v);
        Eigen::Matrix3d K = cam.K;  // for the 1/4 grid: x4 for the 640x512 images
        K.row(0) *= 4.0;
        K.row(1) *= 4.0;
        return StoredView{layout_.ImagePath(scan, v, item.light), cam, K};
      },
      options_.views,
      &ref_transform);
  sample.scan = scan;
  sample.light = item.light;
  if (options_.views.load_depth_gt) {
    const cv::Mat depth = ReadDepthPfm(layout_.DepthPath(scan, item.ref));
    cv::Mat visual;
    if (options_.mask_rule == MaskRule::kDepthVisual) {
      const cv::Mat png =
          io::ReadImage(layout_.DepthMaskPath(scan, item.ref), io::ImageColor::kGray);
      png.convertTo(visual, CV_32FC1, png.depth() == CV_16U ? 1.0 / 65535.0 : 1.0 / 255.0);
    }
    AttachDepthGt(depth, ref_transform, options_.mask_rule, &sample, visual);
  }
  return sample;
}

}  // namespace m3vs::data
