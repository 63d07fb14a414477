#include "m3vs/io/image.h"

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cctype>
#include <fstream>
#include <string>
#include <vector>

#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"

namespace m3vs::io {

namespace fs = std::filesystem;

namespace {

std::string LowerExtension(const fs::path& path) {
  std::string ext = path.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) {
    return static_cast<char>(std::tolower(c));
  });
  return ext;
}

void RequireReadable(const fs::path& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) throw IoError(path, "no such file");
  if (!fs::is_regular_file(path, ec)) throw IoError(path, "not a regular file");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw IoError(path, "cannot open for reading");
}

// Swaps BGR(A) <-> RGB(A) for 3- and 4-channel images; returns others unchanged.
cv::Mat SwapRedBlue(const cv::Mat& image) {
  cv::Mat out;
  if (image.channels() == 3) {
    cv::cvtColor(image, out, cv::COLOR_BGR2RGB);
  } else if (image.channels() == 4) {
    cv::cvtColor(image, out, cv::COLOR_BGRA2RGBA);
  } else {
    out = image;
  }
  return out;
}

uint32_t BigEndian32(const unsigned char* p) {
  return (uint32_t(p[0]) << 24) | (uint32_t(p[1]) << 16) | (uint32_t(p[2]) << 8) | p[3];
}

// PNG: the IHDR chunk is first, width/height big-endian at bytes 16..23.
bool PngSize(const std::vector<unsigned char>& head, cv::Size* size) {
  static const unsigned char kMagic[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  if (head.size() < 24 || !std::equal(kMagic, kMagic + 8, head.begin())) return false;
  if (std::string(head.begin() + 12, head.begin() + 16) != "IHDR") return false;
  const uint32_t w = BigEndian32(&head[16]), h = BigEndian32(&head[20]);
  if (w == 0 || h == 0 || w > (1u << 24) || h > (1u << 24)) return false;
  *size = cv::Size(static_cast<int>(w), static_cast<int>(h));
  return true;
}

// JPEG: walk the marker segments up to the first SOFn.
bool JpegSize(std::ifstream& in, cv::Size* size) {
  in.clear();
  in.seekg(0);
  unsigned char b[2];
  if (!in.read(reinterpret_cast<char*>(b), 2) || b[0] != 0xFF || b[1] != 0xD8) return false;
  for (int segments = 0; segments < 10000; ++segments) {
    int c = in.get();
    while (c == 0xFF) c = in.get();  // fill bytes
    if (c == EOF) return false;
    const int marker = c;
    if (marker == 0xD8 || (marker >= 0xD0 && marker <= 0xD7) || marker == 0x01) continue;
    unsigned char len_bytes[2];
    if (!in.read(reinterpret_cast<char*>(len_bytes), 2)) return false;
    const int length = (len_bytes[0] << 8) | len_bytes[1];
    if (length < 2) return false;
    const bool sof =
        marker >= 0xC0 && marker <= 0xCF && marker != 0xC4 && marker != 0xC8 && marker != 0xCC;
    if (sof) {
      unsigned char s[5];
      if (length < 7 || !in.read(reinterpret_cast<char*>(s), 5)) return false;
      const int h = (s[1] << 8) | s[2], w = (s[3] << 8) | s[4];
      if (w == 0 || h == 0) return false;
      *size = cv::Size(w, h);
      return true;
    }
    in.seekg(length - 2, std::ios::cur);
    if (!in) return false;
  }
  return false;
}

}  // namespace

cv::Mat ReadImage(const fs::path& path, ImageColor color) {
  RequireReadable(path);
  int flags = cv::IMREAD_UNCHANGED;
  if (color == ImageColor::kRgb) flags = cv::IMREAD_COLOR | cv::IMREAD_ANYDEPTH;
  if (color == ImageColor::kGray) flags = cv::IMREAD_GRAYSCALE | cv::IMREAD_ANYDEPTH;
  cv::Mat image;
  try {
    image = cv::imread(path.string(), flags);
  } catch (const cv::Exception& e) {
    throw FormatError(path, 0, std::string("cannot decode the image: ") + e.what());
  }
  if (image.empty()) {
    throw FormatError(path, 0, "cannot decode the image (corrupt or unsupported format)");
  }
  if (image.depth() != CV_8U && image.depth() != CV_16U) {
    throw FormatError(
        path,
        0,
        "unsupported pixel type " + cv::typeToString(image.type()) + " (expected 8-bit or 16-bit)");
  }
  return color == ImageColor::kGray ? image : SwapRedBlue(image);
}

void WriteImage(const fs::path& path, const cv::Mat& image, int jpeg_quality) {
  const std::string ext = LowerExtension(path);
  CheckArg(!image.empty() && image.dims == 2,
           "WriteImage(" + path.string() + "): empty or non-2D image");
  CheckArg(image.depth() == CV_8U || image.depth() == CV_16U,
           "WriteImage(" + path.string() + "): expected CV_8U or CV_16U, got " +
               cv::typeToString(image.type()));
  CheckArg(image.channels() == 1 || image.channels() == 3 || image.channels() == 4,
           "WriteImage(" + path.string() + "): expected 1, 3 or 4 channels");
  const bool jpeg = ext == ".jpg" || ext == ".jpeg";
  CheckArg(ext == ".png" || jpeg || ext == ".bmp" || ext == ".tif" || ext == ".tiff" ||
               ext == ".ppm" || ext == ".pgm",
           "WriteImage(" + path.string() + "): unsupported extension '" + ext +
               "' (png, jpg, jpeg, bmp, tif, tiff, ppm, pgm)");
  if (jpeg) {
    CheckArg(image.depth() == CV_8U && image.channels() != 4,
             "WriteImage(" + path.string() + "): JPEG needs an 8-bit gray or RGB image");
    CheckArg(jpeg_quality >= 0 && jpeg_quality <= 100,
             "WriteImage: jpeg_quality must be in [0, 100]");
  }
  if (ext == ".bmp") {
    CheckArg(image.depth() == CV_8U, "WriteImage(" + path.string() + "): BMP needs 8 bits");
  }
  const cv::Mat bgr = SwapRedBlue(image);
  std::vector<int> params;
  if (jpeg) params = {cv::IMWRITE_JPEG_QUALITY, jpeg_quality};
  WriteAtomically(path, [&](const fs::path& tmp) {
    bool ok = false;
    try {
      ok = cv::imwrite(tmp.string(), bgr, params);
    } catch (const cv::Exception& e) {
      throw IoError(path, std::string("cannot write the image: ") + e.what());
    }
    if (!ok) throw IoError(path, "cannot write the image");
  });
}

cv::Size ReadImageSize(const fs::path& path) {
  RequireReadable(path);
  std::ifstream in(path, std::ios::binary);
  std::vector<unsigned char> head(24);
  in.read(reinterpret_cast<char*>(head.data()), head.size());
  head.resize(static_cast<size_t>(in.gcount()));
  cv::Size size;
  if (PngSize(head, &size)) return size;
  if (head.size() >= 2 && head[0] == 0xFF && head[1] == 0xD8 && JpegSize(in, &size)) return size;
  return ReadImage(path, ImageColor::kUnchanged).size();
}

}  // namespace m3vs::io
