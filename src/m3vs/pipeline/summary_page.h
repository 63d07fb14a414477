// The report pages of a reconstruction: OUT/summary.md and OUT/summary.html, with an
// interactive 3D view of the fused cloud (OUT/viewer/; docs/report.md).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>

#include "m3vs/io/ply.h"
#include "m3vs/pipeline/reconstruct.h"

namespace m3vs::pipeline {

struct CloudViewerOptions {
  // Clouds above this are subsampled by an even, deterministic stride (the page stays light:
  // 500k points make a 6 MB cloud.js).
  int64_t max_points = 500000;
  // World->camera rotation of the initial view (rows: right, down, forward in world
  // coordinates), e.g. the first view's. Unset: looking along +z, y down.
  std::optional<Eigen::Matrix3d> view_rotation;

  void Check() const;  // InvalidArgument unless max_points >= 1 and the rotation is finite
};

struct SummaryPageOptions {
  CloudViewerOptions viewer;  // view_rotation unset: the first camera of the scan, if readable
};

// Writes DIR/cloud.js (the cloud as `window.M3VS_CLOUD = {...JSON...};`: positions as base64
// uint16 per axis over the bounding box, colours as base64 uint8 RGB) and DIR/viewer.js.
// Non-finite points are dropped. Returns the number of points written (0: no viewer to show).
int64_t WriteCloudViewer(const io::PointCloud& cloud,
                         const std::filesystem::path& dir,
                         const CloudViewerOptions& options = {});

// Writes OUT/summary.md and OUT/summary.html: the figures (an HTML table), the 3D view of the
// fused cloud (OUT/viewer/; a "no points" message for an empty cloud), and the depth,
// confidence and error maps of a few views (OUT/preview/, OUT/eval/error_maps/).
// summary.html#viewer-only shows the 3D view alone, filling the window.
void WriteSummaryPages(const ReconstructReport& report,
                       const std::string& title,
                       const std::string& notes,
                       const SummaryPageOptions& options = {});

// viewer.js, built into the library (generated viewer_js.cc) so that an installed m3vs needs no
// source tree.
const char* ViewerScript();

}  // namespace m3vs::pipeline
