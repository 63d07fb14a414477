#include "m3vs/data/blendedmvs_dataset.h"

#include <cstdio>
#include <set>
#include <sstream>

#include "m3vs/io/layout.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"

namespace m3vs::data {
namespace fs = std::filesystem;

namespace {

bool ValidRange(const io::MvsCamera& cam) {
  if (!(cam.depth_min > 0.0)) return false;
  if (cam.depth_max) return *cam.depth_max > cam.depth_min;
  return cam.depth_interval > 0.0;
}

}  // namespace

void BlendedMvsOptions::Check() const {
  CheckArg(!root.empty(), "BlendedMvsOptions: root is empty");
  CheckArg(!scenes.empty() || !list_file.empty(), "BlendedMvsOptions: no scenes and no list file");
  CheckArg(mask_rule != MaskRule::kDepthVisual,
           "BlendedMvsOptions: kDepthVisual exists only in the DTU training layout");
  views.Check();
}

std::string BlendedMvsOptions::ToString() const {
  std::ostringstream ss;
  ss << "BlendedMvsOptions{root=" << root.string() << ", list_file=" << list_file
     << ", scenes=" << scenes.size() << ", masked_images=" << masked_images << ", "
     << views.ToString() << "}";
  return ss.str();
}

fs::path BlendedMvsDataset::ImagePath(const std::string& scene, int view) const {
  return options_.root / scene / "blended_images" /
         (io::ViewFileStem(view) + (options_.masked_images ? "_masked.jpg" : ".jpg"));
}
fs::path BlendedMvsDataset::CameraPath(const std::string& scene, int view) const {
  return options_.root / scene / "cams" / (io::ViewFileStem(view) + "_cam.txt");
}
fs::path BlendedMvsDataset::DepthPath(const std::string& scene, int view) const {
  return options_.root / scene / "rendered_depth_maps" / (io::ViewFileStem(view) + ".pfm");
}

BlendedMvsDataset::BlendedMvsDataset(BlendedMvsOptions options) : options_(std::move(options)) {
  options_.Check();
  RequireDirectory(options_.root);
  scenes_ =
      options_.scenes.empty() ? ReadScanList(options_.root / options_.list_file) : options_.scenes;
  for (int s = 0; s < static_cast<int>(scenes_.size()); ++s) {
    const io::PairFile pairs = io::ReadPairFile(options_.root / scenes_[s] / "cams" / "pair.txt");
    std::map<int, io::MvsCamera> cams;
    const auto cam = [&](int v) -> const io::MvsCamera& {
      auto it = cams.find(v);
      if (it == cams.end())
        it = cams.emplace(v, io::ReadMvsCamera(CameraPath(scenes_[s], v))).first;
      return it->second;
    };
    for (const io::ViewPair& view : pairs.views) {
      const auto sources = SelectSources(view, options_.views.num_views - 1);
      if (!sources) continue;
      if (!ValidRange(cam(view.ref_id))) {
        ++num_skipped_;
        continue;
      }
      for (int src : *sources) cam(src);
      items_.push_back({s, view.ref_id, *sources});
    }
    cams_.push_back(std::move(cams));
  }
  if (items_.empty()) throw DataError(options_.root.string() + ": no BlendedMVS samples");
}

std::string BlendedMvsDataset::Describe(int64_t index) const {
  const Item& item = items_.at(index);
  return scenes_[item.scene] + " ref " + std::to_string(item.ref);
}

MvsSample BlendedMvsDataset::Get(int64_t index) const {
  CheckArg(index >= 0 && index < size(), "BlendedMvsDataset: index out of range");
  const Item& item = items_[index];
  const std::string& scene = scenes_[item.scene];
  ViewTransform ref_transform;
  MvsSample sample = AssembleSample(
      item.ref,
      item.sources,
      [&](int v) {
        const io::MvsCamera& cam = cams_[item.scene].at(v);
        return StoredView{ImagePath(scene, v), cam, cam.K};
      },
      options_.views,
      &ref_transform);
  sample.scan = scene;
  if (options_.views.load_depth_gt) {
    AttachDepthGt(
        ReadDepthPfm(DepthPath(scene, item.ref)), ref_transform, options_.mask_rule, &sample);
  }
  return sample;
}

}  // namespace m3vs::data
