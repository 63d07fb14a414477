// Images through OpenCV: 8-bit and 16-bit PNG, JPEG. m3vs keeps colour images in RGB order.
#pragma once

#include <opencv2/core/mat.hpp>

#include <filesystem>

namespace m3vs::io {

enum class ImageColor { kRgb, kGray, kUnchanged };

// Reads at the stored bit depth (CV_8U or CV_16U). kRgb: 3 channels RGB; kGray: 1 channel;
// kUnchanged: as stored (BGR->RGB swapped for 3/4 channels). Throws IoError/FormatError.
cv::Mat ReadImage(const std::filesystem::path& path, ImageColor color = ImageColor::kRgb);
// Writes an RGB (or gray) CV_8U/CV_16U image, format from the extension, atomically.
void WriteImage(const std::filesystem::path& path, const cv::Mat& image, int jpeg_quality = 95);
// Image width/height without decoding the pixels where the format allows it.
cv::Size ReadImageSize(const std::filesystem::path& path);

}  // namespace m3vs::io
