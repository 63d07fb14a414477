// Round trips for every io format, plus hand-written files in the layouts other tools produce.
#include <opencv2/core.hpp>

#include <cmath>
#include <cstring>
#include <fstream>
#include <random>
#include <string>

#include "m3vs/io/image.h"
#include "m3vs/io/layout.h"
#include "m3vs/io/mat_file.h"
#include "m3vs/io/mvsnet_cam.h"
#include "m3vs/io/pfm.h"
#include "m3vs/io/ply.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"

#include "tests/testing.h"

namespace m3vs::io {
namespace {

namespace fs = std::filesystem;

void WriteText(const fs::path& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary);
  out << text;
}

MvsCamera RandomCamera(std::mt19937& rng) {
  std::uniform_real_distribution<double> u(-3.0, 3.0);
  MvsCamera cam;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 4; ++c) cam.cam_from_world(r, c) = u(rng) / 3.0;  // not exactly short
  }
  cam.K << 2892.33 + u(rng), 0, 823.205 + u(rng), 0, 2883.18, 619.071 + u(rng) * 1e-9, 0, 0, 1;
  cam.depth_min = 425.0 + u(rng);
  cam.depth_interval = 2.5 + u(rng) * 1e-3;
  return cam;
}

void ExpectSameCamera(const MvsCamera& a, const MvsCamera& b) {
  EXPECT_TRUE(a.cam_from_world == b.cam_from_world) << a.cam_from_world << "\n" << b.cam_from_world;
  EXPECT_TRUE(a.K == b.K);
  EXPECT_EQ(a.depth_min, b.depth_min);
  EXPECT_EQ(a.depth_interval, b.depth_interval);
  EXPECT_EQ(a.depth_num, b.depth_num);
  EXPECT_EQ(a.depth_max, b.depth_max);
}

TEST(MvsCameraTest, RoundTripsAllThreeTokenCountsBitExactly) {
  const fs::path dir = testing::CreateTestDir();
  std::mt19937 rng(1);
  for (int tokens : {29, 30, 31}) {
    MvsCamera cam = RandomCamera(rng);
    if (tokens >= 30) cam.depth_num = 192;
    if (tokens >= 31) cam.depth_max = 425.0 + 191 * 2.65;
    const fs::path path = dir / ("cam" + std::to_string(tokens) + ".txt");
    WriteMvsCamera(path, cam);
    const MvsCamera back = ReadMvsCamera(path);
    ExpectSameCamera(cam, back);
    // The MVSNet line layout: E on lines 2-5, K on 8-10, depth on line 12.
    const std::string text = ReadFileToString(path);
    std::vector<std::string> lines;
    size_t start = 0;
    for (size_t i = 0; i < text.size(); ++i) {
      if (text[i] == '\n') {
        lines.push_back(text.substr(start, i - start));
        start = i + 1;
      }
    }
    ASSERT_EQ(lines.size(), 12u);
    EXPECT_EQ(lines[0], "extrinsic");
    EXPECT_EQ(lines[4], "0 0 0 1");
    EXPECT_EQ(lines[5], "");
    EXPECT_EQ(lines[6], "intrinsic");
    EXPECT_EQ(lines[10], "");
  }
}

TEST(MvsCameraTest, ParsesMvsnetFileWithOddWhitespace) {
  const std::string text =
      "extrinsic\n0.970263 0.00747983 0.241939 -191.02\n-0.0147429 0.999493 0.0282234 3.28832\n"
      "-0.241605 -0.0309471 0.969881 22.5401\n0.0 0.0 0.0 1.0\n\r\n\n\nintrinsic\t2892.33 0 "
      "823.205\n"
      "0 2883.18 619.071\n0 0 1\n\n425.0 2.5\n\n";
  const MvsCamera cam = ParseMvsCamera(text, "x_cam.txt");
  EXPECT_DOUBLE_EQ(cam.cam_from_world(0, 3), -191.02);
  EXPECT_DOUBLE_EQ(cam.cam_from_world(2, 0), -0.241605);
  EXPECT_DOUBLE_EQ(cam.K(0, 0), 2892.33);
  EXPECT_DOUBLE_EQ(cam.K(1, 2), 619.071);
  EXPECT_DOUBLE_EQ(cam.depth_min, 425.0);
  EXPECT_DOUBLE_EQ(cam.depth_interval, 2.5);
  EXPECT_FALSE(cam.depth_num.has_value());
  EXPECT_FALSE(cam.depth_max.has_value());
}

