#include "m3vs/io/colmap_model.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <cstring>
#include <fstream>
#include <functional>
#include <random>
#include <string>

#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"

#include "tests/fixtures/colmap_test_scene.h"
#include "tests/testing.h"

namespace m3vs::io {
namespace {
namespace fs = std::filesystem;

void WriteBytes(const fs::path& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary);
  out.write(bytes.data(), bytes.size());
}

void ExpectModelsEqual(const ColmapModel& a, const ColmapModel& b) {
  ASSERT_EQ(a.cameras.size(), b.cameras.size());
  ASSERT_EQ(a.images.size(), b.images.size());
  ASSERT_EQ(a.points3d.size(), b.points3d.size());
  for (const auto& [id, cam] : a.cameras) {
    const ColmapCamera& o = b.cameras.at(id);
    EXPECT_EQ(cam.camera_id, o.camera_id);
    EXPECT_EQ(cam.model_id, o.model_id);
    EXPECT_EQ(cam.width, o.width);
    EXPECT_EQ(cam.height, o.height);
    EXPECT_EQ(cam.params, o.params) << "camera " << id;
  }
  for (const auto& [id, im] : a.images) {
    const ColmapImage& o = b.images.at(id);
    EXPECT_EQ(im.qvec, o.qvec);
    EXPECT_EQ(im.tvec, o.tvec);
    EXPECT_EQ(im.camera_id, o.camera_id);
    EXPECT_EQ(im.name, o.name);
    EXPECT_EQ(im.points2d, o.points2d) << "image " << id;
  }
  for (const auto& [id, pt] : a.points3d) {
    const ColmapPoint3D& o = b.points3d.at(id);
    EXPECT_EQ(pt.xyz, o.xyz);
    EXPECT_EQ(pt.rgb, o.rgb);
    EXPECT_EQ(pt.error, o.error);
    EXPECT_EQ(pt.track, o.track) << "point " << id;
  }
  EXPECT_TRUE(a == b);
}

TEST(ColmapModel, TextAndBinaryRoundTripFieldByField) {
  const fs::path dir = m3vs::testing::CreateTestDir();
  const testing::SyntheticColmapScene scene = testing::MakeSyntheticColmapScene(6, 40);
  WriteColmapModel(dir / "txt", scene.model, ColmapFormat::kText);
  WriteColmapModel(dir / "bin", scene.model, ColmapFormat::kBinary);
  EXPECT_EQ(DetectColmapFormat(dir / "txt"), ColmapFormat::kText);
  EXPECT_EQ(DetectColmapFormat(dir / "bin"), ColmapFormat::kBinary);
  const ColmapModel from_text = ReadColmapModel(dir / "txt");
  const ColmapModel from_binary = ReadColmapModel(dir / "bin");
  ExpectModelsEqual(scene.model, from_text);
  ExpectModelsEqual(scene.model, from_binary);
  ExpectModelsEqual(from_text, from_binary);
  // The untriangulated observation survives as -1 in both formats.
  EXPECT_EQ(from_binary.images.begin()->second.points2d[0].point3d_id, -1);
}

TEST(ColmapModel, BinaryLayoutIsLittleEndianAsDocumented) {
  const fs::path dir = m3vs::testing::CreateTestDir();
  ColmapModel model;
  model.cameras[7] = {7, 1, 640, 480, {500.0, 501.0, 320.0, 240.0}};
  WriteColmapModel(dir, model, ColmapFormat::kBinary);
  const std::string bytes = ReadFileToString(dir / "cameras.bin");
  ASSERT_EQ(bytes.size(), 8u + 4 + 4 + 8 + 8 + 4 * 8);
  EXPECT_EQ(bytes[0], 1);   // u64 num = 1
  EXPECT_EQ(bytes[8], 7);   // u32 camera_id = 7
  EXPECT_EQ(bytes[12], 1);  // i32 model_id = PINHOLE
  EXPECT_EQ(static_cast<unsigned char>(bytes[16]), 640 & 0xff);
  EXPECT_EQ(static_cast<unsigned char>(bytes[17]), 640 >> 8);
  double fx;
  std::memcpy(&fx, bytes.data() + 32, 8);  // the test host is little-endian (x86/ARM)
  EXPECT_EQ(fx, 500.0);
}

TEST(ColmapModel, EveryCameraModelRoundTrips) {
  const fs::path dir = m3vs::testing::CreateTestDir();
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> value(-2.0, 2.0);
  ColmapModel model;
  for (int id = 0; id < kNumColmapCameraModels; ++id) {
    ASSERT_GT(ColmapNumParams(id), 0);
    ASSERT_EQ(ColmapModelIdFromName(ColmapModelName(id)), id);
    ColmapCamera cam{static_cast<uint32_t>(id + 1), id, 100u + id, 50u + id, {}};
    for (int k = 0; k < ColmapNumParams(id); ++k) cam.params.push_back(value(rng) * 1e3 / 7.0);
    model.cameras[cam.camera_id] = cam;
  }
  EXPECT_EQ(ColmapNumParams(0), 3);
  EXPECT_EQ(ColmapNumParams(6), 12);
  EXPECT_EQ(ColmapNumParams(11), 16);
  EXPECT_EQ(ColmapNumParams(17), 2);
  EXPECT_EQ(ColmapNumParams(18), -1);
  EXPECT_EQ(ColmapNumParams(-1), -1);
  for (ColmapFormat format : {ColmapFormat::kText, ColmapFormat::kBinary}) {
    const fs::path sub = dir / (format == ColmapFormat::kText ? "txt" : "bin");
    WriteColmapModel(sub, model, format);
    ExpectModelsEqual(model, ReadColmapModel(sub));
  }
}

TEST(ColmapModel, PoseConventionMatchesQvec2rotmat) {
  ColmapImage im;
  const Eigen::Quaterniond q = Eigen::Quaterniond(0.9, 0.1, -0.3, 0.2).normalized();
  im.qvec = {q.w(), q.x(), q.y(), q.z()};
  im.tvec = {1.0, -2.0, 3.0};
  const double w = q.w(), x = q.x(), y = q.y(), z = q.z();
  Eigen::Matrix3d expected;  // MVSNet qvec2rotmat
  expected << 1 - 2 * y * y - 2 * z * z, 2 * x * y - 2 * w * z, 2 * x * z + 2 * w * y,
      2 * x * y + 2 * w * z, 1 - 2 * x * x - 2 * z * z, 2 * y * z - 2 * w * x,
      2 * x * z - 2 * w * y, 2 * y * z + 2 * w * x, 1 - 2 * x * x - 2 * y * y;
  EXPECT_LT((im.Rotation() - expected).cwiseAbs().maxCoeff(), 1e-12);
  const Eigen::Vector3d c = im.Center();
  const Eigen::Vector4d in_cam = im.CamFromWorld() * Eigen::Vector4d(c.x(), c.y(), c.z(), 1.0);
  EXPECT_LT(in_cam.head<3>().norm(), 1e-12);  // the centre maps to the camera origin
}

TEST(ColmapModel, ReadsMapperOutputSubfolderZero) {
  const fs::path dir = m3vs::testing::CreateTestDir();
  const testing::SyntheticColmapScene scene = testing::MakeSyntheticColmapScene(3, 5);
  WriteColmapModel(dir / "sparse" / "0", scene.model, ColmapFormat::kBinary);
  EXPECT_TRUE(ReadColmapModel(dir / "sparse") == scene.model);
  EXPECT_THROW(ReadColmapModel(dir / "nothing"), IoError);
  fs::create_directories(dir / "empty");
  try {
    ReadColmapModel(dir / "empty");
    FAIL() << "expected IoError";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("cameras, images and points3D"), std::string::npos);
  }
}

