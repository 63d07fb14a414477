// Failure behaviour of the io writers and readers: writers that fail leave no output (neither
// the target nor a temporary file), and every prefix of a valid file is read or rejected with a
// FormatError, never a crash or an untyped exception.
#include <opencv2/core.hpp>

#include <cmath>
#include <fstream>
#include <functional>
#include <string>
#include <vector>

#include "m3vs/io/image.h"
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
// Lists the directory (writers must leave neither the target nor a temporary file behind).
std::vector<std::string> Listing(const fs::path& dir) {
  std::vector<std::string> names;
  for (const auto& entry : fs::directory_iterator(dir)) names.push_back(entry.path().filename());
  return names;
}

struct WriterCase {
  const char* name;
  const char* file;
  std::function<void(const fs::path&)> write;
};

TEST(FailingWriterTest, ThrowsInvalidArgumentAndLeavesNoOutput) {
  const fs::path dir = testing::CreateTestDir();
  const std::vector<WriterCase> cases = {
      {"pfm_uint8", "a.pfm", [](const fs::path& p) { WritePfm(p, cv::Mat(2, 2, CV_8UC1)); }},
      {"pfm_double", "a.pfm", [](const fs::path& p) { WritePfm(p, cv::Mat(2, 2, CV_64FC1)); }},
      {"pfm_two_channels",
       "a.pfm",
       [](const fs::path& p) { WritePfm(p, cv::Mat(2, 2, CV_32FC2)); }},
      {"pfm_empty", "a.pfm", [](const fs::path& p) { WritePfm(p, cv::Mat(0, 0, CV_32FC1)); }},
      {"ply_normals_mismatch",
       "a.ply",
       [](const fs::path& p) {
         PointCloud cloud;
         cloud.points.resize(3);
         cloud.normals.resize(2);
         WritePly(p, cloud);
       }},
      {"ply_colors_mismatch",
       "a.ply",
       [](const fs::path& p) {
         PointCloud cloud;
         cloud.points.resize(1);
         cloud.colors.resize(4);
         WritePly(p, cloud);
       }},
      {"image_float", "a.png", [](const fs::path& p) { WriteImage(p, cv::Mat(2, 2, CV_32FC3)); }},
      {"image_16bit_jpeg",
       "a.jpg",
       [](const fs::path& p) { WriteImage(p, cv::Mat(2, 2, CV_16UC3, cv::Scalar(1))); }},
      {"image_unknown_extension",
       "a.xyz",
       [](const fs::path& p) { WriteImage(p, cv::Mat(2, 2, CV_8UC3, cv::Scalar(1))); }},
      {"cam_nan",
       "a_cam.txt",
       [](const fs::path& p) {
         MvsCamera cam;
         cam.K(0, 0) = std::nan("");
         WriteMvsCamera(p, cam);
       }},
      {"pair_negative_id",
       "pair.txt",
       [](const fs::path& p) {
         WritePairFile(p, PairFile{{ViewPair{-1, {}}}});
       }},
      {"obsmask_dims_mismatch",
       "a.mat",
       [](const fs::path& p) {
         ObsMask mask;
         mask.dims = {2, 2, 2};
         mask.mask.resize(7);
         WriteObsMask(p, mask);
       }},
      {"plane_nan",
       "p.mat",
       [](const fs::path& p) { WritePlane(p, Eigen::Vector4d(0, 0, std::nan(""), 1)); }},
  };
  for (const WriterCase& c : cases) {
    EXPECT_THROW(c.write(dir / c.file), InvalidArgument) << c.name;
    EXPECT_TRUE(Listing(dir).empty()) << c.name << " left a file behind";
  }
}