TEST(MvsCameraTest, CenterScaleAndCrop) {
  MvsCamera cam;
  // R = rotation by 90 degrees about z, t = (1, 2, 3): C = -R^T t.
  cam.cam_from_world << 0, -1, 0, 1, 1, 0, 0, 2, 0, 0, 1, 3, 0, 0, 0, 1;
  const Eigen::Vector3d c = cam.Center();
  EXPECT_NEAR(c.x(), -2.0, 1e-12);
  EXPECT_NEAR(c.y(), 1.0, 1e-12);
  EXPECT_NEAR(c.z(), -3.0, 1e-12);
  const Eigen::Vector4d back = cam.cam_from_world * Eigen::Vector4d(c.x(), c.y(), c.z(), 1.0);
  EXPECT_NEAR(back.head<3>().norm(), 0.0, 1e-12);

  // The DTU Cameras/train recipe: x0.5, centre crop (80, 44), x0.25.
  cam.K << 2892.33, 0, 823.205, 0, 2883.18, 619.071, 0, 0, 1;
  const MvsCamera train = cam.Scaled(0.5, 0.5).Cropped(80, 44).Scaled(0.25, 0.25);
  EXPECT_NEAR(train.K(0, 0), 361.54125, 1e-9);
  EXPECT_NEAR(train.K(0, 2), 82.900625, 1e-9);
  EXPECT_NEAR(train.K(1, 2), 66.383875, 1e-9);
  EXPECT_EQ(train.K(2, 2), 1.0);
  EXPECT_TRUE(train.cam_from_world == cam.cam_from_world);
}

TEST(PairFileTest, RoundTripsIncludingViewsWithoutSources) {
  const fs::path dir = testing::CreateTestDir();
  PairFile pairs;
  pairs.views.push_back({0, {{10, 2346.41}, {1, 2036.53}, {9, 0.1}}});
  pairs.views.push_back({1, {}});
  pairs.views.push_back({5, {{0, 1e-300}}});
  WritePairFile(dir / "pair.txt", pairs);
  const PairFile back = ReadPairFile(dir / "pair.txt");
  ASSERT_EQ(back.views.size(), 3u);
  for (size_t i = 0; i < 3; ++i) {
    EXPECT_EQ(back.views[i].ref_id, pairs.views[i].ref_id);
    EXPECT_EQ(back.views[i].sources, pairs.views[i].sources);
  }
  EXPECT_EQ(ReadFileToString(dir / "pair.txt"),
            "3\n0\n3 10 2346.41 1 2036.53 9 0.1\n1\n0\n5\n1 0 1e-300\n");
  ASSERT_NE(back.Find(5), nullptr);
  EXPECT_EQ(back.Find(5)->sources[0].first, 0);
  EXPECT_EQ(back.Find(2), nullptr);
  const PairFile empty = ParsePairFile("0\n", "p.txt");
  EXPECT_TRUE(empty.views.empty());
}

cv::Mat RandomFloatImage(int rows, int cols, int type) {
  cv::Mat m(rows, cols, type);
  cv::randu(m, -1000.0, 1000.0);
  return m;
}

bool SameBits(const cv::Mat& a, const cv::Mat& b) {
  if (a.size() != b.size() || a.type() != b.type()) return false;
  for (int r = 0; r < a.rows; ++r) {
    if (std::memcmp(a.ptr(r), b.ptr(r), a.cols * a.elemSize()) != 0) return false;
  }
  return true;
}