TEST(ColmapModel, EveryTruncationOfBinaryFilesIsAFormatError) {
  const fs::path dir = m3vs::testing::CreateTestDir();
  const testing::SyntheticColmapScene scene = testing::MakeSyntheticColmapScene(2, 3);
  WriteColmapModel(dir, scene.model, ColmapFormat::kBinary);
  for (const char* name : {"cameras.bin", "images.bin", "points3D.bin"}) {
    const std::string bytes = ReadFileToString(dir / name);
    const fs::path cut = dir / "cut" / name;
    fs::create_directories(cut.parent_path());
    const std::string stem = fs::path(name).stem().string();
    const auto read = [&] {
      if (stem == "cameras") {
        ReadColmapCamerasBinary(cut);
      } else if (stem == "images") {
        ReadColmapImagesBinary(cut);
      } else {
        ReadColmapPoints3DBinary(cut);
      }
    };
    // Every length near the start and the end, every 7th in between (file writes are slow).
    for (size_t n = 0; n < bytes.size(); ++n) {
      if (n > 40 && n + 40 < bytes.size() && n % 7 != 0) continue;
      WriteBytes(cut, bytes.substr(0, n));
      EXPECT_THROW(read(), FormatError) << name << " cut at " << n;
    }
    WriteBytes(cut, bytes + "x");  // trailing garbage
    EXPECT_THROW(read(), FormatError) << name;
    WriteBytes(cut, bytes);
    EXPECT_NO_THROW(read()) << name;
  }
}

