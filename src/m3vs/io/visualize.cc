#include "m3vs/io/visualize.h"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

#include "m3vs/util/errors.h"

namespace m3vs::io {
namespace {

bool Valid(float v, bool zero_is_invalid) {
  return std::isfinite(v) && (!zero_is_invalid || v > 0);
}

const cv::Scalar kPalette[] = {{31, 119, 180},
                               {255, 127, 14},
                               {44, 160, 44},
                               {214, 39, 40},
                               {148, 103, 189},
                               {140, 86, 75},
                               {227, 119, 194},
                               {127, 127, 127},
                               {188, 189, 34},
                               {23, 190, 207}};

}  // namespace

cv::Mat ColorizeMap(const cv::Mat& map, double lo, double hi, bool zero_is_invalid) {
  if (map.type() != CV_32FC1) throw InvalidArgument("ColorizeMap expects a CV_32FC1 map");
  std::vector<float> values;
  values.reserve(map.total());
  for (int r = 0; r < map.rows; ++r) {
    const float* row = map.ptr<float>(r);
    for (int c = 0; c < map.cols; ++c) {
      if (Valid(row[c], zero_is_invalid)) values.push_back(row[c]);
    }
  }
  if (lo >= hi && !values.empty()) {
    auto at = [&](double q) {
      const size_t k = std::min(values.size() - 1, static_cast<size_t>(q * (values.size() - 1)));
      std::nth_element(values.begin(), values.begin() + k, values.end());
      return values[k];
    };
    lo = at(0.02);
    hi = at(0.98);
    if (hi <= lo) hi = lo + 1e-6;
  }
  cv::Mat gray(map.size(), CV_8UC1, cv::Scalar(0));
  cv::Mat valid(map.size(), CV_8UC1, cv::Scalar(0));
  for (int r = 0; r < map.rows; ++r) {
    const float* row = map.ptr<float>(r);
    for (int c = 0; c < map.cols; ++c) {
      if (!Valid(row[c], zero_is_invalid)) continue;
      const double t = std::clamp((row[c] - lo) / (hi - lo), 0.0, 1.0);
      gray.at<uint8_t>(r, c) = static_cast<uint8_t>(std::lround(255 * t));
      valid.at<uint8_t>(r, c) = 255;
    }
  }
  cv::Mat bgr, rgb;
  cv::applyColorMap(gray, bgr, cv::COLORMAP_TURBO);
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  cv::Mat out(map.size(), CV_8UC3, cv::Scalar(0, 0, 0));
  rgb.copyTo(out, valid);
  return out;
}

cv::Mat DrawLineChart(const std::vector<ChartSeries>& series, const ChartOptions& o) {
  CheckArg(o.width >= 200 && o.height >= 150, "chart must be at least 200x150");
  cv::Mat img(o.height, o.width, CV_8UC3, cv::Scalar(255, 255, 255));
  const int left = 80, right = 20, top = 40, bottom = 50;
  const cv::Rect plot(left, top, o.width - left - right, o.height - top - bottom);
  auto ty = [&](double y) { return o.log_y ? std::log10(y) : y; };
  double x0 = std::numeric_limits<double>::infinity(), x1 = -x0, y0 = x0, y1 = -x0;
  for (const auto& s : series) {
    CheckArg(s.x.size() == s.y.size(), "chart series '" + s.name + "': x and y differ in length");
    for (size_t i = 0; i < s.x.size(); ++i) {
      if (!std::isfinite(s.y[i]) || (o.log_y && s.y[i] <= 0)) continue;
      x0 = std::min(x0, s.x[i]), x1 = std::max(x1, s.x[i]);
      y0 = std::min(y0, ty(s.y[i])), y1 = std::max(y1, ty(s.y[i]));
    }
  }
  if (!std::isfinite(x0)) x0 = 0, x1 = 1, y0 = 0, y1 = 1;
  if (x1 <= x0) x1 = x0 + 1;
  if (y1 <= y0) y1 = y0 + 1;
  const double pad = 0.05 * (y1 - y0);
  y0 -= pad, y1 += pad;
  auto px = [&](double x) { return plot.x + (x - x0) / (x1 - x0) * plot.width; };
  auto py = [&](double y) { return plot.y + plot.height - (ty(y) - y0) / (y1 - y0) * plot.height; };
  const cv::Scalar axis(60, 60, 60), grid(225, 225, 225);
  char label[32];
  for (int k = 0; k <= 5; ++k) {
    const double fy = y0 + (y1 - y0) * k / 5.0, fx = x0 + (x1 - x0) * k / 5.0;
    const int yy = static_cast<int>(plot.y + plot.height - plot.height * k / 5.0);
    const int xx = static_cast<int>(plot.x + plot.width * k / 5.0);
    cv::line(img, {plot.x, yy}, {plot.x + plot.width, yy}, grid, 1);
    cv::line(img, {xx, plot.y}, {xx, plot.y + plot.height}, grid, 1);
    std::snprintf(label, sizeof(label), "%.3g", o.log_y ? std::pow(10.0, fy) : fy);
    cv::putText(img, label, {5, yy + 4}, cv::FONT_HERSHEY_SIMPLEX, 0.4, axis, 1, cv::LINE_AA);
    std::snprintf(label, sizeof(label), "%.4g", fx);
    cv::putText(img,
                label,
                {xx - 15, plot.y + plot.height + 18},
                cv::FONT_HERSHEY_SIMPLEX,
                0.4,
                axis,
                1,
                cv::LINE_AA);
  }
  cv::rectangle(img, plot, axis, 1);
  cv::putText(img, o.title, {left, 25}, cv::FONT_HERSHEY_SIMPLEX, 0.6, axis, 1, cv::LINE_AA);
  cv::putText(img,
              o.x_label + "   (y: " + o.y_label + (o.log_y ? ", log" : "") + ")",
              {left, o.height - 12},
              cv::FONT_HERSHEY_SIMPLEX,
              0.45,
              axis,
              1,
              cv::LINE_AA);
  for (size_t k = 0; k < series.size(); ++k) {
    const cv::Scalar colour = kPalette[k % 10];
    const auto& s = series[k];
    bool have = false;
    cv::Point2d prev;
    for (size_t i = 0; i < s.x.size(); ++i) {
      if (!std::isfinite(s.y[i]) || (o.log_y && s.y[i] <= 0)) {
        have = false;
        continue;
      }
      const cv::Point2d p(px(s.x[i]), py(s.y[i]));
      if (have) cv::line(img, prev, p, colour, 2, cv::LINE_AA);
      prev = p, have = true;
    }
    const int ly = top + 18 + 18 * static_cast<int>(k);
    cv::line(
        img, {plot.x + plot.width - 150, ly - 4}, {plot.x + plot.width - 130, ly - 4}, colour, 2);
    cv::putText(img,
                s.name,
                {plot.x + plot.width - 125, ly},
                cv::FONT_HERSHEY_SIMPLEX,
                0.45,
                axis,
                1,
                cv::LINE_AA);
  }
  return img;
}

cv::Mat UpscaleToWidth(const cv::Mat& image, int min_width) {
  if (image.empty() || image.cols >= min_width) return image;
  const int f = (min_width + image.cols - 1) / image.cols;
  cv::Mat out;
  cv::resize(image, out, cv::Size(image.cols * f, image.rows * f), 0, 0, cv::INTER_NEAREST);
  return out;
}

}  // namespace m3vs::io