TEST(PfmTest, RoundTripsBothChannelCountsAndEndiannesses) {
  const fs::path dir = testing::CreateTestDir();
  cv::theRNG().state = 7;
  for (int type : {CV_32FC1, CV_32FC3}) {
    for (bool little : {true, false}) {
      const cv::Mat image = RandomFloatImage(5, 7, type);
      const fs::path path = dir / ("x" + std::to_string(type) + (little ? "le" : "be") + ".pfm");
      WritePfm(path, image, little);
      EXPECT_TRUE(SameBits(ReadPfm(path), image));
      const PfmInfo info = ReadPfmInfo(path);
      EXPECT_EQ(info.width, 7);
      EXPECT_EQ(info.height, 5);
      EXPECT_EQ(info.channels, type == CV_32FC1 ? 1 : 3);
      EXPECT_EQ(info.little_endian, little);
      const std::string text = ReadFileToString(path);
      const std::string header = std::string(type == CV_32FC1 ? "Pf" : "PF") + "\n7 5\n" +
                                 (little ? "-1.000000\n" : "1.000000\n");
      EXPECT_EQ(text.substr(0, header.size()), header);
    }
  }
}

TEST(PfmTest, StoresRowsBottomToTop) {
  const fs::path dir = testing::CreateTestDir();
  // Hand-written little-endian 2x2 Pf: the first stored row is the image bottom.
  const float data[4] = {3.f, 4.f, 1.f, 2.f};
  std::string file = "Pf\n2 2\n-1.0\n";
  file.append(reinterpret_cast<const char*>(data), sizeof(data));
  WriteText(dir / "a.pfm", file);
  const cv::Mat m = ReadPfm(dir / "a.pfm");
  EXPECT_EQ(m.at<float>(0, 0), 1.f);
  EXPECT_EQ(m.at<float>(0, 1), 2.f);
  EXPECT_EQ(m.at<float>(1, 0), 3.f);
  EXPECT_EQ(m.at<float>(1, 1), 4.f);
  // Big-endian: bytes reversed per float, scale positive.
  std::string be = "Pf\n2 2\n1.0\n";
  for (float f : data) {
    char b[4];
    std::memcpy(b, &f, 4);
    be.append({b[3], b[2], b[1], b[0]});
  }
  WriteText(dir / "b.pfm", be);
  EXPECT_TRUE(SameBits(ReadPfm(dir / "b.pfm"), m));
}

TEST(PlyTest, ReadsAsciiWithExtraElementsAndProperties) {
  const fs::path dir = testing::CreateTestDir();
  WriteText(dir / "a.ply",
            "ply\r\nformat ascii 1.0\ncomment made by hand\nelement camera 1\nproperty float f\n"
            "property list uchar int ids\nelement vertex 2\nproperty double z\nproperty uchar red\n"
            "property float y\nproperty int quality\nproperty uchar green\nproperty float x\n"
            "property uchar blue\nproperty list uchar float extra\nelement face 1\n"
            "property list uchar int vertex_indices\nend_header\n"
            "1.5 3 7 8 9\n"
            "3.25 255 2 -4 128 1 0 2 0.5 0.25\n-1e3 0 -2 7 1 -1 2 0\n3 0 1 2\n");
  const PointCloud cloud = ReadPly(dir / "a.ply");
  ASSERT_EQ(cloud.size(), 2u);
  EXPECT_TRUE(cloud.normals.empty());
  ASSERT_EQ(cloud.colors.size(), 2u);
  EXPECT_EQ(cloud.points[0], Eigen::Vector3f(1.f, 2.f, 3.25f));
  EXPECT_EQ(cloud.points[1], Eigen::Vector3f(-1.f, -2.f, -1000.f));
  EXPECT_EQ(cloud.colors[0], (std::array<uint8_t, 3>{255, 128, 0}));
  EXPECT_EQ(cloud.colors[1], (std::array<uint8_t, 3>{0, 1, 2}));
}