TEST(ColmapModel, BinaryUnknownModelAndHugeCountsAreTypedErrors) {
  const fs::path dir = m3vs::testing::CreateTestDir();
  ColmapModel model;
  model.cameras[1] = {1, 0, 10, 10, {1.0, 2.0, 3.0}};
  WriteColmapModel(dir, model, ColmapFormat::kBinary);
  std::string bytes = ReadFileToString(dir / "cameras.bin");
  bytes[12] = 42;  // model id
  WriteBytes(dir / "bad_model.bin", bytes);
  try {
    ReadColmapCamerasBinary(dir / "bad_model.bin");
    FAIL() << "expected FormatError";
  } catch (const FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("byte 12"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("42"), std::string::npos) << e.what();
  }
  // A camera claiming 2^63 x 10 pixels (width's top byte at 16 + 7): a FormatError at its byte.
  bytes = ReadFileToString(dir / "cameras.bin");
  bytes[23] = static_cast<char>(0x80);
  WriteBytes(dir / "huge_side.bin", bytes);
  try {
    ReadColmapCamerasBinary(dir / "huge_side.bin");
    FAIL() << "expected FormatError";
  } catch (const FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("byte 16"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("at most 2147483647"), std::string::npos) << e.what();
  }
  // A count of 2^62 cameras in an 8-byte file: rejected before any allocation.
  std::string huge(8, '\0');
  huge[7] = 0x40;
  for (const char* name : {"c.bin", "i.bin", "p.bin"}) WriteBytes(dir / name, huge);
  EXPECT_THROW(ReadColmapCamerasBinary(dir / "c.bin"), FormatError);
  EXPECT_THROW(ReadColmapImagesBinary(dir / "i.bin"), FormatError);
  EXPECT_THROW(ReadColmapPoints3DBinary(dir / "p.bin"), FormatError);
  // A huge track length inside an otherwise valid points3D.bin.
  ColmapModel with_point;
  with_point.points3d[5] = {5, Eigen::Vector3d(1, 2, 3), {1, 2, 3}, 0.5, {{1, 0}}};
  WriteColmapModel(dir / "pt", with_point, ColmapFormat::kBinary);
  std::string pbytes = ReadFileToString(dir / "pt" / "points3D.bin");
  const size_t track_len_at = 8 + 8 + 24 + 3 + 8;
  pbytes[track_len_at + 6] = 0x7f;
  WriteBytes(dir / "huge_track.bin", pbytes);
  EXPECT_THROW(ReadColmapPoints3DBinary(dir / "huge_track.bin"), FormatError);
}

int FormatErrorLine(const std::function<void()>& read) {
  try {
    read();
  } catch (const FormatError& e) {
    return e.line();
  }
  return -1;
}

