// The data-folder inspector behind InspectPath (layout_check.h), internal to io: its scan
// checks are in layout_check.cc, its training-layout checks in layout_check_training.cc.
#pragma once

#include <opencv2/core/types.hpp>

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "m3vs/io/layout.h"
#include "m3vs/io/layout_check.h"
#include "m3vs/io/mvsnet_cam.h"
#include "m3vs/util/errors.h"

namespace m3vs::io::inspect {

namespace fs = std::filesystem;

constexpr int kMaxLights = 7;
constexpr size_t kMaxExamples = 5;

// A regular file (no exception for unreadable paths).
bool Exists(const fs::path& path);
// The error's message without its leading path (the problem line already names the file):
// "path:12: msg" -> "line 12: msg", "path (byte 40): msg" -> "byte 40: msg".
std::string Cause(const Error& error, const fs::path& path);
std::string SizeString(const cv::Size& size);  // "WxH"

// Many files with the same problem become one line: "N files missing: a, b, c, ...".
struct Aggregate {
  Severity severity;
  std::string what;
  int64_t count = 0;
  fs::path first;
  std::vector<std::string> examples;

  void Add(const fs::path& path) {
    if (count++ == 0) first = path;
    if (examples.size() < kMaxExamples) examples.push_back(path.filename().string());
  }
};

class Inspector {
 public:
  Inspector(const InspectOptions& options, InspectReport* report)
      : options_(options), report_(*report) {}

  void Problem(Severity severity, const fs::path& path, const std::string& message);
  void Flush(const Aggregate& a);
  std::optional<PairFile> ReadPair(const fs::path& path);
  void AddPairStats(const PairFile& pairs, const fs::path& path);
  // Parses and checks one camera. `image_size` is the size K should fit, scaled by `k_scale`
  // (the training layout's K is for the 1/4 grid).
  std::optional<MvsCamera> ReadCamera(const fs::path& path);
  void CheckPrincipalPoint(const MvsCamera& cam, const cv::Size& grid, const fs::path& path);
  // Reads an image size, reporting a problem (and returning nullopt) when it cannot be read.
  std::optional<cv::Size> ImageSize(const fs::path& path);
  void CountImage(const cv::Size& size);
  void CheckGroundTruth(const ScanLayout& scan, const PairFile& pairs, const cv::Size& image);
  void InspectScan(const fs::path& root, const std::string& name);
  void InspectTraining(const fs::path& root);
  void CheckLists(const TrainingLayout& layout);

 private:
  const InspectOptions& options_;
  InspectReport& report_;
};

}  // namespace m3vs::io::inspect
