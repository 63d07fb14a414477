#include "m3vs/data/open_dataset.h"

#include <sstream>

#include "m3vs/data/blendedmvs_dataset.h"
#include "m3vs/data/dtu_dataset.h"
#include "m3vs/data/mixed_dataset.h"
#include "m3vs/data/scan_dataset.h"
#include "m3vs/io/layout.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/logging.h"

namespace m3vs::data {
namespace {

namespace fs = std::filesystem;

std::string Join(const std::vector<fs::path>& paths) {
  std::string out;
  for (const auto& p : paths) out += (out.empty() ? "" : ", ") + p.string();
  return out;
}

std::string NotFound(const std::string& list, const std::vector<fs::path>& tried) {
  return "scan list '" + list + "' not found (tried " + Join(tried) + ")";
}

// The format `root` is read with: kAuto resolved by the layout found there.
DatasetFormat Resolve(const fs::path& root, DatasetFormat format, io::LayoutKind kind) {
  if (format != DatasetFormat::kAuto) return format;
  if (kind == io::LayoutKind::kTraining) return DatasetFormat::kDtuTraining;
  if (kind == io::LayoutKind::kScan || kind == io::LayoutKind::kScanCollection) {
    return DatasetFormat::kScans;
  }
  throw DataError(root.string() +
                  ": not a DTU training layout nor a scan folder (m3vs inspect tells what is "
                  "wrong)");
}

// `root`'s samples; nullptr when !required and the list does not apply.
std::shared_ptr<MvsDataset> OpenRoot(const OpenDatasetOptions& o) {
  const fs::path& root = o.root;
  std::vector<fs::path> tried;
  const std::optional<fs::path> file =
      o.list.empty() ? std::nullopt : FindListFile(o.list, root, &tried);
  const io::LayoutKind kind = io::DetectLayout(root);
  switch (Resolve(root, o.format, kind)) {
    case DatasetFormat::kDtuTraining: {
      DtuTrainingOptions d;
      d.root = root;
      d.views = o.views;
      if (file) {
        d.list_file = *file;
      } else if (o.list == "all" && o.required) {
        d.split = "all";
      } else if (o.required) {
        throw DataError(NotFound(o.list, tried));
      } else {
        LogInfo("no validation: " + NotFound(o.list, tried));
        return nullptr;
      }
      return std::make_shared<DtuTrainingDataset>(d);
    }
    case DatasetFormat::kScans: {
      if (kind != io::LayoutKind::kScan && kind != io::LayoutKind::kScanCollection) {
        throw DataError(root.string() +
                        ": not a scan folder nor a collection of them (m3vs inspect tells what "
                        "is wrong)");
      }
      ScanDatasetOptions s;
      s.views = o.views;
      if (kind == io::LayoutKind::kScanCollection && file) {
        for (const std::string& name : ReadScanList(*file)) s.scans.push_back(root / name);
      } else if (o.required) {
        s.scans = {root};
      } else {
        LogInfo("no validation: " + (kind == io::LayoutKind::kScan
                                         ? root.string() + " is a single scan"
                                         : NotFound(o.list, tried)));
        return nullptr;
      }
      return std::make_shared<ScanDataset>(s);
    }
    case DatasetFormat::kBlendedMvs: {
      BlendedMvsOptions b;
      b.root = root;
      b.views = o.views;
      b.views.depth_sampling = DepthSampling::kFitRange;  // its cams carry depth_max
      if (file) {
        b.list_file = fs::absolute(*file).string();  // the dataset reads root / list_file
      } else if (o.required) {
        throw DataError(NotFound(o.list, tried));
      } else {
        LogInfo("no validation: " + NotFound(o.list, tried));
        return nullptr;
      }
      return std::make_shared<BlendedMvsDataset>(b);
    }
    case DatasetFormat::kAuto:
      break;
  }
  throw InvalidArgument("OpenDataset: unresolved dataset format");
}

}  // namespace

DatasetFormat ParseDatasetFormat(const std::string& name) {
  if (name == "auto") return DatasetFormat::kAuto;
  if (name == "dtu") return DatasetFormat::kDtuTraining;
  if (name == "scans") return DatasetFormat::kScans;
  if (name == "blendedmvs") return DatasetFormat::kBlendedMvs;
  throw InvalidArgument("unknown dataset format '" + name + "' (auto, dtu, scans or blendedmvs)");
}

const char* ToString(DatasetFormat format) {
  switch (format) {
    case DatasetFormat::kAuto:
      return "auto";
    case DatasetFormat::kDtuTraining:
      return "dtu";
    case DatasetFormat::kScans:
      return "scans";
    case DatasetFormat::kBlendedMvs:
      return "blendedmvs";
  }
  return "unknown";
}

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

void OpenDatasetOptions::Check() const {
  CheckArg(root.empty() || scans.empty() || (scans_weight > 0 && scans_weight < 1),
           "OpenDatasetOptions.scans_weight must lie in (0, 1)");
  CheckArg(crop_width >= 0 && crop_height >= 0 && crops_per_view >= 1,
           "OpenDatasetOptions: crop sizes must be >= 0 and crops_per_view >= 1");
  views.Check();
}

std::string OpenDatasetOptions::ToString() const {
  std::ostringstream os;
  os << "OpenDatasetOptions{root=" << root.string() << ", format=" << data::ToString(format)
     << ", list=" << list << ", required=" << required << ", scans=" << scans.size()
     << ", scans_weight=" << scans_weight << ", crop=" << crop_width << "x" << crop_height << "x"
     << crops_per_view << ", " << views.ToString() << "}";
  return os.str();
}

OpenedDataset OpenDataset(const OpenDatasetOptions& o) {
  o.Check();
  OpenedDataset out;
  std::shared_ptr<MvsDataset> root;
  if (!o.root.empty()) {
    root = OpenRoot(o);
    if (root)
      out.description = o.root.string() + ": " + std::to_string(root->size()) + " samples\n";
  }
  if (o.scans.empty()) {
    if (!root && o.required) throw DataError("no training data: set data.root and/or data.scans");
    out.dataset = root;
    return out;
  }
  ScanDatasetOptions s;
  s.scans = o.scans;
  s.views = o.views;
  s.views.load_depth_gt = false;  // unsupervised: the scans need no GT
  s.views.resolution.crop_width = o.crop_width;
  s.views.resolution.crop_height = o.crop_height;
  s.crops_per_view = o.crops_per_view;
  s.crop_seed = o.crop_seed;
  auto scans = std::make_shared<ScanDataset>(s);
  out.description += scans->DescribeData();
  if (!root) {
    out.dataset = scans;
    return out;
  }
  auto mixed = std::make_shared<MixedDataset>(
      std::vector<MixedDataset::Part>{{root, 1.0 - o.scans_weight}, {scans, o.scans_weight}});
  out.description += "mixed: " + std::to_string(mixed->CountOf(0)) + " + " +
                     std::to_string(mixed->CountOf(1)) + " samples per epoch\n";
  out.dataset = mixed;
  return out;
}

}  // namespace m3vs::data
