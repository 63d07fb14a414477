#include "m3vs/io/layout.h"

#include <algorithm>
#include <cctype>
#include <cstdio>
#include <tuple>

#include "m3vs/util/errors.h"

namespace m3vs::io {

namespace fs = std::filesystem;

namespace {

std::string Format(const char* pattern, int value) {
  char buffer[64];
  std::snprintf(buffer, sizeof(buffer), pattern, value);
  return buffer;
}

void CheckView(int view) { CheckArg(view >= 0, "view ids are 0-based and >= 0"); }

// Natural order: "scan2" < "scan10".
bool NaturalLess(const std::string& a, const std::string& b) {
  size_t i = 0, j = 0;
  while (i < a.size() && j < b.size()) {
    if (std::isdigit(static_cast<unsigned char>(a[i])) &&
        std::isdigit(static_cast<unsigned char>(b[j]))) {
      size_t i2 = i, j2 = j;
      while (i2 < a.size() && std::isdigit(static_cast<unsigned char>(a[i2]))) ++i2;
      while (j2 < b.size() && std::isdigit(static_cast<unsigned char>(b[j2]))) ++j2;
      std::string na = a.substr(i, i2 - i), nb = b.substr(j, j2 - j);
      na.erase(0, std::min(na.find_first_not_of('0'), na.size()));
      nb.erase(0, std::min(nb.find_first_not_of('0'), nb.size()));
      if (na.size() != nb.size()) return na.size() < nb.size();
      if (na != nb) return na < nb;
      i = i2;
      j = j2;
    } else {
      if (a[i] != b[j]) return a[i] < b[j];
      ++i;
      ++j;
    }
  }
  return a.size() - i < b.size() - j;
}

bool IsScanFolder(const fs::path& path) {
  std::error_code ec;
  return fs::is_directory(path / "cams", ec) && fs::is_regular_file(path / "pair.txt", ec);
}

}  // namespace

fs::path TrainingLayout::PairPath() const { return root / "Cameras" / "pair.txt"; }

fs::path TrainingLayout::CameraPath(int view) const {
  CheckView(view);
  return root / "Cameras" / "train" / Format("%08d_cam.txt", view);
}

fs::path TrainingLayout::ImagePath(const std::string& scan, int view, int light) const {
  CheckView(view);
  CheckArg(light >= 0 && light <= 9, "light index must be in [0, 9] (DTU has 0..6)");
  char name[64];
  std::snprintf(name, sizeof(name), "rect_%03d_%d_r5000.png", view + 1, light);  // 1-based view
  return root / "Rectified" / (scan + "_train") / name;
}

fs::path TrainingLayout::DepthPath(const std::string& scan, int view) const {
  CheckView(view);
  return root / "Depths" / (scan + "_train") / Format("depth_map_%04d.pfm", view);
}

fs::path TrainingLayout::DepthMaskPath(const std::string& scan, int view) const {
  CheckView(view);
  return root / "Depths" / (scan + "_train") / Format("depth_visual_%04d.png", view);
}

fs::path TrainingLayout::ListPath(const std::string& split) const {
  CheckArg(split == "train" || split == "val" || split == "test",
           "split must be train, val or test, got '" + split + "'");
  return root / (split + ".txt");
}

fs::path ScanLayout::PairPath() const { return root / "pair.txt"; }

fs::path ScanLayout::CameraPath(int view) const {
  CheckView(view);
  return root / "cams" / Format("%08d_cam.txt", view);
}

fs::path ScanLayout::ImagePath(int view) const {
  CheckView(view);
  const fs::path jpg = root / "images" / Format("%08d.jpg", view);
  std::error_code ec;
  if (!fs::exists(jpg, ec)) {
    fs::path png = jpg;
    png.replace_extension(".png");
    if (fs::exists(png, ec)) return png;
  }
  return jpg;
}

fs::path ScanLayout::GtDepthPath(int view) const {
  CheckView(view);
  return root / "depth_gt" / Format("%08d.pfm", view);
}

fs::path ScanLayout::GtPointsPath() const { return root / "gt" / "points.ply"; }
fs::path ScanLayout::ObsMaskPath() const { return root / "gt" / "ObsMask.mat"; }
fs::path ScanLayout::PlanePath() const { return root / "gt" / "Plane.mat"; }

LayoutKind DetectLayout(const fs::path& path) {
  std::error_code ec;
  if (!fs::is_directory(path, ec)) return LayoutKind::kUnknown;
  if (fs::is_directory(path / "Cameras", ec) && fs::is_directory(path / "Rectified", ec)) {
    return LayoutKind::kTraining;
  }
  if (IsScanFolder(path)) return LayoutKind::kScan;
  if (!ListScanFolders(path).empty()) return LayoutKind::kScanCollection;
  return LayoutKind::kUnknown;
}

std::string ToString(LayoutKind kind) {
  switch (kind) {
    case LayoutKind::kTraining:
      return "training";
    case LayoutKind::kScan:
      return "scan";
    case LayoutKind::kScanCollection:
      return "scan collection";
    case LayoutKind::kUnknown:
      return "unknown";
  }
  return "unknown";
}

std::vector<fs::path> ListScanFolders(const fs::path& collection) {
  std::vector<fs::path> scans;
  std::error_code ec;
  for (fs::directory_iterator it(collection, ec), end; !ec && it != end; it.increment(ec)) {
    if (it->is_directory(ec) && IsScanFolder(it->path())) scans.push_back(it->path());
  }
  std::sort(scans.begin(), scans.end(), [](const fs::path& a, const fs::path& b) {
    return NaturalLess(a.filename().string(), b.filename().string());
  });
  return scans;
}

std::vector<std::string> ListTrainingScans(const TrainingLayout& layout) {
  std::vector<std::string> scans;
  std::error_code ec;
  const std::string suffix = "_train";
  for (fs::directory_iterator it(layout.root / "Rectified", ec), end; !ec && it != end;
       it.increment(ec)) {
    const std::string name = it->path().filename().string();
    if (it->is_directory(ec) && name.size() > suffix.size() &&
        name.compare(name.size() - suffix.size(), suffix.size(), suffix) == 0) {
      scans.push_back(name.substr(0, name.size() - suffix.size()));
    }
  }
  std::sort(scans.begin(), scans.end(), NaturalLess);
  return scans;
}

std::string ViewFileStem(int view) { return Format("%08d", view); }

fs::path DepthsLayout::DepthDir() const { return root / "depth_est"; }
fs::path DepthsLayout::ConfidenceDir() const { return root / "confidence"; }
fs::path DepthsLayout::NormalDir() const { return root / "normal"; }
fs::path DepthsLayout::CameraDir() const { return root / "cams"; }
fs::path DepthsLayout::PreviewDir() const { return root / "preview"; }

fs::path DepthsLayout::DepthPath(int view) const {
  CheckView(view);
  return DepthDir() / (ViewFileStem(view) + ".pfm");
}

fs::path DepthsLayout::ConfidencePath(int view) const {
  CheckView(view);
  return ConfidenceDir() / (ViewFileStem(view) + ".pfm");
}

fs::path DepthsLayout::NormalPath(int view) const {
  CheckView(view);
  return NormalDir() / (ViewFileStem(view) + ".pfm");
}

fs::path DepthsLayout::CameraPath(int view) const {
  CheckView(view);
  return CameraDir() / (ViewFileStem(view) + "_cam.txt");
}

fs::path DepthsLayout::DepthPreviewPath(int view) const {
  CheckView(view);
  return PreviewDir() / (ViewFileStem(view) + "_depth.png");
}

fs::path DepthsLayout::ConfidencePreviewPath(int view) const {
  CheckView(view);
  return PreviewDir() / (ViewFileStem(view) + "_confidence.png");
}

fs::path DepthsLayout::CloudPreviewPath() const { return PreviewDir() / "cloud.png"; }

std::vector<int> DepthsLayout::ListViews() const {
  std::vector<int> views;
  std::error_code ec;
  for (fs::directory_iterator it(DepthDir(), ec), end; !ec && it != end; it.increment(ec)) {
    const std::string name = it->path().filename().string();
    if (name.size() != 12 || name.compare(8, 4, ".pfm") != 0) continue;
    if (!std::all_of(name.begin(), name.begin() + 8, [](char c) {
          return std::isdigit(static_cast<unsigned char>(c)) != 0;
        }))
      continue;
    views.push_back(std::stoi(name.substr(0, 8)));
  }
  std::sort(views.begin(), views.end());
  return views;
}

}  // namespace m3vs::io
