#include "m3vs/fusion/fusion_io.h"

#include <opencv2/core.hpp>

#include <algorithm>
#include <atomic>
#include <cstdio>
#include <set>
#include <sstream>

#include "m3vs/io/image.h"
#include "m3vs/io/layout.h"
#include "m3vs/io/pfm.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"
#include "m3vs/util/logging.h"
#include "m3vs/util/parallel.h"
#include "m3vs/util/progress.h"
#include "m3vs/util/system.h"

namespace m3vs::fusion {
namespace fs = std::filesystem;
namespace {

bool IsDirectory(const fs::path& p) {
  std::error_code ec;
  return fs::is_directory(p, ec);
}

bool IsFile(const fs::path& p) {
  std::error_code ec;
  return fs::is_regular_file(p, ec);
}

}  // namespace

// Every value of every field is meaningful (threads <= 0 and num_sources <= 0 mean "all").
void FusionLoadOptions::Check() const {}

std::string FusionLoadOptions::ToString() const {
  std::ostringstream s;
  s << "FusionLoadOptions(load_images=" << load_images << ", load_normals=" << load_normals
    << ", num_sources=" << num_sources << ", threads=" << threads << ")";
  return s.str();
}

FusionInputs LoadFusionInputs(const fs::path& scan_dir,
                              const fs::path& depth_dir,
                              const FusionLoadOptions& options) {
  options.Check();
  RequireDirectory(scan_dir);
  RequireDirectory(depth_dir);
  const io::ScanLayout scan{scan_dir};
  const io::DepthsLayout depths{depth_dir};
  FusionInputs inputs;
  inputs.pairs = io::ReadPairFile(scan.PairPath());
  if (!IsDirectory(depths.DepthDir()))
    throw DataError("no depth_est/ folder in " + depth_dir.string());
  inputs.has_confidence = IsDirectory(depths.ConfidenceDir());
  if (!inputs.has_confidence)
    LogWarning("no confidence/ folder in " + depth_dir.string() +
               ": the photometric mask is disabled");
  inputs.has_normals = options.load_normals && IsDirectory(depths.NormalDir());
  // DEPTHS inside the scan folder itself: its cams/ are the scan's, not the depth maps'.
  std::error_code ec;
  const bool in_scan = fs::equivalent(scan_dir, depth_dir, ec);
  inputs.has_depth_cameras = IsDirectory(depths.CameraDir()) && !in_scan;
  if (!inputs.has_depth_cameras)
    LogWarning((in_scan ? depth_dir.string() + " is the scan folder, its cams/ are the scan's"
                        : "no cams/ folder in " + depth_dir.string()) +
               ": the depth maps' cameras are guessed from the image and depth-map sizes "
               "(fusion::ComputeDepthScale)");

  std::set<int> ids;
  for (const io::ViewPair& pair : inputs.pairs.views) {
    ids.insert(pair.ref_id);
    int n = static_cast<int>(pair.sources.size());
    if (options.num_sources > 0) n = std::min(n, options.num_sources);
    for (int k = 0; k < n; ++k) ids.insert(pair.sources[k].first);
  }
  inputs.views.resize(ids.size());
  const std::vector<int> id_list(ids.begin(), ids.end());
  for (const int id : id_list) {
    if (!IsFile(depths.DepthPath(id)))
      throw DataError("view " + std::to_string(id) + " is listed in " + scan.PairPath().string() +
                      " but has no depth map " + depths.DepthPath(id).string());
  }

  ProgressBar progress(
      "load views", static_cast<int64_t>(id_list.size()), "view", options.show_progress);
  ParallelForDynamic(static_cast<int64_t>(id_list.size()), options.threads, [&](int64_t i) {
    const int id = id_list[i];
    FusionView& view = inputs.views[i];
    view.id = id;
    view.camera = io::ReadMvsCamera(scan.CameraPath(id));
    view.depth = io::ReadPfm(depths.DepthPath(id));
    if (view.depth.type() != CV_32FC1)
      throw DataError(depths.DepthPath(id).string() + ": a depth map must be a 1-channel (Pf) PFM");
    if (inputs.has_depth_cameras) {
      const fs::path p = depths.CameraPath(id);
      if (!IsFile(p)) throw DataError("missing depth-map camera " + p.string());
      view.depth_camera = io::ReadMvsCamera(p);
      if (!view.depth_camera->SamePose(view.camera))
        throw DataError(p.string() + ": its extrinsic differs from " +
                        scan.CameraPath(id).string() + " (DEPTHS of another scan?)");
    }
    if (inputs.has_confidence) {
      const fs::path p = depths.ConfidencePath(id);
      if (!IsFile(p)) throw DataError("missing confidence map " + p.string());
      view.confidence = io::ReadPfm(p);
      if (view.confidence.type() != CV_32FC1 || view.confidence.size() != view.depth.size())
        throw DataError(p.string() + ": a confidence map must be a 1-channel PFM of the " +
                        "depth map's size");
    }
    if (inputs.has_normals) {
      const fs::path p = depths.NormalPath(id);
      if (!IsFile(p)) throw DataError("missing normal map " + p.string());
      view.normal = io::ReadPfm(p);
      if (view.normal.type() != CV_32FC3 || view.normal.size() != view.depth.size())
        throw DataError(p.string() + ": a normal map must be a 3-channel (PF) PFM of " +
                        "the depth map's size");
    }
    const fs::path image_path = scan.ImagePath(id);
    // The image is needed even without colours: its size is the resolution of K.
    if (!IsFile(image_path))
      throw DataError("view " + std::to_string(id) + " has no image " + image_path.string());
    if (options.load_images) {
      cv::Mat image = io::ReadImage(image_path, io::ImageColor::kRgb);
      if (image.depth() == CV_16U) image.convertTo(image, CV_8U, 1.0 / 257.0);
      view.image = image;
      view.image_size = image.size();
    } else {
      view.image_size = io::ReadImageSize(image_path);
    }
    progress.Tick();
  });
  progress.Finish();
  return inputs;
}

void WriteFusionMasks(const fs::path& dir, const std::vector<ViewMasks>& masks) {
  for (const ViewMasks& m : masks) {
    const std::string name = io::ViewFileStem(m.id);
    io::WriteImage(dir / (name + "_photo.png"), m.photo);
    io::WriteImage(dir / (name + "_geo.png"), m.geo);
    io::WriteImage(dir / (name + "_final.png"), m.final);
  }
}

}  // namespace m3vs::fusion
