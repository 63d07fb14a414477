// InspectPath on small hand-built scan and training folders, with injected problems.
#include "m3vs/io/layout_check.h"

#include <opencv2/core.hpp>

#include <fstream>
#include <string>

#include "m3vs/io/image.h"
#include "m3vs/io/layout.h"
#include "m3vs/io/mvsnet_cam.h"
#include "m3vs/io/pfm.h"

#include "tests/testing.h"

namespace m3vs::io {
namespace {

namespace fs = std::filesystem;

MvsCamera TestCamera(double fx, double cx, double cy) {
  MvsCamera cam;
  cam.K << fx, 0, cx, 0, fx, cy, 0, 0, 1;
  cam.cam_from_world(0, 3) = 1.5;
  cam.depth_min = 425.0;
  cam.depth_interval = 2.5;
  return cam;
}

// scan/{images,cams,pair.txt} with `views` 16x12 PNG views; view v's sources are the others.
void MakeScan(const fs::path& root, int views) {
  const ScanLayout scan{root};
  PairFile pairs;
  for (int v = 0; v < views; ++v) {
    WriteImage(root / "images" / (std::string(7, '0') + std::to_string(v) + ".png"),
               cv::Mat(12, 16, CV_8UC3, cv::Scalar(v, 2 * v, 3 * v)));
    WriteMvsCamera(scan.CameraPath(v), TestCamera(20, 8, 6));
    ViewPair pair{v, {}};
    for (int s = 0; s < views; ++s) {
      if (s != v) pair.sources.emplace_back(s, 100.0 - s);
    }
    pairs.views.push_back(pair);
  }
  WritePairFile(scan.PairPath(), pairs);
}

bool HasProblem(const InspectReport& report, Severity severity, const std::string& text) {
  for (const InspectProblem& p : report.problems) {
    if (p.severity == severity && p.message.find(text) != std::string::npos) return true;
  }
  return false;
}

TEST(InspectTest, CleanScanIsUsableWithSummary) {
  const fs::path dir = testing::CreateTestDir();
  MakeScan(dir / "scan4", 3);
  const InspectReport report = InspectPath(dir / "scan4");
  EXPECT_EQ(report.layout, LayoutKind::kScan);
  EXPECT_TRUE(report.usable) << report.ToString();
  EXPECT_EQ(report.Count(Severity::kError), 0);
  EXPECT_EQ(report.Count(Severity::kWarning), 0) << report.ToString();
  EXPECT_EQ(report.scans, std::vector<std::string>{"scan4"});
  EXPECT_EQ(report.views, 3);
  EXPECT_EQ(report.images, 3);
  EXPECT_EQ(report.image_width, 16);
  EXPECT_EQ(report.image_height, 12);
  EXPECT_EQ(report.depth.cameras, 3);
  EXPECT_EQ(report.depth.min_depth_min, 425.0);
  EXPECT_EQ(report.depth.max_interval, 2.5);
  EXPECT_EQ(report.pairs.views, 3);
  EXPECT_EQ(report.pairs.min_sources, 2);
  EXPECT_EQ(report.pairs.max_sources, 2);
  EXPECT_DOUBLE_EQ(report.pairs.mean_sources, 2.0);
  const std::string text = report.ToString();
  EXPECT_NE(text.find("layout:      scan"), std::string::npos) << text;
  EXPECT_NE(text.find("16x12"), std::string::npos) << text;
  EXPECT_NE(text.find("usable:      yes"), std::string::npos) << text;
  // A trailing slash names the same scan.
  EXPECT_EQ(InspectPath((dir / "scan4").string() + "/").scans, std::vector<std::string>{"scan4"});
}

TEST(InspectTest, InjectedScanProblemsAreReported) {
  const fs::path dir = testing::CreateTestDir();
  const fs::path root = dir / "scan1";
  MakeScan(root, 5);
  const ScanLayout scan{root};
  fs::remove(scan.ImagePath(1));                                           // view without image
  WriteImage(scan.ImagePath(2), cv::Mat(10, 16, CV_8UC3, cv::Scalar(0)));  // different size
  MvsCamera empty_range = TestCamera(20, 8, 6);
  empty_range.depth_interval = 0.0;
  WriteMvsCamera(scan.CameraPath(3), empty_range);
  MvsCamera inverted = TestCamera(20, 8, 6);
  inverted.depth_num = 192;
  inverted.depth_max = 400.0;
  WriteMvsCamera(scan.CameraPath(4), inverted);
  std::ofstream(scan.CameraPath(0)) << "extrinsic\n1 0 0\n";  // does not parse
  // View 0 gets no sources, view 4 lists a source view (7) that does not exist.
  PairFile pairs = ReadPairFile(scan.PairPath());
  pairs.views[0].sources.clear();
  pairs.views[4].sources.emplace_back(7, 1.0);
  WritePairFile(scan.PairPath(), pairs);

  const InspectReport report = InspectPath(root);
  const std::string text = report.ToString();
  EXPECT_FALSE(report.usable) << text;
  EXPECT_TRUE(HasProblem(report, Severity::kError, "pair.txt view 1 has no image")) << text;
  EXPECT_TRUE(HasProblem(report, Severity::kError, "differs from 16x12")) << text;
  EXPECT_TRUE(HasProblem(report, Severity::kError, "depth_interval <= 0")) << text;
  EXPECT_TRUE(HasProblem(report, Severity::kError, "depth_max <= depth_min")) << text;
  EXPECT_TRUE(
      HasProblem(report, Severity::kError, "camera does not parse: line 2: expected 29, 30 or 31"))
      << text;
  EXPECT_TRUE(HasProblem(report, Severity::kError, "source view 7 of view 4 has no image")) << text;
  EXPECT_TRUE(HasProblem(report, Severity::kError, "view 7 has no camera")) << text;
  EXPECT_TRUE(HasProblem(report, Severity::kWarning, "1 views have no source views")) << text;
  EXPECT_EQ(report.pairs.min_sources, 0);
  EXPECT_EQ(report.pairs.max_sources, 5);
  EXPECT_DOUBLE_EQ(report.pairs.mean_sources, (0 + 4 + 4 + 4 + 5) / 5.0);
  EXPECT_EQ(report.depth.cameras, 4);  // the broken one is not counted
  // Every problem is printed.
  for (const InspectProblem& p : report.problems) {
    EXPECT_NE(text.find(p.message), std::string::npos) << p.message;
  }
}

TEST(InspectTest, MissingPairAndUnknownLayoutsAreUnusable) {
  const fs::path dir = testing::CreateTestDir();
  MakeScan(dir / "scan1", 2);
  std::ofstream(dir / "scan1" / "pair.txt") << "2\n0\n1 1 3.0\n";  // truncated
  InspectReport report = InspectPath(dir / "scan1");
  EXPECT_FALSE(report.usable);
  EXPECT_TRUE(HasProblem(report, Severity::kError, "pair.txt does not parse")) << report.ToString();

  fs::create_directories(dir / "nothing");
  report = InspectPath(dir / "nothing");
  EXPECT_EQ(report.layout, LayoutKind::kUnknown);
  EXPECT_FALSE(report.usable);
  EXPECT_TRUE(HasProblem(report, Severity::kError, "not a recognised layout"));
  EXPECT_FALSE(InspectPath(dir / "missing").usable);
}

TEST(InspectTest, CollectionOfScans) {
  const fs::path dir = testing::CreateTestDir();
  MakeScan(dir / "scan10", 2);
  MakeScan(dir / "scan9", 3);
  fs::create_directories(dir / "not_a_scan");
  const InspectReport report = InspectPath(dir);
  EXPECT_EQ(report.layout, LayoutKind::kScanCollection);
  EXPECT_TRUE(report.usable) << report.ToString();
  EXPECT_EQ(report.scans, (std::vector<std::string>{"scan9", "scan10"}));
  EXPECT_EQ(report.views, 5);
  EXPECT_EQ(report.pairs.min_sources, 1);
  EXPECT_EQ(report.pairs.max_sources, 2);
  EXPECT_FALSE(report.mixed_resolution);
}

// Training layout: 2 views, 3 lights, 32x24 images, K and depth maps on the 8x6 grid.
void MakeTraining(const fs::path& root) {
  const TrainingLayout layout{root};
  PairFile pairs{{ViewPair{0, {{1, 5.0}}}, ViewPair{1, {{0, 5.0}}}}};
  WritePairFile(layout.PairPath(), pairs);
  for (int v = 0; v < 2; ++v) {
    WriteMvsCamera(layout.CameraPath(v), TestCamera(5, 4, 3));
    for (const char* scan : {"scan1", "scan2"}) {
      for (int light = 0; light < 3; ++light) {
        WriteImage(layout.ImagePath(scan, v, light), cv::Mat(24, 32, CV_8UC3, cv::Scalar(light)));
      }
      WritePfm(layout.DepthPath(scan, v), cv::Mat(6, 8, CV_32FC1, cv::Scalar(500)));
    }
  }
  std::ofstream(layout.ListPath("train")) << "scan1\nscan2\n";
}

TEST(InspectTest, TrainingLayout) {
  const fs::path dir = testing::CreateTestDir();
  MakeTraining(dir);
  InspectReport report = InspectPath(dir);
  EXPECT_EQ(report.layout, LayoutKind::kTraining);
  EXPECT_TRUE(report.usable) << report.ToString();
  EXPECT_EQ(report.Count(Severity::kWarning), 0) << report.ToString();
  EXPECT_EQ(report.scans, (std::vector<std::string>{"scan1", "scan2"}));
  EXPECT_EQ(report.lights, 3);
  EXPECT_EQ(report.images, 12);
  EXPECT_EQ(report.views, 4);
  EXPECT_EQ(report.image_width, 32);

  const TrainingLayout layout{dir};
  fs::remove(layout.ImagePath("scan2", 1, 2));
  WritePfm(layout.DepthPath("scan1", 1), cv::Mat(5, 8, CV_32FC1, cv::Scalar(500)));
  std::ofstream(layout.ListPath("val")) << "scan3\n";
  report = InspectPath(dir);
  const std::string text = report.ToString();
  EXPECT_FALSE(report.usable) << text;
  EXPECT_TRUE(
      HasProblem(report, Severity::kError, "1 images missing in scan2: rect_002_2_r5000.png"))
      << text;
  EXPECT_TRUE(HasProblem(report, Severity::kError, "depth map size 8x5 differs from 8x6")) << text;
  EXPECT_TRUE(HasProblem(report, Severity::kError, "scans in val.txt without a Rectified folder"))
      << text;
  EXPECT_EQ(report.images, 11);
}

}  // namespace
}  // namespace m3vs::io
