#include "m3vs/data/scan_dataset.h"

#include <set>
#include <sstream>

#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"

namespace m3vs::data {
namespace fs = std::filesystem;

void ScanDatasetOptions::Check() const {
  CheckArg(!scans.empty(), "ScanDatasetOptions: no scan folders");
  CheckArg(mask_rule != MaskRule::kDepthVisual,
           "ScanDatasetOptions: kDepthVisual exists only in the DTU training layout");
  views.Check();
}

std::string ScanDatasetOptions::ToString() const {
  std::ostringstream ss;
  ss << "ScanDatasetOptions{scans=" << scans.size()
     << ", mask_rule=" << (mask_rule == MaskRule::kPositive ? "positive" : "depth_range") << ", "
     << views.ToString() << "}";
  return ss.str();
}

ScanDataset::ScanDataset(ScanDatasetOptions options) : options_(std::move(options)) {
  options_.Check();
  for (const fs::path& p : options_.scans) {
    const io::LayoutKind kind = io::DetectLayout(p);
    if (kind == io::LayoutKind::kScan) {
      scan_dirs_.push_back(p);
    } else if (kind == io::LayoutKind::kScanCollection) {
      for (const fs::path& s : io::ListScanFolders(p)) scan_dirs_.push_back(s);
    } else {
      RequireDirectory(p);
      throw DataError(p.string() +
                      ": not a scan folder (expected cams/ and pair.txt) nor a folder "
                      "of scan folders");
    }
  }
  for (int s = 0; s < static_cast<int>(scan_dirs_.size()); ++s) {
    const io::ScanLayout layout{scan_dirs_[s]};
    const io::PairFile pairs = io::ReadPairFile(layout.PairPath());
    std::set<int> needed;
    for (const io::ViewPair& view : pairs.views) {
      const auto sources = SelectSources(view, options_.views.num_views - 1);
      if (!sources) continue;
      items_.push_back({s, view.ref_id, *sources});
      needed.insert(view.ref_id);
      needed.insert(sources->begin(), sources->end());
    }
    std::map<int, io::MvsCamera> cams;
    for (int v : needed) cams[v] = io::ReadMvsCamera(layout.CameraPath(v));
    cams_.push_back(std::move(cams));
  }
  if (items_.empty()) throw DataError("ScanDataset: no reference view with sources in any scan");
}

std::string ScanDataset::Describe(int64_t index) const {
  const Item& item = items_.at(index);
  return scan_dirs_[item.scan].filename().string() + " ref " + std::to_string(item.ref);
}

MvsSample ScanDataset::Get(int64_t index) const {
  CheckArg(index >= 0 && index < size(), "ScanDataset: index out of range");
  const Item& item = items_[index];
  const io::ScanLayout layout{scan_dirs_[item.scan]};
  ViewTransform ref_transform;
  MvsSample sample = AssembleSample(
      item.ref,
      item.sources,
      [&](int v) {
        const io::MvsCamera& cam = cams_[item.scan].at(v);
        return StoredView{layout.ImagePath(v), cam, cam.K};
      },
      options_.views,
      &ref_transform);
  sample.scan = scan_dirs_[item.scan].filename().string();
  const fs::path gt = layout.GtDepthPath(item.ref);
  std::error_code ec;
  if (options_.views.load_depth_gt && fs::is_regular_file(gt, ec)) {
    AttachDepthGt(ReadDepthPfm(gt), ref_transform, options_.mask_rule, &sample);
  }
  return sample;
}

}  // namespace m3vs::data
