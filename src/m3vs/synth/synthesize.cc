#include "m3vs/synth/synthesize.h"

#include <opencv2/core.hpp>

#include <algorithm>
#include <cmath>
#include <ostream>
#include <sstream>

#include "m3vs/io/image.h"
#include "m3vs/io/layout.h"
#include "m3vs/io/mat_file.h"
#include "m3vs/io/mvsnet_cam.h"
#include "m3vs/io/pfm.h"
#include "m3vs/io/ply.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"
#include "m3vs/util/logging.h"
#include "m3vs/util/progress.h"
#include "m3vs/util/system.h"

namespace m3vs::synth {
namespace fs = std::filesystem;
namespace {

const char* LayoutName(SynthLayout layout) {
  switch (layout) {
    case SynthLayout::kScan:
      return "scan";
    case SynthLayout::kTraining:
      return "training";
    case SynthLayout::kBoth:
      return "both";
  }
  return "?";
}

void WriteText(const fs::path& path, const std::string& text) {
  WriteStreamAtomically(path, [&](std::ostream& out) { out << text; });
}

// The DTU depth line of every cam.txt: depth_min and depth_interval (2 numbers).
io::MvsCamera WithDepthLine(io::MvsCamera camera, const SynthOptions& options) {
  camera.depth_min = options.depth_min;
  camera.depth_interval = options.depth_interval;
  return camera;
}

// The training depth maps: 1/4 of the training images.
cv::Size TrainingDepthSize(const SynthOptions& options) {
  return {options.train_width / 4, options.train_height / 4};
}

double ValidFraction(const cv::Mat& depth) {
  return static_cast<double>(cv::countNonZero(depth)) / static_cast<double>(depth.total());
}

// The GT point cloud, ObsMask, Plane and a scene description of one scan-layout scan.
void WriteScanGroundTruth(const SynthOptions& options,
                          const Scene& scene,
                          const std::vector<io::MvsCamera>& cameras,
                          const io::ScanLayout& layout,
                          SynthScanSummary* summary) {
  double area = 0;
  for (const Primitive& p : scene.primitives) area += p.Area();
  double spacing = options.gt_spacing;
  if (area / (spacing * spacing) > static_cast<double>(options.max_gt_points)) {
    spacing = std::sqrt(area / static_cast<double>(options.max_gt_points));
    LogWarning(summary->name + ": GT point spacing raised from " +
               std::to_string(options.gt_spacing) + " to " + std::to_string(spacing) +
               " mm to stay within max_gt_points");
  }
  const std::vector<SurfaceSample> samples = KeepVisible(scene,
                                                         cameras,
                                                         options.ScanImageSize(),
                                                         SampleObjectSurfaces(scene, spacing),
                                                         options.threads);
  CheckArg(!samples.empty(), summary->name + ": no object surface is visible in any camera");
  io::PointCloud cloud;
  cloud.points.reserve(samples.size());
  for (const SurfaceSample& s : samples) cloud.points.push_back(s.point.cast<float>());
  io::WritePly(layout.GtPointsPath(), cloud);
  io::WriteObsMask(layout.ObsMaskPath(), MakeObsMask(cloud.points, options.obs_mask));
  io::WritePlane(layout.PlanePath(), GroundPlane(scene));
  WriteText(layout.GtPointsPath().parent_path() / "scene.txt",
            "seed " + std::to_string(options.seed) + " " + summary->name + "\n" + scene.ToString());
  summary->num_gt_points = static_cast<int64_t>(cloud.size());
  summary->gt_spacing = spacing;
}

void WriteScan(const SynthOptions& options,
               const Scene& scene,
               const std::vector<io::MvsCamera>& cameras,
               const std::vector<LightingCondition>& lights,
               const Eigen::MatrixXd& scores,
               const fs::path& root,
               SynthScanSummary* summary) {
  const io::ScanLayout layout{root};
  RenderOptions render = options.render;
  render.threads = options.threads;
  const std::vector<LightingCondition> light = {lights[options.scan_light]};
  ProgressBar bar(summary->name + " (scan layout)",
                  static_cast<int64_t>(cameras.size()),
                  "view",
                  options.progress);
  double valid = 0;
  for (size_t v = 0; v < cameras.size(); ++v) {
    const int view = static_cast<int>(v);
    const std::vector<cv::Mat> images =
        RenderImages(scene, cameras[v], options.ScanImageSize(), light, render);
    io::WriteImage(root / "images" / cv::format("%08d.jpg", view), images[0], options.jpeg_quality);
    io::WriteMvsCamera(layout.CameraPath(view), cameras[v]);
    if (options.write_depth_gt) {
      const DepthRender depth = RenderDepth(
          scene, cameras[v], options.ScanImageSize(), options.ValidDepthRange(), options.threads);
      io::WritePfm(layout.GtDepthPath(view), depth.depth);
      valid += ValidFraction(depth.depth);
    }
    bar.Tick();
  }
  io::WritePairFile(layout.PairPath(), MakePairFile(scores));
  WriteScanGroundTruth(options, scene, cameras, layout, summary);
  bar.Finish(std::to_string(summary->num_gt_points) + " GT points");
  if (options.write_depth_gt) summary->valid_depth_fraction = valid / cameras.size();
}

void WriteTrainingScan(const SynthOptions& options,
                       const Scene& scene,
                       const std::vector<io::MvsCamera>& image_cameras,
                       const std::vector<LightingCondition>& lights,
                       const io::TrainingLayout& layout,
                       SynthScanSummary* summary) {
  RenderOptions render = options.render;
  render.threads = options.threads;
  ProgressBar bar(summary->name + " (training layout)",
                  static_cast<int64_t>(image_cameras.size()),
                  "view",
                  options.progress);
  double valid = 0;
  for (size_t v = 0; v < image_cameras.size(); ++v) {
    const int view = static_cast<int>(v);
    const io::MvsCamera& cam = image_cameras[v];
    const std::vector<cv::Mat> images =
        RenderImages(scene, cam, options.TrainingImageSize(), lights, render);
    for (int light = 0; light < static_cast<int>(images.size()); ++light) {
      io::WriteImage(layout.ImagePath(summary->name, view, light), images[light]);
    }
    const DepthRender depth = RenderDepth(scene,
                                          cam.Scaled(0.25, 0.25),
                                          TrainingDepthSize(options),
                                          options.ValidDepthRange(),
                                          options.threads);
    io::WritePfm(layout.DepthPath(summary->name, view), depth.depth);
    cv::Mat mask = cv::Mat::zeros(depth.depth.size(), CV_8UC1);
    mask.setTo(255, depth.depth > 0);
    io::WriteImage(layout.DepthMaskPath(summary->name, view), mask);
    valid += ValidFraction(depth.depth);
    bar.Tick();
  }
  bar.Finish();
  if (summary->valid_depth_fraction == 0) {
    summary->valid_depth_fraction = valid / image_cameras.size();
  }
}

void WriteTrainingCommon(const SynthOptions& options,
                         const std::vector<io::MvsCamera>& image_cameras,
                         const Eigen::MatrixXd& scores,
                         const io::TrainingLayout& layout) {
  for (size_t v = 0; v < image_cameras.size(); ++v) {
    const int view = static_cast<int>(v);
    const io::MvsCamera& cam = image_cameras[v];
    io::WriteMvsCamera(layout.CameraPath(view), cam.Scaled(0.25, 0.25));
    io::MvsCamera full = cam;
    full.K = DtuIntrinsics(kDtuWidth, kDtuHeight);
    io::WriteMvsCamera(layout.PairPath().parent_path() / cv::format("%08d_cam.txt", view), full);
  }
  io::WritePairFile(layout.PairPath(), MakePairFile(scores));
  std::vector<std::string> train, val, test;
  options.Splits(&train, &val, &test);
  auto write_list = [&](const std::string& split, const std::vector<std::string>& names) {
    std::string text;
    for (const std::string& n : names) text += n + "\n";
    WriteText(layout.ListPath(split), text);
  };
  write_list("train", train);
  write_list("val", val);
  write_list("test", test);
}

}  // namespace

void SynthOptions::Check() const {
  CheckArg(num_scans >= 1 && num_scans <= 1000, "synth: --scans must be in [1, 1000]");
  CheckArg(first_scan >= 0, "synth: first scan number must be >= 0");
  CheckArg(width >= 8 && height >= 8 && width <= 8000 && height <= 8000,
           "synth: width/height must be in [8, 8000]");
  CheckArg(train_width % 4 == 0 && train_height % 4 == 0 && train_width >= 16 &&
               train_height >= 16 && train_width <= kDtuWidth / 2 && train_height <= kDtuHeight / 2,
           "synth: training size must be multiples of 4 in [16, 800] x [16, 600]");
  CheckArg(scan_light >= 0 && scan_light < kNumLightConditions, "synth: scan_light in [0, 6]");
  CheckArg(jpeg_quality >= 1 && jpeg_quality <= 100, "synth: jpeg quality in [1, 100]");
  CheckArg(gt_spacing >= 0.01 && gt_spacing <= 50, "synth: gt spacing in [0.01, 50] mm");
  CheckArg(max_gt_points >= 1000, "synth: max_gt_points must be >= 1000");
  CheckArg(score_spacing >= 0.5 && score_spacing <= 50, "synth: score spacing in [0.5, 50] mm");
  CheckArg(depth_min > 0 && depth_interval > 0 && interval_scale > 0 && depth_num >= 2,
           "synth: depth_min, depth_interval, interval_scale > 0 and depth_num >= 2");
  CheckArg(val_scans >= -1 && test_scans >= -1, "synth: val/test scans must be >= -1");
  std::vector<std::string> train, val, test;
  Splits(&train, &val, &test);
  CheckArg(!train.empty(), "synth: val + test scans leave no training scan");
  scene.Check();
  rig.Check();
  render.Check();
  CheckArg(obs_mask.resolution > 0 && obs_mask.margin >= 0 && obs_mask.dilation >= 0,
           "synth: ObsMask resolution > 0, margin and dilation >= 0");
}

std::string SynthOptions::ToString() const {
  std::ostringstream s;
  s << "layout=" << LayoutName(layout) << " scans=" << num_scans << " first_scan=" << first_scan
    << " seed=" << seed << " size=" << width << "x" << height << " train_size=" << train_width
    << "x" << train_height << " scan_light=" << scan_light << " jpeg_quality=" << jpeg_quality
    << " val_scans=" << val_scans << " test_scans=" << test_scans
    << " depth_gt=" << (write_depth_gt ? "yes" : "no") << " gt_spacing=" << gt_spacing
    << " max_gt_points=" << max_gt_points << " score_spacing=" << score_spacing
    << " depth=" << depth_min << "+k*" << depth_interval << "*" << interval_scale
    << " (D=" << depth_num << ") threads=" << threads << "\n  scene: " << scene.ToString()
    << "\n  rig: " << rig.ToString() << "\n  render: " << render.ToString()
    << "\n  obs_mask: res=" << obs_mask.resolution << " margin=" << obs_mask.margin
    << " dilation=" << obs_mask.dilation;
  return s.str();
}

DepthRange SynthOptions::ValidDepthRange() const {
  return {depth_min, depth_min + depth_interval * interval_scale * (depth_num - 1)};
}

std::vector<std::string> SynthOptions::ScanNames() const {
  std::vector<std::string> names;
  for (int i = 0; i < num_scans; ++i) names.push_back("scan" + std::to_string(first_scan + i));
  return names;
}

void SynthOptions::Splits(std::vector<std::string>* train,
                          std::vector<std::string>* val,
                          std::vector<std::string>* test) const {
  const int auto_count = num_scans >= 3 ? std::max(1, num_scans / 5) : 0;
  const int n_val = val_scans >= 0 ? val_scans : auto_count;
  const int n_test = test_scans >= 0 ? test_scans : auto_count;
  const std::vector<std::string> names = ScanNames();
  train->clear();
  val->clear();
  test->clear();
  const int n_train = num_scans - n_val - n_test;
  for (int i = 0; i < num_scans; ++i) {
    if (i < n_train) {
      train->push_back(names[i]);
    } else if (i < n_train + n_val) {
      val->push_back(names[i]);
    } else {
      test->push_back(names[i]);
    }
  }
}

std::vector<io::MvsCamera> ScanCameras(const SynthOptions& options) {
  std::vector<io::MvsCamera> cameras;
  for (const Eigen::Matrix4d& pose : MakeRigPoses(options.rig)) {
    io::MvsCamera c;
    c.K = DtuIntrinsics(options.width, options.height);
    c.cam_from_world = pose;
    cameras.push_back(WithDepthLine(c, options));
  }
  return cameras;
}

std::vector<io::MvsCamera> TrainingImageCameras(const SynthOptions& options) {
  std::vector<io::MvsCamera> cameras;
  for (const Eigen::Matrix4d& pose : MakeRigPoses(options.rig)) {
    cameras.push_back(WithDepthLine(
        TrainingImageCamera(pose, options.train_width, options.train_height), options));
  }
  return cameras;
}

Scene ScanScene(const SynthOptions& options, int scan) {
  return MakeRandomScene(options.seed, scan, options.scene);
}

SynthResult Synthesize(const SynthOptions& options, const fs::path& out) {
  options.Check();
  const Timer timer;
  SynthResult result;
  const bool scan = options.layout != SynthLayout::kTraining;
  const bool training = options.layout != SynthLayout::kScan;
  fs::path scans_root = out;
  if (options.layout == SynthLayout::kBoth) {
    result.training_root = out / "dtu_training";
    scans_root = out / "dtu_testing";
  } else if (training) {
    result.training_root = out;
  }
  const std::vector<io::MvsCamera> scan_cameras = ScanCameras(options);
  const std::vector<io::MvsCamera> train_cameras = TrainingImageCameras(options);
  const std::vector<LightingCondition> lights = MakeLightingConditions(options.seed);
  const io::TrainingLayout train_layout{result.training_root};
  const int n = static_cast<int>(scan_cameras.size());
  Eigen::MatrixXd train_scores = Eigen::MatrixXd::Zero(n, n);
  const std::vector<std::string> names = options.ScanNames();
  for (int i = 0; i < options.num_scans; ++i) {
    const Scene scene = ScanScene(options, options.first_scan + i);
    SynthScanSummary summary;
    summary.name = names[i];
    for (const Primitive& p : scene.primitives) summary.num_objects += p.IsObject();
    // View selection over coarse GT surface samples, seen through the full-frame cameras.
    const Eigen::MatrixXd scores =
        ViewSelectionScores(scene,
                            scan_cameras,
                            options.ScanImageSize(),
                            SampleObjectSurfaces(scene, options.score_spacing),
                            options.threads);
    if (scan) {
      const fs::path root = scans_root / names[i];
      WriteScan(options, scene, scan_cameras, lights, scores, root, &summary);
      result.scan_roots.push_back(root);
    }
    if (training) {
      WriteTrainingScan(options, scene, train_cameras, lights, train_layout, &summary);
      train_scores += scores;
    }
    result.scans.push_back(summary);
  }
  if (training) WriteTrainingCommon(options, train_cameras, train_scores, train_layout);
  result.seconds = timer.Seconds();
  return result;
}

SynthLayout ParseSynthLayout(const std::string& name) {
  if (name == "scan") return SynthLayout::kScan;
  if (name == "training") return SynthLayout::kTraining;
  if (name == "both") return SynthLayout::kBoth;
  throw InvalidArgument("unknown layout '" + name + "' (expected scan, training or both)");
}

}  // namespace m3vs::synth