TEST(PlyTest, ReadsBinaryWithMixedTypesAndSkipsOtherElements) {
  const fs::path dir = testing::CreateTestDir();
  std::string file =
      "ply\nformat binary_little_endian 1.0\nelement meta 2\nproperty short s\n"
      "property list uchar ushort l\nelement vertex 1\nproperty uint id\nproperty double x\n"
      "property float y\nproperty float z\nproperty float nx\nproperty float ny\n"
      "property float nz\nproperty float red\nproperty float green\nproperty float blue\n"
      "end_header\n";
  auto put = [&](const auto& v) { file.append(reinterpret_cast<const char*>(&v), sizeof(v)); };
  put(int16_t(-3)), put(uint8_t(2)), put(uint16_t(1)), put(uint16_t(2));
  put(int16_t(4)), put(uint8_t(0));
  put(uint32_t(77)), put(double(0.5)), put(float(-1.5f)), put(float(2.f));
  put(float(0.f)), put(float(0.6f)), put(float(0.8f));
  put(float(1.f)), put(float(0.5f)), put(float(0.f));
  WriteText(dir / "b.ply", file);
  const PointCloud cloud = ReadPly(dir / "b.ply");
  ASSERT_EQ(cloud.size(), 1u);
  EXPECT_EQ(cloud.points[0], Eigen::Vector3f(0.5f, -1.5f, 2.f));
  ASSERT_EQ(cloud.normals.size(), 1u);
  EXPECT_EQ(cloud.normals[0], Eigen::Vector3f(0.f, 0.6f, 0.8f));
  EXPECT_EQ(cloud.colors[0], (std::array<uint8_t, 3>{255, 128, 0}));
}

TEST(PlyTest, BinaryRoundTripWithAndWithoutNormalsAndColors) {
  const fs::path dir = testing::CreateTestDir();
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> u(-100.f, 100.f);
  for (int variant = 0; variant < 4; ++variant) {
    PointCloud cloud;
    const bool normals = variant & 1, colors = variant & 2;
    for (int i = 0; i < 1000; ++i) {
      cloud.points.emplace_back(u(rng), u(rng), u(rng));
      if (normals) cloud.normals.push_back(Eigen::Vector3f(u(rng), u(rng), u(rng)).normalized());
      if (colors) {
        cloud.colors.push_back({uint8_t(rng() % 256), uint8_t(rng() % 256), uint8_t(rng() % 256)});
      }
    }
    const fs::path path = dir / ("c" + std::to_string(variant) + ".ply");
    WritePly(path, cloud);
    const PointCloud back = ReadPly(path);
    EXPECT_EQ(back.points, cloud.points);
    EXPECT_EQ(back.normals, cloud.normals);
    EXPECT_EQ(back.colors, cloud.colors);
    // Packed records: 12 + 12 (normals) + 3 (colours) bytes after the header.
    const std::string text = ReadFileToString(path);
    const size_t end = text.find("end_header\n") + 11;
    EXPECT_EQ(text.size() - end, 1000u * (12 + (normals ? 12 : 0) + (colors ? 3 : 0)));
  }
  WritePly(dir / "empty.ply", PointCloud{});
  EXPECT_TRUE(ReadPly(dir / "empty.ply").empty());
}

