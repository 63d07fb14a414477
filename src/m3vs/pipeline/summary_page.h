// The report pages of a reconstruction: OUT/summary.md and OUT/summary.html.
#pragma once

#include <string>

#include "m3vs/pipeline/reconstruct.h"

namespace m3vs::pipeline {

// Writes OUT/summary.md and OUT/summary.html: the figures, the fused cloud, and the depth,
// confidence and error maps of a few views (OUT/preview/, OUT/eval/error_maps/).
void WriteSummaryPages(const ReconstructReport& report, const std::string& title,
                       const std::string& notes);

}  // namespace m3vs::pipeline
