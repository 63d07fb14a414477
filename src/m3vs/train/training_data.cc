#include "m3vs/train/training_data.h"

#include "m3vs/data/dtu_dataset.h"
#include "m3vs/data/mixed_dataset.h"
#include "m3vs/data/scan_dataset.h"
#include "m3vs/io/layout.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/logging.h"

namespace m3vs::train {
namespace {

namespace fs = std::filesystem;

data::ViewOptions ViewsOf(const TrainConfig& c, int views) {
  data::ViewOptions v;
  v.num_views = views;
  v.num_depths = static_cast<int>(c.data.num_depth);
  v.interval_scale = c.data.interval_scale;
  v.resolution.max_width = static_cast<int>(c.data.max_width);
  v.resolution.max_height = static_cast<int>(c.data.max_height);
  return v;
}

std::string Join(const std::vector<fs::path>& paths) {
  std::string out;
  for (const auto& p : paths) out += (out.empty() ? "" : ", ") + p.string();
  return out;
}

// data.root's samples for the list `list`; nullptr when `required` is false and the list does
// not apply (not found, or a single scan root).
std::shared_ptr<data::MvsDataset> OpenRoot(const TrainConfig& c,
                                           const data::ViewOptions& v,
                                           const std::string& list,
                                           bool required) {
  const fs::path root = c.data.root;
  std::vector<fs::path> tried;
  const std::optional<fs::path> file =
      list.empty() ? std::nullopt : FindListFile(list, root, &tried);
  const io::LayoutKind kind = io::DetectLayout(root);
  if (kind == io::LayoutKind::kTraining) {
    data::DtuTrainingOptions o;
    o.root = root;
    o.views = v;
    if (file) {
      o.list_file = *file;
    } else if (list == "all" && required) {
      o.split = "all";
    } else if (required) {
      throw DataError("scan list '" + list + "' not found (tried " + Join(tried) + ")");
    } else {
      LogInfo("no validation: scan list '" + list + "' not found (tried " + Join(tried) + ")");
      return nullptr;
    }
    return std::make_shared<data::DtuTrainingDataset>(o);
  }
  if (kind == io::LayoutKind::kScan || kind == io::LayoutKind::kScanCollection) {
    data::ScanDatasetOptions o;
    o.views = v;
    if (kind == io::LayoutKind::kScanCollection && file) {
      for (const std::string& name : data::ReadScanList(*file)) o.scans.push_back(root / name);
    } else if (required) {
      o.scans = {root};
    } else {
      LogInfo("no validation: " +
              (kind == io::LayoutKind::kScan
                   ? root.string() + " is a single scan"
                   : "scan list '" + list + "' not found (tried " + Join(tried) + ")"));
      return nullptr;
    }
    return std::make_shared<data::ScanDataset>(o);
  }
  throw DataError(root.string() +
                  ": not a DTU training layout nor a scan folder (m3vs inspect tells what is "
                  "wrong)");
}

}  // namespace

std::optional<fs::path> FindListFile(const std::string& list,
                                     const fs::path& root,
                                     std::vector<fs::path>* tried) {
  std::vector<fs::path> candidates = {fs::path(list)};
  if (!fs::path(list).is_absolute() && !root.empty()) candidates.push_back(root / list);
  if (tried) *tried = candidates;
  std::error_code ec;
  for (const fs::path& p : candidates) {
    if (fs::is_regular_file(p, ec)) return p;
  }
  return std::nullopt;
}

TrainingData MakeTrainingData(const TrainConfig& c) {
  const data::ViewOptions v = ViewsOf(c, static_cast<int>(c.data.views));
  TrainingData out;
  std::shared_ptr<data::MvsDataset> root;
  if (!c.data.root.empty()) {
    root = OpenRoot(c, v, c.data.train_list, /*required=*/true);
    out.description = c.data.root + ": " + std::to_string(root->size()) + " samples\n";
  }
  if (c.data.scans.empty()) {
    if (!root) throw DataError("no training data: set data.root and/or data.scans");
    out.dataset = root;
    return out;
  }
  data::ScanDatasetOptions o;
  for (const auto& s : c.data.scans) o.scans.push_back(s);
  o.views = v;
  o.views.load_depth_gt = false;  // unsupervised: the scans need no GT
  o.views.resolution.crop_width = static_cast<int>(c.data.crop_width);
  o.views.resolution.crop_height = static_cast<int>(c.data.crop_height);
  o.crops_per_view = static_cast<int>(c.data.crops_per_view);
  o.crop_seed = c.train.seed;
  auto scans = std::make_shared<data::ScanDataset>(o);
  out.description += scans->DescribeData();
  if (!root) {
    out.dataset = scans;
    return out;
  }
  auto mixed = std::make_shared<data::MixedDataset>(std::vector<data::MixedDataset::Part>{
      {root, 1.0 - c.data.scans_weight}, {scans, c.data.scans_weight}});
  out.description += "mixed: " + std::to_string(mixed->CountOf(0)) + " + " +
                     std::to_string(mixed->CountOf(1)) + " samples per epoch\n";
  out.dataset = mixed;
  return out;
}

std::optional<TrainingData> MakeValidationData(const TrainConfig& c) {
  if (c.data.root.empty() || c.data.val_list.empty()) return std::nullopt;
  const data::ViewOptions v = ViewsOf(c, static_cast<int>(c.data.val_views));
  auto root = OpenRoot(c, v, c.data.val_list, /*required=*/false);
  if (!root) return std::nullopt;
  TrainingData out;
  out.description = c.data.root + " (" + c.data.val_list + "): " + std::to_string(root->size()) +
                    " validation samples\n";
  out.dataset = root;
  return out;
}

}  // namespace m3vs::train
