#include "m3vs/io/layout_check.h"

#include <opencv2/core/types.hpp>

#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <optional>
#include <set>
#include <sstream>

#include "m3vs/io/image.h"
#include "m3vs/io/layout_inspector.h"
#include "m3vs/io/mat_file.h"
#include "m3vs/io/mvsnet_cam.h"
#include "m3vs/io/pfm.h"
#include "m3vs/io/ply.h"
#include "m3vs/util/errors.h"

namespace m3vs::io {
namespace inspect {

bool Exists(const fs::path& path) {
  std::error_code ec;
  return fs::is_regular_file(path, ec);
}

std::string Cause(const Error& error, const fs::path& path) {
  const std::string what = error.what();
  const std::string prefix = path.string();
  if (what.compare(0, prefix.size(), prefix) != 0) return what;
  std::string rest = what.substr(prefix.size());
  if (rest.rfind(": ", 0) == 0) return rest.substr(2);
  if (rest.rfind(":", 0) == 0) return "line " + rest.substr(1);
  if (rest.rfind(" (", 0) == 0) {
    const size_t close = rest.find(')');
    if (close != std::string::npos) return rest.substr(2, close - 2) + rest.substr(close + 1);
  }
  return rest;
}

std::string SizeString(const cv::Size& size) {
  return std::to_string(size.width) + "x" + std::to_string(size.height);
}

void Inspector::Problem(Severity severity, const fs::path& path, const std::string& message) {
  report_.problems.push_back({severity, path, message});
}

void Inspector::Flush(const Aggregate& a) {
  if (a.count == 0) return;
  std::string message = std::to_string(a.count) + " " + a.what + ": ";
  for (size_t i = 0; i < a.examples.size(); ++i) message += (i ? ", " : "") + a.examples[i];
  if (a.count > static_cast<int64_t>(a.examples.size())) message += ", ...";
  Problem(a.severity, a.count == 1 ? a.first : a.first.parent_path(), message);
}

std::optional<PairFile> Inspector::ReadPair(const fs::path& path) {
  if (!Exists(path)) {
    Problem(Severity::kError, path, "missing pair.txt");
    return std::nullopt;
  }
  try {
    return ReadPairFile(path);
  } catch (const Error& e) {
    Problem(Severity::kError, path, std::string("pair.txt does not parse: ") + Cause(e, path));
    return std::nullopt;
  }
}

void Inspector::AddPairStats(const PairFile& pairs, const fs::path& path) {
  PairStats& s = report_.pairs;
  int64_t total = static_cast<int64_t>(s.mean_sources * s.views + 0.5);
  std::vector<std::string> no_sources;
  for (const ViewPair& view : pairs.views) {
    const int64_t n = static_cast<int64_t>(view.sources.size());
    s.min_sources = s.views == 0 ? n : std::min(s.min_sources, n);
    s.max_sources = std::max(s.max_sources, n);
    ++s.views;
    total += n;
    if (n == 0) {
      ++s.views_without_sources;
      if (no_sources.size() < kMaxExamples) no_sources.push_back(std::to_string(view.ref_id));
    }
    for (const auto& [src, score] : view.sources) {
      if (src == view.ref_id) {
        Problem(Severity::kWarning,
                path,
                "view " + std::to_string(view.ref_id) + " lists itself as a source");
      }
    }
  }
  s.mean_sources = s.views ? static_cast<double>(total) / s.views : 0.0;
  const int64_t count = std::count_if(
      pairs.views.begin(), pairs.views.end(), [](const ViewPair& v) { return v.sources.empty(); });
  if (count > 0) {
    std::string list;
    for (size_t i = 0; i < no_sources.size(); ++i) list += (i ? ", " : "") + no_sources[i];
    if (count > static_cast<int64_t>(no_sources.size())) list += ", ...";
    Problem(Severity::kWarning,
            path,
            std::to_string(count) +
                " views have no source views (they cannot be reference "
                "views): " +
                list);
  }
  if (pairs.views.empty()) Problem(Severity::kError, path, "pair.txt lists no views");
}

// Parses and checks one camera. `image_size` is the size K should fit, scaled by `k_scale`
// (the training layout's K is for the 1/4 grid).
std::optional<MvsCamera> Inspector::ReadCamera(const fs::path& path) {
  MvsCamera cam;
  try {
    cam = ReadMvsCamera(path);
  } catch (const Error& e) {
    Problem(Severity::kError, path, std::string("camera does not parse: ") + Cause(e, path));
    return std::nullopt;
  }
  DepthRangeStats& d = report_.depth;
  if (d.cameras == 0) {
    d.min_depth_min = d.max_depth_min = cam.depth_min;
    d.min_interval = d.max_interval = cam.depth_interval;
  }
  ++d.cameras;
  d.min_depth_min = std::min(d.min_depth_min, cam.depth_min);
  d.max_depth_min = std::max(d.max_depth_min, cam.depth_min);
  d.min_interval = std::min(d.min_interval, cam.depth_interval);
  d.max_interval = std::max(d.max_interval, cam.depth_interval);
  if (cam.depth_max) {
    d.max_depth_max =
        d.with_depth_max == 0 ? *cam.depth_max : std::max(d.max_depth_max, *cam.depth_max);
    ++d.with_depth_max;
  }
  if (cam.depth_interval <= 0) {
    Problem(Severity::kError, path, "empty depth range: depth_interval <= 0");
  }
  if (cam.depth_num && *cam.depth_num <= 0) {
    Problem(Severity::kError, path, "empty depth range: depth_num <= 0");
  }
  if (cam.depth_max && *cam.depth_max <= cam.depth_min) {
    Problem(Severity::kError, path, "inverted depth range: depth_max <= depth_min");
  }
  if (cam.depth_min <= 0) {
    Problem(Severity::kWarning, path, "depth_min <= 0 (planes behind the camera)");
  }
  if (!(cam.K(0, 0) > 0) || !(cam.K(1, 1) > 0)) {
    Problem(Severity::kError, path, "focal lengths must be positive");
  }
  const Eigen::Matrix3d R = cam.cam_from_world.topLeftCorner<3, 3>();
  if ((R * R.transpose() - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() > 1e-3 ||
      R.determinant() < 0) {
    Problem(Severity::kWarning, path, "extrinsic rotation is not a rotation (R R^T != I)");
  }
  return cam;
}

void Inspector::CheckPrincipalPoint(const MvsCamera& cam,
                                    const cv::Size& grid,
                                    const fs::path& path) {
  const double cx = cam.K(0, 2), cy = cam.K(1, 2);
  if (cx < 0 || cy < 0 || cx > grid.width || cy > grid.height) {
    Problem(Severity::kWarning,
            path,
            "principal point (" + std::to_string(cx) + ", " + std::to_string(cy) +
                ") outside the " + SizeString(grid) + " grid its K is for");
  }
}

// Reads an image size, reporting a problem (and returning nullopt) when it cannot be read.
std::optional<cv::Size> Inspector::ImageSize(const fs::path& path) {
  try {
    return ReadImageSize(path);
  } catch (const Error& e) {
    Problem(Severity::kError, path, std::string("image cannot be read: ") + Cause(e, path));
    return std::nullopt;
  }
}

void Inspector::CountImage(const cv::Size& size) {
  if (report_.image_width == 0) {
    report_.image_width = size.width;
    report_.image_height = size.height;
  } else if (size.width != report_.image_width || size.height != report_.image_height) {
    report_.mixed_resolution = true;
  }
}

void Inspector::CheckGroundTruth(const ScanLayout& scan,
                                 const PairFile& pairs,
                                 const cv::Size& image) {
  if (!options_.check_ground_truth) return;
  if (fs::is_directory(scan.root / "depth_gt")) {
    Aggregate missing{Severity::kWarning, "ground-truth depth maps missing"};
    for (const ViewPair& view : pairs.views) {
      const fs::path path = scan.GtDepthPath(view.ref_id);
      if (!Exists(path)) {
        missing.Add(path);
        continue;
      }
      try {
        const PfmInfo info = ReadPfmInfo(path);
        if (info.channels != 1) Problem(Severity::kError, path, "depth map must be Pf (1 channel)");
        if (image.width > 0 && (info.width != image.width || info.height != image.height)) {
          Problem(Severity::kWarning,
                  path,
                  "depth map is " + std::to_string(info.width) + "x" + std::to_string(info.height) +
                      ", image is " + SizeString(image));
        }
      } catch (const Error& e) {
        Problem(Severity::kError, path, std::string("depth map does not parse: ") + Cause(e, path));
      }
    }
    Flush(missing);
  }
  auto check = [&](const fs::path& path, const char* what, auto read) {
    if (!Exists(path)) return;
    try {
      read(path);
    } catch (const Error& e) {
      Problem(Severity::kError, path, std::string(what) + " does not parse: " + Cause(e, path));
    }
  };
  check(scan.GtPointsPath(), "ground-truth point cloud", [&](const fs::path& p) {
    if (ReadPly(p).empty()) Problem(Severity::kWarning, p, "ground-truth point cloud is empty");
  });
  check(scan.ObsMaskPath(), "ObsMask", [](const fs::path& p) { ReadObsMask(p); });
  check(scan.PlanePath(), "Plane", [](const fs::path& p) { ReadPlane(p); });
}

void Inspector::InspectScan(const fs::path& root, const std::string& name) {
  const ScanLayout scan{root};
  report_.scans.push_back(name);
  if (!fs::is_directory(root / "images")) {
    Problem(Severity::kError, root / "images", "missing images/ folder");
  }
  const std::optional<PairFile> pairs = ReadPair(scan.PairPath());
  if (!pairs) return;
  AddPairStats(*pairs, scan.PairPath());
  report_.views += static_cast<int64_t>(pairs->views.size());

  std::set<int> views;
  for (const ViewPair& v : pairs->views) views.insert(v.ref_id);
  for (const ViewPair& v : pairs->views) {
    for (const auto& src : v.sources) views.insert(src.first);
  }
  std::optional<cv::Size> scan_size;
  int size_view = -1;
  std::map<int, bool> has_image;
  for (int view : views) {
    const fs::path image_path = scan.ImagePath(view);
    has_image[view] = Exists(image_path);
    if (!has_image[view]) continue;
    ++report_.images;
    if (!options_.check_all_image_sizes && scan_size) continue;
    const std::optional<cv::Size> size = ImageSize(image_path);
    if (!size) continue;
    if (!scan_size) {
      scan_size = size;
      size_view = view;
      CountImage(*size);
    } else if (*size != *scan_size) {
      Problem(Severity::kError,
              image_path,
              "image size " + SizeString(*size) + " differs from " + SizeString(*scan_size) +
                  " of view " + std::to_string(size_view));
    }
  }
  for (const ViewPair& v : pairs->views) {
    if (!has_image[v.ref_id]) {
      Problem(Severity::kError,
              scan.ImagePath(v.ref_id),
              "pair.txt view " + std::to_string(v.ref_id) + " has no image");
    }
    for (const auto& src : v.sources) {
      if (!has_image[src.first] && !pairs->Find(src.first)) {
        Problem(Severity::kError,
                scan.ImagePath(src.first),
                "source view " + std::to_string(src.first) + " of view " +
                    std::to_string(v.ref_id) + " has no image");
      }
    }
  }
  for (int view : views) {
    const fs::path cam_path = scan.CameraPath(view);
    if (!Exists(cam_path)) {
      Problem(Severity::kError, cam_path, "view " + std::to_string(view) + " has no camera");
      continue;
    }
    const std::optional<MvsCamera> cam = ReadCamera(cam_path);
    if (cam && scan_size) CheckPrincipalPoint(*cam, *scan_size, cam_path);
  }
  CheckGroundTruth(scan, *pairs, scan_size.value_or(cv::Size()));
}

}  // namespace inspect

namespace fs = std::filesystem;

InspectReport InspectPath(const fs::path& path, const InspectOptions& options) {
  options.Check();
  InspectReport report;
  report.path = path;
  const fs::path name_path = path.filename().empty() ? path.parent_path() : path;
  inspect::Inspector inspector(options, &report);
  std::error_code ec;
  if (!fs::exists(path, ec)) {
    inspector.Problem(Severity::kError, path, "no such file or directory");
    return report;
  }
  report.layout = DetectLayout(path);
  switch (report.layout) {
    case LayoutKind::kTraining:
      inspector.InspectTraining(path);
      break;
    case LayoutKind::kScan:
      inspector.InspectScan(path, name_path.filename().string());
      break;
    case LayoutKind::kScanCollection:
      for (const fs::path& scan : ListScanFolders(path)) {
        inspector.InspectScan(scan, scan.filename().string());
      }
      break;
    case LayoutKind::kUnknown:
      inspector.Problem(Severity::kError,
                        path,
                        "not a recognised layout (expected Cameras/ + Rectified/ for training, "
                        "cams/ + pair.txt for a scan, or a folder of scans)");
      break;
  }
  report.usable = report.layout != LayoutKind::kUnknown && report.Count(Severity::kError) == 0;
  return report;
}

}  // namespace m3vs::io
