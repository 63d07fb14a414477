#include "m3vs/io/pfm.h"

#include <opencv2/core.hpp>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <string>
#include <vector>

#include "m3vs/io/text_tokens.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"

namespace m3vs::io {

namespace fs = std::filesystem;

namespace {

constexpr int64_t kMaxSide = 1 << 20;
constexpr size_t kMaxHeaderBytes = 256;

bool IsSpace(char c) {
  return c == ' ' || c == '\t' || c == '\n' || c == '\r' || c == '\v' || c == '\f';
}

bool HostIsLittleEndian() {
  const uint16_t one = 1;
  uint8_t first = 0;
  std::memcpy(&first, &one, 1);
  return first == 1;
}

struct Header {
  PfmInfo info;
  size_t data_offset = 0;
};

// Parses "P?<ws>W<ws>H<ws>scale<one ws>" from the first bytes of the file.
Header ParseHeader(const std::string& head, const fs::path& path) {
  Header header;
  size_t pos = 0;
  int line = 1;
  auto token = [&](const char* what) {
    while (pos < head.size() && IsSpace(head[pos])) line += (head[pos++] == '\n');
    const size_t start = pos;
    while (pos < head.size() && !IsSpace(head[pos])) ++pos;
    if (start == pos || pos >= head.size()) {
      throw FormatError(path, line, std::string("truncated PFM header, expected ") + what);
    }
    if (pos - start > 64) throw FormatError(path, line, std::string("expected ") + what);
    return head.substr(start, pos - start);
  };
  const std::string magic = token("'PF' or 'Pf'");
  if (magic == "Pf") {
    header.info.channels = 1;
  } else if (magic == "PF") {
    header.info.channels = 3;
  } else {
    throw FormatError(
        path, line, "expected PFM magic 'PF' or 'Pf', found '" + magic.substr(0, 8) + "'");
  }
  for (int* side : {&header.info.width, &header.info.height}) {
    const char* what = side == &header.info.width ? "the width" : "the height";
    const std::string t = token(what);
    int64_t value = 0;
    if (!ParseInt64(t, &value) || value <= 0 || value > kMaxSide) {
      throw FormatError(path,
                        line,
                        std::string("expected ") + what + " as an integer in [1, " +
                            std::to_string(kMaxSide) + "], found '" + t + "'");
    }
    *side = static_cast<int>(value);
  }
  const std::string t = token("the scale");
  double scale = 0.0;
  if (!ParseFiniteDouble(t, &scale) || scale == 0.0) {
    throw FormatError(
        path,
        line,
        "expected a nonzero finite scale (negative = little-endian), found '" + t + "'");
  }
  header.info.little_endian = scale < 0;
  header.data_offset = pos + 1;  // exactly one whitespace character ends the header
  return header;
}

std::string ReadHead(std::ifstream& in, const fs::path& path) {
  std::string head(kMaxHeaderBytes, '\0');
  in.read(head.data(), head.size());
  head.resize(static_cast<size_t>(in.gcount()));
  return head;
}

std::ifstream OpenForReading(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw IoError(path, fs::exists(path) ? "cannot open for reading" : "no such file");
  return in;
}

uint64_t FileSize(const fs::path& path) {
  std::error_code ec;
  const uint64_t size = fs::file_size(path, ec);
  if (ec) throw IoError(path, "cannot get the file size: " + ec.message());
  return size;
}

void CheckDataSize(const Header& header, uint64_t file_size, const fs::path& path) {
  const uint64_t expected = static_cast<uint64_t>(header.info.width) * header.info.height *
                            header.info.channels * sizeof(float);
  const uint64_t available = file_size - std::min<uint64_t>(file_size, header.data_offset);
  if (available < expected) {
    throw FormatError::AtOffset(path,
                                static_cast<long long>(header.data_offset),
                                "truncated PFM data: " + std::to_string(header.info.width) + "x" +
                                    std::to_string(header.info.height) + "x" +
                                    std::to_string(header.info.channels) + " floats need " +
                                    std::to_string(expected) + " bytes, file has " +
                                    std::to_string(available));
  }
  if (available > expected) {
    throw FormatError::AtOffset(path,
                                static_cast<long long>(header.data_offset + expected),
                                std::to_string(available - expected) +
                                    " unexpected bytes after the PFM data (wrong size?)");
  }
}

}  // namespace

PfmInfo ReadPfmInfo(const fs::path& path) {
  std::ifstream in = OpenForReading(path);
  const Header header = ParseHeader(ReadHead(in, path), path);
  CheckDataSize(header, FileSize(path), path);
  return header.info;
}

cv::Mat ReadPfm(const fs::path& path) {
  std::ifstream in = OpenForReading(path);
  const Header header = ParseHeader(ReadHead(in, path), path);
  CheckDataSize(header, FileSize(path), path);
  const PfmInfo& info = header.info;
  cv::Mat image(info.height, info.width, info.channels == 1 ? CV_32FC1 : CV_32FC3);
  const size_t row_bytes = static_cast<size_t>(info.width) * info.channels * sizeof(float);
  in.clear();
  in.seekg(static_cast<std::streamoff>(header.data_offset));
  // Rows are stored bottom to top.
  for (int r = info.height - 1; r >= 0; --r) {
    in.read(reinterpret_cast<char*>(image.ptr<float>(r)), static_cast<std::streamsize>(row_bytes));
    if (static_cast<size_t>(in.gcount()) != row_bytes) {
      throw FormatError::AtOffset(
          path, static_cast<long long>(header.data_offset), "truncated PFM data");
    }
  }
  if (info.little_endian != HostIsLittleEndian()) {
    auto* bytes = image.ptr<uint8_t>(0);
    const size_t n = image.total() * image.elemSize();
    for (size_t i = 0; i + 3 < n; i += 4) {
      std::swap(bytes[i], bytes[i + 3]);
      std::swap(bytes[i + 1], bytes[i + 2]);
    }
  }
  return image;
}

void WritePfm(const fs::path& path, const cv::Mat& image, bool little_endian) {
  if (image.type() != CV_32FC1 && image.type() != CV_32FC3) {
    throw InvalidArgument("WritePfm(" + path.string() + "): expected CV_32FC1 or CV_32FC3, got " +
                          cv::typeToString(image.type()));
  }
  if (image.empty() || image.dims != 2) {
    throw InvalidArgument("WritePfm(" + path.string() + "): empty or non-2D image");
  }
  const int channels = image.channels();
  const std::string header = std::string(channels == 1 ? "Pf" : "PF") + "\n" +
                             std::to_string(image.cols) + " " + std::to_string(image.rows) + "\n" +
                             (little_endian ? "-1.000000" : "1.000000") + "\n";
  const bool swap = little_endian != HostIsLittleEndian();
  const size_t row_bytes = static_cast<size_t>(image.cols) * channels * sizeof(float);
  WriteStreamAtomically(path, [&](std::ostream& out) {
    out.write(header.data(), static_cast<std::streamsize>(header.size()));
    std::vector<uint8_t> row(row_bytes);
    for (int r = image.rows - 1; r >= 0; --r) {
      std::memcpy(row.data(), image.ptr<uint8_t>(r), row_bytes);
      if (swap) {
        for (size_t i = 0; i + 3 < row_bytes; i += 4) {
          std::swap(row[i], row[i + 3]);
          std::swap(row[i + 1], row[i + 2]);
        }
      }
      out.write(reinterpret_cast<const char*>(row.data()), static_cast<std::streamsize>(row_bytes));
    }
  });
}

}  // namespace m3vs::io