TEST(ImageTest, Png8And16BitRoundTripExactlyInRgbOrder) {
  const fs::path dir = testing::CreateTestDir();
  cv::theRNG().state = 11;
  for (int type : {CV_8UC3, CV_16UC3, CV_8UC1, CV_16UC1}) {
    cv::Mat image(9, 13, type);
    cv::randu(image, 0, type == CV_8UC3 || type == CV_8UC1 ? 256 : 65536);
    const fs::path path = dir / ("i" + std::to_string(type) + ".png");
    WriteImage(path, image);
    const ImageColor color = image.channels() == 3 ? ImageColor::kRgb : ImageColor::kGray;
    const cv::Mat back = ReadImage(path, color);
    EXPECT_TRUE(SameBits(back, image)) << cv::typeToString(type);
    EXPECT_EQ(ReadImageSize(path), cv::Size(13, 9));
  }
  // RGB in memory: a pure red image reads back with channel 0 = 255, and gray = luminance.
  cv::Mat red(4, 4, CV_8UC3, cv::Scalar(255, 0, 0));
  WriteImage(dir / "red.png", red);
  const cv::Mat back = ReadImage(dir / "red.png");
  EXPECT_EQ(back.at<cv::Vec3b>(2, 2), cv::Vec3b(255, 0, 0));
  const cv::Mat gray = ReadImage(dir / "red.png", ImageColor::kGray);
  EXPECT_EQ(gray.type(), CV_8UC1);
  EXPECT_NEAR(gray.at<uint8_t>(0, 0), 76, 1);  // 0.299 * 255
  const cv::Mat unchanged = ReadImage(dir / "red.png", ImageColor::kUnchanged);
  EXPECT_EQ(unchanged.at<cv::Vec3b>(0, 0), cv::Vec3b(255, 0, 0));
}

TEST(ImageTest, JpegRoundTripIsClose) {
  const fs::path dir = testing::CreateTestDir();
  cv::Mat image(64, 80, CV_8UC3);
  for (int r = 0; r < image.rows; ++r) {
    for (int c = 0; c < image.cols; ++c) image.at<cv::Vec3b>(r, c) = cv::Vec3b(3 * c, 4 * r, 100);
  }
  WriteImage(dir / "a.jpg", image, 98);
  const cv::Mat back = ReadImage(dir / "a.jpg");
  ASSERT_EQ(back.size(), image.size());
  cv::Mat diff;
  cv::absdiff(back, image, diff);
  const cv::Scalar mean = cv::mean(diff);
  EXPECT_LT(mean[0] + mean[1] + mean[2], 6.0);
  // Channel order survives (a BGR swap would move 100 into channel 0).
  EXPECT_NEAR(back.at<cv::Vec3b>(10, 10)[2], 100, 8);
  EXPECT_NEAR(back.at<cv::Vec3b>(10, 10)[0], 30, 8);
  EXPECT_EQ(ReadImageSize(dir / "a.jpg"), cv::Size(80, 64));
}

TEST(MatFileTest, ObsMaskAndPlaneRoundTripInV5AndV7) {
  const fs::path dir = testing::CreateTestDir();
  ObsMask mask;
  mask.bb_min = Eigen::Vector3d(-200.5, -150, 400);
  mask.bb_max = Eigen::Vector3d(300, 250, 900.25);
  mask.resolution = 2.5;
  mask.dims = {5, 4, 3};
  mask.mask.resize(60);
  for (size_t i = 0; i < mask.mask.size(); ++i) mask.mask[i] = (i * 7 % 5) == 0;
  for (MatVersion version : {MatVersion::kV5, MatVersion::kV7Compressed}) {
    const fs::path path = dir / (version == MatVersion::kV5 ? "m5.mat" : "m7.mat");
    WriteObsMask(path, mask, version);
    const ObsMask back = ReadObsMask(path);
    EXPECT_EQ(back.bb_min, mask.bb_min);
    EXPECT_EQ(back.bb_max, mask.bb_max);
    EXPECT_EQ(back.resolution, mask.resolution);
    EXPECT_EQ(back.dims, mask.dims);
    EXPECT_EQ(back.mask, mask.mask);
    // Column-major indexing x + X * (y + Y * z).
    EXPECT_EQ(back.At(2, 1, 2), mask.mask[2 + 5 * (1 + 4 * 2)] != 0);
    EXPECT_FALSE(back.At(5, 0, 0));
    EXPECT_FALSE(back.At(-1, 0, 0));
    const fs::path plane_path = dir / (version == MatVersion::kV5 ? "p5.mat" : "p7.mat");
    const Eigen::Vector4d plane(0.1, -0.2, 0.97, -512.5);
    WritePlane(plane_path, plane, version);
    EXPECT_EQ(ReadPlane(plane_path), plane);
    // The 116-byte text header is fixed, not matio's default with the creation time, so the same
    // data always gives the same bytes.
    std::ifstream in(plane_path, std::ios::binary);
    std::string header(116, '\0');
    in.read(header.data(), 116);
    EXPECT_EQ(header.rfind("MATLAB 5.0 MAT-file, Platform: any, Created by: m3vs", 0), 0u)
        << header;
    EXPECT_EQ(header.find("20"), std::string::npos) << "a date in the header: " << header;
  }
  EXPECT_TRUE(mask.mask[0]);
  EXPECT_TRUE(ObsMask(mask).At(0, 0, 0));
}

