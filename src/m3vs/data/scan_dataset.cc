#include "m3vs/data/scan_dataset.h"

#include <random>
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
  CheckArg(crops_per_view >= 1, "ScanDatasetOptions: crops_per_view must be >= 1");
  views.Check();
}

std::string ScanDatasetOptions::ToString() const {
  std::ostringstream ss;
  ss << "ScanDatasetOptions{scans=" << scans.size()
     << ", mask_rule=" << (mask_rule == MaskRule::kPositive ? "positive" : "depth_range")
     << ", crops_per_view=" << crops_per_view << ", crop_seed=" << crop_seed << ", "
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
  const bool crops =
      options_.views.resolution.crop_width > 0 || options_.views.resolution.crop_height > 0;
  const int copies = crops ? options_.crops_per_view : 1;
  for (int s = 0; s < static_cast<int>(scan_dirs_.size()); ++s) {
    const io::ScanLayout layout{scan_dirs_[s]};
    const std::string name = scan_dirs_[s].filename().string();
    const io::PairFile pairs = io::ReadPairFile(layout.PairPath());
    std::set<int> needed;
    const size_t first_item = items_.size();
    for (const io::ViewPair& view : pairs.views) {
      const auto sources = SelectSources(view, options_.views.num_views - 1);
      if (!sources) continue;
      for (int k = 0; k < copies; ++k) {
        Item item{s, view.ref_id, *sources};
        if (crops) {
          std::mt19937_64 rng(options_.crop_seed * 0x9E3779B97F4A7C15ULL +
                              (static_cast<uint64_t>(s) << 40) +
                              (static_cast<uint64_t>(view.ref_id) << 16) + k);
          std::uniform_real_distribution<double> uniform(0.0, 1.0);
          item.crop_u = uniform(rng);
          item.crop_v = uniform(rng);
        }
        items_.push_back(item);
      }
      needed.insert(view.ref_id);
      needed.insert(sources->begin(), sources->end());
    }
    if (items_.size() == first_item) {
      throw DataError(scan_dirs_[s].string() + ": scan " + name +
                      " has no reference view with a source view in " + layout.PairPath().string());
    }
    std::map<int, io::MvsCamera> cams;
    for (int v : needed) {
      const io::MvsCamera cam = io::ReadMvsCamera(layout.CameraPath(v));
      const bool empty_range =
          !(cam.depth_interval > 0) || (cam.depth_max && !(*cam.depth_max > cam.depth_min));
      if (empty_range) {
        throw DataError(
            layout.CameraPath(v).string() + ": scan " + name + " view " + std::to_string(v) +
            " has an empty depth range (DEPTH_MIN " + std::to_string(cam.depth_min) +
            ", DEPTH_INTERVAL " + std::to_string(cam.depth_interval) +
            (cam.depth_max ? ", DEPTH_MAX " + std::to_string(*cam.depth_max) : "") + ")");
      }
      cams[v] = cam;
    }
    cams_.push_back(std::move(cams));
  }
  if (items_.empty()) throw DataError("ScanDataset: no reference view with sources in any scan");
}

std::string ScanDataset::DescribeData() const {
  std::ostringstream ss;
  std::vector<int64_t> counts(scan_dirs_.size(), 0);
  for (const Item& item : items_) ++counts[item.scan];
  for (size_t s = 0; s < scan_dirs_.size(); ++s) {
    ss << scan_dirs_[s].filename().string() << ": " << counts[s] << " samples ("
       << scan_dirs_[s].string() << ")\n";
  }
  return ss.str();
}

std::string ScanDataset::Describe(int64_t index) const {
  const Item& item = items_.at(index);
  return scan_dirs_[item.scan].filename().string() + " ref " + std::to_string(item.ref);
}

MvsSample ScanDataset::Get(int64_t index) const {
  CheckArg(index >= 0 && index < size(), "ScanDataset: index out of range");
  const Item& item = items_[index];
  const io::ScanLayout layout{scan_dirs_[item.scan]};
  ViewOptions views = options_.views;
  views.resolution.crop_u = item.crop_u;
  views.resolution.crop_v = item.crop_v;
  ViewTransform ref_transform;
  MvsSample sample = AssembleSample(
      item.ref,
      item.sources,
      [&](int v) {
        const io::MvsCamera& cam = cams_[item.scan].at(v);
        return StoredView{layout.ImagePath(v), cam, cam.K};
      },
      views,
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
