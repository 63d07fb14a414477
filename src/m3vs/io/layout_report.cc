// InspectReport formatting (the text `m3vs inspect` prints) and small helpers.
#include <algorithm>
#include <cstdio>
#include <sstream>

#include "m3vs/io/layout_check.h"

namespace m3vs::io {

std::string ToString(Severity severity) {
  switch (severity) {
    case Severity::kInfo:
      return "info";
    case Severity::kWarning:
      return "warning";
    case Severity::kError:
      return "error";
  }
  return "error";
}

std::string InspectOptions::ToString() const {
  return std::string("check_all_image_sizes=") + (check_all_image_sizes ? "true" : "false") +
         " check_ground_truth=" + (check_ground_truth ? "true" : "false");
}

int64_t InspectReport::Count(Severity severity) const {
  return std::count_if(problems.begin(), problems.end(), [&](const InspectProblem& p) {
    return p.severity == severity;
  });
}

std::string InspectReport::ToString() const {
  std::ostringstream ss;
  char buffer[256];
  ss << "path:        " << path.string() << "\n";
  ss << "layout:      " << io::ToString(layout) << "\n";
  ss << "scans:       " << scans.size();
  for (size_t i = 0; i < scans.size() && i < 12; ++i) ss << (i ? " " : " (") << scans[i];
  if (!scans.empty()) ss << (scans.size() > 12 ? " ...)" : ")");
  ss << "\n";
  ss << "views:       " << views
     << (layout == LayoutKind::kTraining ? " (per-scan views x scans)" : "") << "\n";
  ss << "images:      " << images;
  if (lights > 0) ss << " (" << lights << " lights)";
  ss << "\n";
  ss << "resolution:  ";
  if (image_width > 0) {
    ss << image_width << "x" << image_height << (mixed_resolution ? " (mixed; first scan)" : "");
  } else {
    ss << "unknown";
  }
  ss << "\n";
  if (depth.cameras > 0) {
    std::snprintf(buffer,
                  sizeof(buffer),
                  "depth range: depth_min %g..%g, depth_interval %g..%g (%lld cameras)",
                  depth.min_depth_min,
                  depth.max_depth_min,
                  depth.min_interval,
                  depth.max_interval,
                  static_cast<long long>(depth.cameras));
    ss << buffer;
    if (depth.with_depth_max > 0) ss << ", depth_max up to " << depth.max_depth_max;
    ss << "\n";
  } else {
    ss << "depth range: no camera parsed\n";
  }
  std::snprintf(buffer,
                sizeof(buffer),
                "pairs:       %lld reference views, sources min %lld / mean %.2f / max %lld",
                static_cast<long long>(pairs.views),
                static_cast<long long>(pairs.min_sources),
                pairs.mean_sources,
                static_cast<long long>(pairs.max_sources));
  ss << buffer << "\n";
  ss << "problems:    " << Count(Severity::kError) << " errors, " << Count(Severity::kWarning)
     << " warnings, " << Count(Severity::kInfo) << " info\n";
  ss << "usable:      " << (usable ? "yes" : "no") << "\n";
  for (const InspectProblem& p : problems) {
    ss << "  " << io::ToString(p.severity) << ": " << p.path.string() << ": " << p.message << "\n";
  }
  return ss.str();
}

}  // namespace m3vs::io
