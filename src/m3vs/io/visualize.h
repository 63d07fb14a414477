// Pictures that say more than numbers: colour-mapped depth, confidence and error maps, and line
// charts (loss curves). All images are RGB CV_8UC3, ready for io::WriteImage.
#pragma once

#include <opencv2/core/mat.hpp>

#include <string>
#include <vector>

namespace m3vs::io {

// Maps a CV_32FC1 map to colour (turbo colour map) over [lo, hi]; pixels that are not finite,
// or <= 0 when `zero_is_invalid`, are black. lo >= hi: the 2nd/98th percentiles of valid pixels.
cv::Mat ColorizeMap(const cv::Mat& map, double lo = 0, double hi = 0, bool zero_is_invalid = true);
// `image` enlarged by the smallest integer factor that makes it at least `min_width` wide
// (nearest neighbour, so every depth pixel stays a visible block); unchanged if already wide.
cv::Mat UpscaleToWidth(const cv::Mat& image, int min_width);

struct ChartSeries {
  std::string name;
  std::vector<double> x, y;  // same length; non-finite y values are gaps
};

struct ChartOptions {
  std::string title;
  std::string x_label = "step";
  std::string y_label = "loss";
  bool log_y = false;  // log10 axis (non-positive values are dropped)
  int width = 960;
  int height = 540;
};

// Draws the series with axes, ticks and a legend.
cv::Mat DrawLineChart(const std::vector<ChartSeries>& series, const ChartOptions& options);

}  // namespace m3vs::io