TEST(LayoutTest, BuildsTheDtuPaths) {
  const TrainingLayout training{"/d"};
  EXPECT_EQ(training.PairPath(), fs::path("/d/Cameras/pair.txt"));
  EXPECT_EQ(training.CameraPath(7), fs::path("/d/Cameras/train/00000007_cam.txt"));
  EXPECT_EQ(training.ImagePath("scan3", 0, 6),
            fs::path("/d/Rectified/scan3_train/rect_001_6_r5000.png"));
  EXPECT_EQ(training.ImagePath("scan3", 48, 0),
            fs::path("/d/Rectified/scan3_train/rect_049_0_r5000.png"));
  EXPECT_EQ(training.DepthPath("scan3", 12), fs::path("/d/Depths/scan3_train/depth_map_0012.pfm"));
  EXPECT_EQ(training.DepthMaskPath("scan3", 12),
            fs::path("/d/Depths/scan3_train/depth_visual_0012.png"));
  EXPECT_EQ(training.ListPath("val"), fs::path("/d/val.txt"));
  EXPECT_THROW(training.ListPath("other"), InvalidArgument);
  EXPECT_THROW(training.CameraPath(-1), InvalidArgument);

  const fs::path dir = testing::CreateTestDir();
  const ScanLayout scan{dir / "scan1"};
  EXPECT_EQ(scan.CameraPath(3), dir / "scan1/cams/00000003_cam.txt");
  EXPECT_EQ(scan.ImagePath(3), dir / "scan1/images/00000003.jpg");
  fs::create_directories(dir / "scan1/images");
  WriteText(dir / "scan1/images/00000003.png", "x");
  EXPECT_EQ(scan.ImagePath(3), dir / "scan1/images/00000003.png");
  EXPECT_EQ(scan.GtDepthPath(2), dir / "scan1/depth_gt/00000002.pfm");
  EXPECT_EQ(scan.GtPointsPath(), dir / "scan1/gt/points.ply");
  EXPECT_EQ(scan.ObsMaskPath(), dir / "scan1/gt/ObsMask.mat");
  EXPECT_EQ(scan.PlanePath(), dir / "scan1/gt/Plane.mat");

  EXPECT_EQ(DetectLayout(dir / "scan1"), LayoutKind::kUnknown);
  EXPECT_EQ(DetectLayout(dir), LayoutKind::kUnknown);
  fs::create_directories(dir / "scan1/cams");
  WriteText(dir / "scan1/pair.txt", "0\n");
  fs::create_directories(dir / "scan10/cams");
  WriteText(dir / "scan10/pair.txt", "0\n");
  fs::create_directories(dir / "scan2/cams");
  WriteText(dir / "scan2/pair.txt", "0\n");
  EXPECT_EQ(DetectLayout(dir / "scan1"), LayoutKind::kScan);
  EXPECT_EQ(DetectLayout(dir), LayoutKind::kScanCollection);
  const auto scans = ListScanFolders(dir);
  ASSERT_EQ(scans.size(), 3u);
  EXPECT_EQ(scans[0].filename(), "scan1");
  EXPECT_EQ(scans[1].filename(), "scan2");
  EXPECT_EQ(scans[2].filename(), "scan10");
  fs::create_directories(dir / "t/Cameras");
  fs::create_directories(dir / "t/Rectified/scan9_train");
  fs::create_directories(dir / "t/Rectified/scan11_train");
  EXPECT_EQ(DetectLayout(dir / "t"), LayoutKind::kTraining);
  EXPECT_EQ(ListTrainingScans(TrainingLayout{dir / "t"}),
            (std::vector<std::string>{"scan9", "scan11"}));
  EXPECT_EQ(DetectLayout(dir / "missing"), LayoutKind::kUnknown);
}

