#include "m3vs/io/visualize.h"

#include <gtest/gtest.h>

#include <cmath>

#include "m3vs/util/errors.h"

namespace m3vs::io {
namespace {

TEST(Visualize, ColorizeMapsRangeAndBlanksInvalid) {
  cv::Mat m(2, 3, CV_32FC1);
  m.at<float>(0, 0) = 1;
  m.at<float>(0, 1) = 2;
  m.at<float>(0, 2) = 3;
  m.at<float>(1, 0) = 0;  // invalid
  m.at<float>(1, 1) = NAN;
  m.at<float>(1, 2) = 3;
  const cv::Mat c = ColorizeMap(m, 1, 3);
  ASSERT_EQ(c.type(), CV_8UC3);
  EXPECT_EQ(c.at<cv::Vec3b>(1, 0), cv::Vec3b(0, 0, 0));
  EXPECT_EQ(c.at<cv::Vec3b>(1, 1), cv::Vec3b(0, 0, 0));
  EXPECT_EQ(c.at<cv::Vec3b>(0, 2), c.at<cv::Vec3b>(1, 2));  // same value, same colour
  EXPECT_NE(c.at<cv::Vec3b>(0, 0), c.at<cv::Vec3b>(0, 2));  // ends of the range differ
  EXPECT_THROW(ColorizeMap(cv::Mat(2, 2, CV_8UC1)), InvalidArgument);
}

TEST(Visualize, LineChartDrawsSeries) {
  ChartSeries s{"loss", {0, 1, 2, 3}, {4, 2, 1, 0.5}};
  ChartOptions o;
  o.log_y = true;
  const cv::Mat img = DrawLineChart({s}, o);
  ASSERT_EQ(img.size(), cv::Size(o.width, o.height));
  // The first series' colour (31, 119, 180) appears in the plot.
  int coloured = 0;
  for (int r = 0; r < img.rows; ++r) {
    for (int c = 0; c < img.cols; ++c)
      coloured += img.at<cv::Vec3b>(r, c) == cv::Vec3b(31, 119, 180);
  }
  EXPECT_GT(coloured, 100);
  EXPECT_THROW(DrawLineChart({ChartSeries{"bad", {0, 1}, {1}}}, o), InvalidArgument);
}

}  // namespace
}  // namespace m3vs::io
