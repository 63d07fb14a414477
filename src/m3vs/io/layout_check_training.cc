// The training-layout checks of the inspector (layout_inspector.h): Cameras/, Rectified/,
// Depths/ and the split lists of an MVSNet dtu_training folder.
#include <opencv2/core/types.hpp>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <map>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "m3vs/io/image.h"
#include "m3vs/io/layout_inspector.h"
#include "m3vs/io/mvsnet_cam.h"
#include "m3vs/io/pfm.h"
#include "m3vs/util/errors.h"

namespace m3vs::io::inspect {

void Inspector::InspectTraining(const fs::path& root) {
  const TrainingLayout layout{root};
  const std::optional<PairFile> pairs = ReadPair(layout.PairPath());
  std::vector<int> views;
  if (pairs) {
    AddPairStats(*pairs, layout.PairPath());
    for (const ViewPair& v : pairs->views) views.push_back(v.ref_id);
  }
  std::vector<MvsCamera> cams(views.size());
  Aggregate missing_cams{Severity::kError, "cameras missing in Cameras/train"};
  std::vector<bool> cam_ok(views.size(), false);
  for (size_t i = 0; i < views.size(); ++i) {
    const fs::path path = layout.CameraPath(views[i]);
    if (!Exists(path)) {
      missing_cams.Add(path);
      continue;
    }
    if (auto cam = ReadCamera(path)) {
      cams[i] = *cam;
      cam_ok[i] = true;
    }
  }
  Flush(missing_cams);

  report_.scans = ListTrainingScans(layout);
  if (report_.scans.empty()) {
    Problem(Severity::kError, root / "Rectified", "no Rectified/<scan>_train folders");
  }
  report_.views = static_cast<int64_t>(views.size() * report_.scans.size());
  // The lights are those present for the first scan's first view.
  std::vector<int> lights;
  if (!report_.scans.empty() && !views.empty()) {
    for (int l = 0; l < kMaxLights; ++l) {
      if (Exists(layout.ImagePath(report_.scans[0], views[0], l))) lights.push_back(l);
    }
    if (lights.empty()) {
      Problem(Severity::kError,
              layout.ImagePath(report_.scans[0], views[0], 0),
              "no image for the first view in any light 0..6");
    }
  }
  report_.lights = static_cast<int64_t>(lights.size());
  const bool have_depths = fs::is_directory(root / "Depths");
  if (!have_depths) {
    Problem(Severity::kInfo,
            root / "Depths",
            "no Depths/ folder: no ground-truth depth (unsupervised training only)");
  }
  std::optional<cv::Size> depth_size;
  for (const std::string& scan : report_.scans) {
    Aggregate missing_images{Severity::kError, "images missing in " + scan};
    Aggregate missing_depths{Severity::kWarning, "ground-truth depth maps missing in " + scan};
    for (int view : views) {
      for (int light : lights) {
        const fs::path path = layout.ImagePath(scan, view, light);
        if (!Exists(path)) {
          missing_images.Add(path);
          continue;
        }
        ++report_.images;
        if (!options_.check_all_image_sizes && report_.image_width > 0) continue;
        const std::optional<cv::Size> size = ImageSize(path);
        if (!size) continue;
        if (report_.image_width == 0) {
          CountImage(*size);
        } else if (size->width != report_.image_width || size->height != report_.image_height) {
          Problem(Severity::kError,
                  path,
                  "image size " + SizeString(*size) + " differs from " +
                      SizeString({report_.image_width, report_.image_height}));
        }
      }
      if (!have_depths || !options_.check_ground_truth) continue;
      const fs::path depth = layout.DepthPath(scan, view);
      if (!Exists(depth)) {
        missing_depths.Add(depth);
        continue;
      }
      try {
        const PfmInfo info = ReadPfmInfo(depth);
        const cv::Size size(info.width, info.height);
        if (!depth_size) {
          depth_size = size;
        } else if (size != *depth_size) {
          Problem(
              Severity::kError,
              depth,
              "depth map size " + SizeString(size) + " differs from " + SizeString(*depth_size));
        }
      } catch (const Error& e) {
        Problem(
            Severity::kError, depth, std::string("depth map does not parse: ") + Cause(e, depth));
      }
    }
    Flush(missing_images);
    Flush(missing_depths);
  }
  // Cameras/train K is for the 1/4 grid of the images (160x128 for 640x512).
  if (report_.image_width > 0) {
    const cv::Size grid(report_.image_width / 4, report_.image_height / 4);
    for (size_t i = 0; i < views.size(); ++i) {
      if (cam_ok[i]) CheckPrincipalPoint(cams[i], grid, layout.CameraPath(views[i]));
    }
    if (depth_size && *depth_size != grid) {
      Problem(Severity::kWarning,
              root / "Depths",
              "depth maps are " + SizeString(*depth_size) + ", expected " + SizeString(grid) +
                  " (1/4 of the images)");
    }
  }
  CheckLists(layout);
}

void Inspector::CheckLists(const TrainingLayout& layout) {
  const std::set<std::string> scans(report_.scans.begin(), report_.scans.end());
  int lists = 0;
  for (const char* split : {"train", "val", "test"}) {
    const fs::path path = layout.ListPath(split);
    if (!Exists(path)) continue;
    ++lists;
    std::ifstream in(path);
    std::string name;
    Aggregate unknown{Severity::kError,
                      std::string("scans in ") + split + ".txt without a Rectified folder"};
    while (in >> name) {
      if (!scans.count(name)) {
        unknown.count++;
        if (unknown.count == 1) unknown.first = path;
        if (unknown.examples.size() < kMaxExamples) unknown.examples.push_back(name);
      }
    }
    if (unknown.count) {
      std::string message = std::to_string(unknown.count) + " " + unknown.what + ": ";
      for (size_t i = 0; i < unknown.examples.size(); ++i) {
        message += (i ? ", " : "") + unknown.examples[i];
      }
      Problem(Severity::kError, path, message);
    }
  }
  if (lists == 0) {
    Problem(Severity::kInfo, layout.root, "no train.txt / val.txt / test.txt split lists");
  }
}

}  // namespace m3vs::io::inspect
