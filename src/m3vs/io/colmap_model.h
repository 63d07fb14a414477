// COLMAP sparse models (cameras, images, points3D), text and binary, after colmap
// doc/format.rst and src/colmap/scene/reconstruction_io_{text,binary}.cc.
//
// Binary files are little-endian on every host. Every camera model id 0..17 is parsed (its
// parameters are kept verbatim; only SIMPLE_PINHOLE and PINHOLE are interpreted, by
// colmap_import.h). Poses are cam_from_world: X_cam = R(qvec) * X_world + tvec, with qvec a
// Hamilton quaternion in (w, x, y, z) order.
//
// Errors: IoError for files that cannot be opened; FormatError with path and 1-based line (text)
// or byte offset (binary) for malformed content: truncated files, unknown camera models, wrong
// parameter counts, element counts larger than the file could hold (checked before allocating).
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

namespace m3vs::io {

// COLMAP's CameraModelId values (colmap src/colmap/sensor/models.h).
enum class ColmapCameraModel : int {
  kSimplePinhole = 0,
  kPinhole = 1,
  kSimpleRadial = 2,
  kRadial = 3,
  kOpenCv = 4,
  kOpenCvFisheye = 5,
  kFullOpenCv = 6,
  kFov = 7,
  kSimpleRadialFisheye = 8,
  kRadialFisheye = 9,
  kThinPrismFisheye = 10,
  kRadTanThinPrismFisheye = 11,
  kSimpleDivision = 12,
  kDivision = 13,
  kSimpleFisheye = 14,
  kFisheye = 15,
  kEucm = 16,
  kEquirectangular = 17,
};
constexpr int kNumColmapCameraModels = 18;

// Number of parameters of model `model_id`, or -1 if the id is unknown.
int ColmapNumParams(int model_id);
// "SIMPLE_PINHOLE", "PINHOLE", ...; "" if the id is unknown.
std::string ColmapModelName(int model_id);
// The id of a model name (as written in cameras.txt), or nullopt.
std::optional<int> ColmapModelIdFromName(const std::string& name);

// The largest camera width or height the readers accept (OpenCV's int image sides); a file
// claiming more is a FormatError, not a size that later code trusts.
constexpr uint64_t kMaxColmapImageSide = (uint64_t{1} << 31) - 1;

struct ColmapCamera {
  uint32_t camera_id = 0;
  int model_id = 0;            // a ColmapCameraModel value
  uint64_t width = 0;          // pixels
  uint64_t height = 0;         // pixels
  std::vector<double> params;  // ColmapNumParams(model_id) values, in COLMAP's order

  ColmapCameraModel model() const { return static_cast<ColmapCameraModel>(model_id); }
  bool operator==(const ColmapCamera& o) const;
};

struct ColmapPoint2D {
  double x = 0.0, y = 0.0;  // pixels (COLMAP convention: first pixel centre at (0.5, 0.5))
  int64_t point3d_id = -1;  // -1: not triangulated (UINT64_MAX in .bin)
  bool operator==(const ColmapPoint2D& o) const;
};

struct ColmapImage {
  uint32_t image_id = 0;
  std::array<double, 4> qvec = {1.0, 0.0, 0.0, 0.0};  // cam_from_world rotation, (w, x, y, z)
  std::array<double, 3> tvec = {0.0, 0.0, 0.0};       // cam_from_world translation
  uint32_t camera_id = 0;
  std::string name;  // relative to the image folder, may contain '/'
  std::vector<ColmapPoint2D> points2d;

  // R(qvec) (normalised first), the 4x4 [R | t; 0 0 0 1] and the centre C = -R^T t.
  Eigen::Matrix3d Rotation() const;
  Eigen::Matrix4d CamFromWorld() const;
  Eigen::Vector3d Center() const;
  bool operator==(const ColmapImage& o) const;
};

struct ColmapTrackElement {
  uint32_t image_id = 0;
  uint32_t point2d_idx = 0;  // 0-based index into that image's points2d
  bool operator==(const ColmapTrackElement& o) const;
};

struct ColmapPoint3D {
  uint64_t point3d_id = 0;
  Eigen::Vector3d xyz = Eigen::Vector3d::Zero();  // world coordinates
  std::array<uint8_t, 3> rgb = {0, 0, 0};
  double error = 0.0;  // mean reprojection error, pixels
  std::vector<ColmapTrackElement> track;
  bool operator==(const ColmapPoint3D& o) const;
};

// Keyed by id (ordered, so iteration and output are deterministic).
struct ColmapModel {
  std::map<uint32_t, ColmapCamera> cameras;
  std::map<uint32_t, ColmapImage> images;
  std::map<uint64_t, ColmapPoint3D> points3d;
  bool operator==(const ColmapModel& o) const;
};

enum class ColmapFormat { kText, kBinary };

// Reads `dir`/{cameras,images,points3D}.{bin,txt}: binary when all three .bin exist, else text
// when all three .txt exist (COLMAP's own preference). If neither is complete but `dir`/0 holds a
// model (a mapper output folder "sparse/"), reads that. Throws IoError naming the missing files.
ColmapModel ReadColmapModel(const std::filesystem::path& dir);
// Which format ReadColmapModel would use, and from which folder; throws IoError like it.
ColmapFormat DetectColmapFormat(const std::filesystem::path& dir,
                                std::filesystem::path* model_dir = nullptr);
ColmapModel ReadColmapModelText(const std::filesystem::path& dir);
ColmapModel ReadColmapModelBinary(const std::filesystem::path& dir);

// Single files (the path is the file itself).
std::map<uint32_t, ColmapCamera> ReadColmapCamerasText(const std::filesystem::path& path);
std::map<uint32_t, ColmapImage> ReadColmapImagesText(const std::filesystem::path& path);
std::map<uint64_t, ColmapPoint3D> ReadColmapPoints3DText(const std::filesystem::path& path);
std::map<uint32_t, ColmapCamera> ReadColmapCamerasBinary(const std::filesystem::path& path);
std::map<uint32_t, ColmapImage> ReadColmapImagesBinary(const std::filesystem::path& path);
std::map<uint64_t, ColmapPoint3D> ReadColmapPoints3DBinary(const std::filesystem::path& path);

// Writes the three files into `dir` (created if needed), each atomically. Text numbers are the
// shortest that parse back exactly, so text and binary round-trip to identical doubles.
// Throws InvalidArgument (before writing anything) if a camera's parameter count does not match
// its model.
void WriteColmapModel(const std::filesystem::path& dir,
                      const ColmapModel& model,
                      ColmapFormat format);
void WriteColmapModelText(const std::filesystem::path& dir, const ColmapModel& model);
void WriteColmapModelBinary(const std::filesystem::path& dir, const ColmapModel& model);
// Throws InvalidArgument unless every camera has ColmapNumParams(model_id) parameters.
void CheckColmapParamCounts(const ColmapModel& model);

}  // namespace m3vs::io