TEST(ColmapModel, MalformedTextNamesTheLine) {
  const fs::path dir = m3vs::testing::CreateTestDir();
  const fs::path cams = dir / "cameras.txt";
  WriteBytes(cams, "# comment\n1 PINHOLE 10 10 1 2 3 4\n2 PINHOLE 10 10 1 2 3\n");
  EXPECT_EQ(FormatErrorLine([&] { ReadColmapCamerasText(cams); }), 3);
  WriteBytes(cams, "1 NOT_A_MODEL 10 10 1 2 3 4\n");
  EXPECT_EQ(FormatErrorLine([&] { ReadColmapCamerasText(cams); }), 1);
  WriteBytes(cams, "\n\n1 PINHOLE 10 ten 1 2 3 4\n");
  EXPECT_EQ(FormatErrorLine([&] { ReadColmapCamerasText(cams); }), 3);
  WriteBytes(cams, "1 PINHOLE 10 10 1 2 3 4\n1 PINHOLE 10 10 1 2 3 4\n");
  EXPECT_EQ(FormatErrorLine([&] { ReadColmapCamerasText(cams); }), 2);  // duplicate id
  WriteBytes(cams, "1 PINHOLE 18446744073709551615 10 1 2 3 4\n");      // 2^64 - 1 pixels wide
  EXPECT_EQ(FormatErrorLine([&] { ReadColmapCamerasText(cams); }), 1);
  WriteBytes(cams, "1 PINHOLE 2147483647 10 1 2 3 4\n");  // the largest side accepted
  EXPECT_EQ(ReadColmapCamerasText(cams).at(1).width, 2147483647u);
  WriteBytes(cams, "1 1 10 10 1 2 3 4\n");  // numeric model ids are accepted
  EXPECT_EQ(ReadColmapCamerasText(cams).at(1).model_id, 1);

  const fs::path images = dir / "images.txt";
  WriteBytes(images, "# c\n1 1 0 0 0 0 0 0 1 a.jpg\n1.0 2.0 -1\n2 1 0 0 0 0 0 0 1 b.jpg\n");
  EXPECT_EQ(FormatErrorLine([&] { ReadColmapImagesText(images); }), 5);  // missing line 2
  WriteBytes(images, "1 1 0 0 0 0 0 0 1 a.jpg\n1.0 2.0\n");
  EXPECT_EQ(FormatErrorLine([&] { ReadColmapImagesText(images); }), 2);
  WriteBytes(images, "1 1 0 0 0 0 0 1 a.jpg\n\n");  // one pose number short: NAME missing
  EXPECT_EQ(FormatErrorLine([&] { ReadColmapImagesText(images); }), 1);
  WriteBytes(images, "1 1 0 0 0 0 0 0 1 a.jpg\n\n");  // empty POINTS2D line is fine
  EXPECT_TRUE(ReadColmapImagesText(images).at(1).points2d.empty());
  // Found by fuzz/fuzz_colmap_text: a form feed (or \v, \r) between the fields threw
  // std::out_of_range from substr; every isspace() character separates fields, as in LineTokens.
  WriteBytes(images, "1 1 0 0 0 0 0 0\f1 a.jpg\r\n\n2 1 0 0 0 0 0 0\v2\tb c.jpg \n\n");
  EXPECT_EQ(ReadColmapImagesText(images).at(1).name, "a.jpg");
  EXPECT_EQ(ReadColmapImagesText(images).at(2).name, "b c.jpg");

  const fs::path points = dir / "points3D.txt";
  WriteBytes(points, "1 0 0 0 255 255 255 0.5 1 0 2\n");  // odd track
  EXPECT_EQ(FormatErrorLine([&] { ReadColmapPoints3DText(points); }), 1);
  WriteBytes(points, "1 0 0 0 255 256 255 0.5\n");
  EXPECT_EQ(FormatErrorLine([&] { ReadColmapPoints3DText(points); }), 1);
  EXPECT_THROW(ReadColmapPoints3DText(dir / "missing.txt"), IoError);
}

TEST(ColmapModel, WriteRejectsWrongParameterCount) {
  ColmapModel model;
  model.cameras[1] = {1, 4, 10, 10, {1.0, 2.0}};
  EXPECT_THROW(WriteColmapModel(m3vs::testing::CreateTestDir(), model, ColmapFormat::kText),
               InvalidArgument);
}

}  // namespace
}  // namespace m3vs::io
