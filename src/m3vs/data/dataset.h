// The dataset interface shared by DTU training, scan folders (DTU test, Tanks and Temples,
// COLMAP imports) and BlendedMVS, plus the pieces they share (view loading, source selection,
// depth hypotheses).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "m3vs/data/sample.h"
#include "m3vs/data/transforms.h"
#include "m3vs/geometry/views.h"
#include "m3vs/io/mvsnet_cam.h"

namespace m3vs::data {

// A random-access list of samples. Get() must be thread-safe (the loader calls it from worker
// threads); every dataset reads its index (cams, pair files, lists) in the constructor and the
// images/depths in Get(). Errors: IoError/FormatError naming the file, DataError for
// inconsistent folders.
class MvsDataset {
 public:
  virtual ~MvsDataset() = default;
  virtual int64_t size() const = 0;
  virtual MvsSample Get(int64_t index) const = 0;
  // "scan1 ref 3 light 2": for logs and error messages.
  virtual std::string Describe(int64_t index) const = 0;
};

// Scan names from a list file (one per line; blank lines and '#' comments skipped);
// DataError if it lists nothing).
std::vector<std::string> ReadScanList(const std::filesystem::path& path);

// How depth hypotheses are placed (D = num_depths, s = interval_scale).
enum class DepthSampling {
  kFileInterval,  // depth_min + k * interval * s (MVSNet/M3VSNet DTU: 425 + k * 2.5 * 1.06)
  kFitRange,      // depth_min + k * (depth_max - depth_min) / (D - 1) * s, when the cam has
                  // depth_max (4-number line); otherwise as kFileInterval
};

// How the GT mask is made from the GT depth d (interval i = file interval * interval_scale).
enum class MaskRule {
  kPositive,     // d > 0
  kDepthRange,   // depth_min + i < d < depth_min + (D - 2) i (M3VSNet's dtu_yao.py)
  kDepthVisual,  // DTU training only: depth_visual_%04d.png / 255 > 0.5, resampled like depth
};

// Options every dataset has.
// The sizes (num_views, num_depth, interval_scale: geometry::ViewOptions) plus how to load them.
struct ViewOptions : geometry::ViewOptions {
  DepthSampling depth_sampling = DepthSampling::kFileInterval;
  ResolutionOptions resolution;
  bool load_depth_gt = true;  // where the layout has GT depth

  void Check() const;
  std::string ToString() const;
};

// The first n sources of `pair` (pair.txt order, best first). Fewer than n are padded by
// repeating the list from its start (CasMVSNet's rule); an empty list gives nullopt (such
// references are skipped).
std::optional<std::vector<int>> SelectSources(const io::ViewPair& pair, int n);

// (D) float32 hypotheses for a cam, per `options.depth_sampling`.
at::Tensor DepthValuesFor(const io::MvsCamera& cam, const ViewOptions& options);

// One view read from disk: the image (with `K_image`, its intrinsics for the stored image) is
// transformed by `t` and returned with K for the output grid.
struct LoadedView {
  at::Tensor image;         // (3, H, W) float32 in [0, 1]
  Eigen::Matrix3d K;        // for (H, W)
  ViewTransform transform;  // stored image -> (H, W)
};
LoadedView LoadView(const std::filesystem::path& image_path,
                    const Eigen::Matrix3d& K_image,
                    const ResolutionOptions& resolution);

// One view as stored: its image, cam, and the intrinsics for the stored image (which differ from
// cam.K where the cam is for another grid, as DTU's 1/4-scale training cams are).
struct StoredView {
  std::filesystem::path image;
  io::MvsCamera cam;
  Eigen::Matrix3d K_image;
};

// Assembles the sample of `ref` and its `sources`: `view(v)` gives each stored view; loads and
// transforms each image, checks that every view has the same output size (DataError naming the
// image), stacks images, K and E, sets depth_values from the reference cam and ref_view /
// src_views. `ref_transform`, if given, receives the reference view's ViewTransform (for
// AttachDepthGt).
MvsSample AssembleSample(int ref,
                         const std::vector<int>& sources,
                         const std::function<StoredView(int)>& view,
                         const ViewOptions& options,
                         ViewTransform* ref_transform = nullptr);

// A GT depth map: a PFM that must have one channel (DataError naming the file otherwise).
cv::Mat ReadDepthPfm(const std::filesystem::path& path);

// GT depth (CV_32FC1 covering the stored reference image) resampled to (H/4, W/4) of the
// sample's images by TransformDepth; sets depth_gt and mask by `rule` (kPositive: d > 0;
// kDepthRange: depth_values[1] < d < depth_values[D-2]). kDepthVisual needs the mask image:
// pass it as `visual` (CV_32FC1 at any resolution, > 0.5 = valid), resampled the same way.
void AttachDepthGt(const cv::Mat& depth,
                   const ViewTransform& ref_transform,
                   MaskRule rule,
                   MvsSample* sample,
                   const cv::Mat& visual = cv::Mat());

}  // namespace m3vs::data
