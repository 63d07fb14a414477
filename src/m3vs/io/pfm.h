// PFM images ("Pf" = 1 channel, "PF" = 3 channels RGB interleaved). Header "P?\nW H\nscale\n";
// a negative scale means little-endian. Rows are stored bottom to top; in memory they are top to
// bottom (row 0 = image top), as everywhere in m3vs.
#pragma once

#include <opencv2/core/mat.hpp>

#include <filesystem>

namespace m3vs::io {

// Returns CV_32FC1 (Pf) or CV_32FC3 (PF, channels in file order: R, G, B).
cv::Mat ReadPfm(const std::filesystem::path& path);
// Writes CV_32FC1 or CV_32FC3 (any other type is an InvalidArgument), atomically.
void WritePfm(const std::filesystem::path& path, const cv::Mat& image, bool little_endian = true);
// Width, height and channels from the header only (the file size is checked against them).
struct PfmInfo {
  int width = 0;
  int height = 0;
  int channels = 0;           // 1 (Pf) or 3 (PF)
  bool little_endian = true;  // negative scale
};
PfmInfo ReadPfmInfo(const std::filesystem::path& path);

}  // namespace m3vs::io