TEST(FailingWriterTest, UnwritableTargetsAreIoErrorsAndLeaveNoTemporaryFiles) {
  const fs::path dir = testing::CreateTestDir();
  fs::create_directories(dir / "occupied.pfm");  // a directory where the file should go
  EXPECT_THROW(WritePfm(dir / "occupied.pfm", cv::Mat(2, 2, CV_32FC1, cv::Scalar(1))), IoError);
  EXPECT_EQ(Listing(dir), std::vector<std::string>{"occupied.pfm"});
  EXPECT_TRUE(fs::is_directory(dir / "occupied.pfm"));
  std::ofstream(dir / "file") << "x";  // a file where a parent directory should go
  EXPECT_THROW(WritePly(dir / "file" / "a.ply", PointCloud{}), IoError);
  EXPECT_THROW(WriteImage(dir / "file" / "a.png", cv::Mat(2, 2, CV_8UC1, cv::Scalar(1))), IoError);
  EXPECT_THROW(WritePlane(dir / "file" / "p.mat", Eigen::Vector4d(1, 2, 3, 4)), IoError);
  EXPECT_EQ(Listing(dir).size(), 2u);
  // A failed rewrite keeps the old file intact.
  WritePfm(dir / "keep.pfm", cv::Mat(1, 1, CV_32FC1, cv::Scalar(5)));
  EXPECT_THROW(WritePfm(dir / "keep.pfm", cv::Mat(1, 1, CV_8UC1)), InvalidArgument);
  EXPECT_EQ(ReadPfm(dir / "keep.pfm").at<float>(0, 0), 5.f);
  EXPECT_EQ(Listing(dir).size(), 3u);
}

// Every prefix of a valid file is either read or rejected with FormatError: never a crash, a
// hang, an untyped exception or a silently short result for the binary formats.
TEST(TruncationTest, EveryPrefixOfValidFilesIsAFormatErrorOrParses) {
  const fs::path dir = testing::CreateTestDir();
  MvsCamera cam;
  cam.K << 361.54125, 0, 82.900625, 0, 360.3975, 66.383875, 0, 0, 1;
  cam.depth_min = 425;
  cam.depth_interval = 2.65;
  cam.depth_num = 192;
  cam.depth_max = 933.8;
  WriteMvsCamera(dir / "cam.txt", cam);
  WritePairFile(dir / "pair.txt", PairFile{{ViewPair{0, {{1, 20.5}, {2, 3.25}}}, ViewPair{1, {}}}});
  WritePfm(dir / "a.pfm", cv::Mat(3, 4, CV_32FC3, cv::Scalar(1, 2, 3)));
  PointCloud cloud;
  cloud.points.assign(5, Eigen::Vector3f(1, 2, 3));
  cloud.normals.assign(5, Eigen::Vector3f(0, 0, 1));
  cloud.colors.assign(5, {1, 2, 3});
  WritePly(dir / "a.ply", cloud);
  ObsMask mask;
  mask.dims = {4, 3, 2};
  mask.mask.assign(24, 1);
  mask.bb_max = Eigen::Vector3d(1, 1, 1);
  WriteObsMask(dir / "m5.mat", mask, MatVersion::kV5);
  WriteObsMask(dir / "m7.mat", mask, MatVersion::kV7Compressed);

  struct File {
    const char* name;
    std::function<void(const fs::path&)> read;
    bool binary;  // a prefix of a binary file must never parse (the counts are in the header)
  };
  const std::vector<File> files = {
      {"cam.txt", [](const fs::path& p) { ReadMvsCamera(p); }, false},
      {"pair.txt", [](const fs::path& p) { ReadPairFile(p); }, false},
      {"a.pfm", [](const fs::path& p) { ReadPfm(p); }, true},
      {"a.ply", [](const fs::path& p) { ReadPly(p); }, true},
      {"m5.mat", [](const fs::path& p) { ReadObsMask(p); }, true},
      {"m7.mat", [](const fs::path& p) { ReadObsMask(p); }, true},
  };
  for (const File& f : files) {
    const std::string bytes = ReadFileToString(dir / f.name);
    int parsed = 0, rejected = 0;
    for (size_t n = 0; n < bytes.size(); ++n) {
      // A fresh file per prefix: truncating a written file is slow on ext4.
      const fs::path path = dir / ("prefix" + std::to_string(n) + "_" + f.name);
      std::ofstream(path, std::ios::binary).write(bytes.data(), n);
      try {
        f.read(path);
        ++parsed;
        if (f.binary) ADD_FAILURE() << f.name << ": prefix of " << n << " bytes parsed";
      } catch (const FormatError&) {
        ++rejected;
      } catch (const std::exception& e) {
        ADD_FAILURE() << f.name << " prefix " << n << ": untyped error " << e.what();
      }
    }
    EXPECT_GT(rejected, 0) << f.name;
    f.read(dir / f.name);  // the whole file still reads
  }
}

}  // namespace
}  // namespace m3vs::io