TEST(LayoutTest, DepthsLayoutPathsViewsAndCameraRoundTrip) {
  const fs::path dir = testing::CreateTestDir();
  const DepthsLayout depths{dir / "out"};
  EXPECT_EQ(depths.DepthPath(7), dir / "out/depth_est/00000007.pfm");
  EXPECT_EQ(depths.ConfidencePath(7), dir / "out/confidence/00000007.pfm");
  EXPECT_EQ(depths.NormalPath(7), dir / "out/normal/00000007.pfm");
  EXPECT_EQ(depths.CameraPath(7), dir / "out/cams/00000007_cam.txt");
  EXPECT_EQ(depths.DepthPreviewPath(7), dir / "out/preview/00000007_depth.png");
  EXPECT_EQ(depths.ConfidencePreviewPath(7), dir / "out/preview/00000007_confidence.png");
  EXPECT_EQ(depths.CloudPreviewPath(), dir / "out/preview/cloud.png");
  EXPECT_EQ(DepthsLayout{}.DepthPreviewPath(3).generic_string(), "preview/00000003_depth.png");
  EXPECT_THROW(depths.CameraPath(-1), InvalidArgument);

  // ListViews: exactly the 8-digit .pfm names of depth_est/, ascending.
  EXPECT_TRUE(depths.ListViews().empty());
  const cv::Mat depth(4, 5, CV_32FC1, cv::Scalar(2.0f));
  for (const int v : {12, 3, 100}) WritePfm(depths.DepthPath(v), depth);
  WriteText(depths.DepthDir() / "00000004.png", "x");
  WriteText(depths.DepthDir() / "0000005.pfm", "x");
  WriteText(depths.DepthDir() / "0000000a.pfm", "x");
  EXPECT_EQ(depths.ListViews(), (std::vector<int>{3, 12, 100}));

  // The depth map's camera: K scaled to the map, extrinsic and depth line kept, bit-exact.
  MvsCamera cam;
  cam.cam_from_world << 0.6, -0.8, 0, 1.1, 0.8, 0.6, 0, -2.3, 0, 0, 1, 700.7, 0, 0, 0, 1;
  cam.K << 2892.33, 0, 823.205, 0, 2883.18, 619.071, 0, 0, 1;
  cam.depth_min = 425;
  cam.depth_interval = 2.5;
  cam.depth_num = 192;
  const MvsCamera depth_cam = cam.Scaled(0.25, 0.25);
  WriteMvsCamera(depths.CameraPath(3), depth_cam);
  const MvsCamera back = ReadMvsCamera(depths.CameraPath(3));
  EXPECT_TRUE(back.K == depth_cam.K);
  EXPECT_EQ(back.K(0, 0), 2892.33 * 0.25);
  EXPECT_TRUE(back.cam_from_world == cam.cam_from_world);
  EXPECT_EQ(back.depth_min, 425);
  EXPECT_EQ(back.depth_num, 192);
  EXPECT_TRUE(back.SamePose(cam));
  MvsCamera moved = cam;
  moved.cam_from_world(2, 3) += 0.01;
  EXPECT_FALSE(moved.SamePose(cam));
  moved.cam_from_world(2, 3) = cam.cam_from_world(2, 3) * (1 + 1e-9);  // a rounded cam.txt
  EXPECT_TRUE(moved.SamePose(cam));
}

}  // namespace
}  // namespace m3vs::io
