// Inspection of a data folder: recognises the layout (training / scan / collection of scans,
// see layout.h) and checks that the data can be used: missing files, cams that do not parse,
// pair.txt views without an image, empty or inverted depth ranges, image sizes that disagree.
// `m3vs inspect PATH` prints the report.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "m3vs/io/layout.h"

namespace m3vs::io {

enum class Severity {
  kInfo,     // worth knowing, harmless
  kWarning,  // suspicious but usable (e.g. a view without sources, depth_min <= 0)
  kError,    // the data cannot be used as is
};
std::string ToString(Severity severity);  // "info", "warning", "error"

struct InspectProblem {
  Severity severity = Severity::kError;
  std::filesystem::path path;  // the file or folder concerned
  std::string message;
};

// Statistics over the reference views of the pair file(s).
struct PairStats {
  int64_t views = 0;        // reference views
  int64_t min_sources = 0;  // over views (0 when there are none)
  double mean_sources = 0.0;
  int64_t max_sources = 0;
  int64_t views_without_sources = 0;
};

// Depth ranges over every camera that parsed.
struct DepthRangeStats {
  int64_t cameras = 0;         // cameras that parsed
  double min_depth_min = 0.0;  // smallest / largest depth_min
  double max_depth_min = 0.0;
  double min_interval = 0.0;  // smallest / largest depth_interval
  double max_interval = 0.0;
  int64_t with_depth_max = 0;  // cameras with an explicit depth_max (31 tokens)
  double max_depth_max = 0.0;  // largest explicit depth_max
};

struct InspectOptions {
  // Read every image's header for its size (false: only the first image of each scan).
  bool check_all_image_sizes = true;  // default true
  // Parse the ground truth files (gt/points.ply, ObsMask, Plane, depth_gt) when present.
  bool check_ground_truth = true;  // default true

  void Check() const {}
  std::string ToString() const;
};

struct InspectReport {
  std::filesystem::path path;
  LayoutKind layout = LayoutKind::kUnknown;
  std::vector<std::string> scans;  // scan names (training: "scan1"; scans: folder names)
  int64_t views = 0;               // reference views summed over scans
  int64_t images = 0;              // image files found
  int64_t lights = 0;              // training layout: lights per view (0 otherwise)
  int image_width = 0;             // the common image size (0 when unknown)
  int image_height = 0;
  bool mixed_resolution = false;  // scans (of a collection) with different sizes
  DepthRangeStats depth;
  PairStats pairs;
  std::vector<InspectProblem> problems;
  bool usable = false;  // layout recognised and no kError problem

  int64_t Count(Severity severity) const;
  // The summary, then every problem, one per line.
  std::string ToString() const;
};

// Never throws for bad data (that becomes a problem in the report); throws InvalidArgument only
// for bad options.
InspectReport InspectPath(const std::filesystem::path& path, const InspectOptions& options = {});

}  // namespace m3vs::io
