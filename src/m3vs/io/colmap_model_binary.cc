// The binary half of colmap_model.h: cameras.bin, images.bin, points3D.bin, little-endian on
// every host (colmap src/colmap/scene/reconstruction_io_binary.cc).
#include <cstring>
#include <limits>
#include <ostream>
#include <string>

#include "m3vs/io/colmap_model.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"

namespace m3vs::io {
namespace fs = std::filesystem;

namespace {

constexpr uint64_t kInvalidPoint3DId = std::numeric_limits<uint64_t>::max();

class BinaryReader {
 public:
  explicit BinaryReader(const fs::path& path) : path_(path), data_(ReadFileToString(path)) {}

  uint64_t U64(const char* what) { return ReadLe<uint64_t>(8, what); }
  uint32_t U32(const char* what) { return static_cast<uint32_t>(ReadLe<uint64_t>(4, what)); }
  int32_t I32(const char* what) { return static_cast<int32_t>(U32(what)); }
  uint8_t U8(const char* what) { return static_cast<uint8_t>(ReadLe<uint64_t>(1, what)); }
  double F64(const char* what) {
    const uint64_t bits = U64(what);
    double value;
    std::memcpy(&value, &bits, sizeof(value));
    return value;
  }
  std::string CString(const char* what) {
    const size_t end = data_.find('\0', pos_);
    if (end == std::string::npos) Fail(std::string(what) + " (NUL-terminated, file truncated)");
    std::string s = data_.substr(pos_, end - pos_);
    pos_ = end + 1;
    return s;
  }
  // A count of records of at least `min_record_bytes` each; rejects counts the rest of the file
  // cannot hold, so a corrupt count never causes a huge allocation.
  uint64_t Count(uint64_t min_record_bytes, const char* what) {
    const size_t at = pos_;
    const uint64_t n = U64(what);
    const uint64_t left = data_.size() - pos_;
    if (n > left / min_record_bytes) {
      throw FormatError::AtOffset(path_,
                                  static_cast<long long>(at),
                                  std::string(what) + " (" + std::to_string(n) + " records of >= " +
                                      std::to_string(min_record_bytes) + " bytes, but only " +
                                      std::to_string(left) + " bytes remain)");
    }
    return n;
  }
  size_t pos() const { return pos_; }
  bool AtEnd() const { return pos_ == data_.size(); }
  [[noreturn]] void Fail(const std::string& expected, size_t at) const {
    throw FormatError::AtOffset(path_, static_cast<long long>(at), expected);
  }
  [[noreturn]] void Fail(const std::string& expected) const { Fail(expected, pos_); }

 private:
  template <typename T>
  T ReadLe(int bytes, const char* what) {
    if (data_.size() - pos_ < static_cast<size_t>(bytes)) {
      Fail(std::string(what) + " (" + std::to_string(bytes) + " bytes, file truncated)");
    }
    T value = 0;
    for (int i = 0; i < bytes; ++i) {
      value |= static_cast<T>(static_cast<unsigned char>(data_[pos_ + i])) << (8 * i);
    }
    pos_ += bytes;
    return value;
  }

  fs::path path_;
  std::string data_;
  size_t pos_ = 0;
};

class BinaryWriter {
 public:
  explicit BinaryWriter(std::ostream& out) : out_(out) {}
  void U64(uint64_t v) { WriteLe(v, 8); }
  void U32(uint32_t v) { WriteLe(v, 4); }
  void I32(int32_t v) { WriteLe(static_cast<uint32_t>(v), 4); }
  void U8(uint8_t v) { WriteLe(v, 1); }
  void F64(double v) {
    uint64_t bits;
    std::memcpy(&bits, &v, sizeof(bits));
    U64(bits);
  }
  void CString(const std::string& s) { out_.write(s.c_str(), s.size() + 1); }

 private:
  void WriteLe(uint64_t v, int bytes) {
    char buf[8];
    for (int i = 0; i < bytes; ++i) buf[i] = static_cast<char>((v >> (8 * i)) & 0xff);
    out_.write(buf, bytes);
  }
  std::ostream& out_;
};

void CheckUnique(bool inserted, const fs::path& path, size_t offset, const std::string& what) {
  if (!inserted) {
    throw FormatError::AtOffset(path, static_cast<long long>(offset), "a unique " + what);
  }
}

}  // namespace

std::map<uint32_t, ColmapCamera> ReadColmapCamerasBinary(const fs::path& path) {
  BinaryReader r(path);
  const uint64_t n = r.Count(4 + 4 + 8 + 8, "the number of cameras");
  std::map<uint32_t, ColmapCamera> cameras;
  for (uint64_t i = 0; i < n; ++i) {
    const size_t at = r.pos();
    ColmapCamera cam;
    cam.camera_id = r.U32("camera_id");
    const size_t model_at = r.pos();
    cam.model_id = r.I32("model_id");
    const int num_params = ColmapNumParams(cam.model_id);
    if (num_params < 0) {
      r.Fail("a camera model id 0.." + std::to_string(kNumColmapCameraModels - 1) + ", got " +
                 std::to_string(cam.model_id),
             model_at);
    }
    const size_t size_at = r.pos();
    cam.width = r.U64("width");
    cam.height = r.U64("height");
    if (cam.width > kMaxColmapImageSide || cam.height > kMaxColmapImageSide) {
      r.Fail("width and height of at most " + std::to_string(kMaxColmapImageSide) + ", got " +
                 std::to_string(cam.width) + "x" + std::to_string(cam.height),
             size_at);
    }
    for (int k = 0; k < num_params; ++k) cam.params.push_back(r.F64("camera parameters"));
    CheckUnique(cameras.emplace(cam.camera_id, cam).second, path, at, "camera_id");
  }
  if (!r.AtEnd()) r.Fail("end of file after " + std::to_string(n) + " cameras");
  return cameras;
}

std::map<uint32_t, ColmapImage> ReadColmapImagesBinary(const fs::path& path) {
  BinaryReader r(path);
  const uint64_t n = r.Count(4 + 7 * 8 + 4 + 1 + 8, "the number of images");
  std::map<uint32_t, ColmapImage> images;
  for (uint64_t i = 0; i < n; ++i) {
    const size_t at = r.pos();
    ColmapImage im;
    im.image_id = r.U32("image_id");
    for (double& q : im.qvec) q = r.F64("qvec");
    for (double& t : im.tvec) t = r.F64("tvec");
    im.camera_id = r.U32("camera_id");
    im.name = r.CString("the image name");
    im.points2d.resize(r.Count(8 + 8 + 8, "the number of 2D points"));
    for (ColmapPoint2D& p : im.points2d) {
      p.x = r.F64("x");
      p.y = r.F64("y");
      const uint64_t id = r.U64("point3D_id");
      p.point3d_id = id == kInvalidPoint3DId ? -1 : static_cast<int64_t>(id);
    }
    CheckUnique(images.emplace(im.image_id, std::move(im)).second, path, at, "image_id");
  }
  if (!r.AtEnd()) r.Fail("end of file after " + std::to_string(n) + " images");
  return images;
}

std::map<uint64_t, ColmapPoint3D> ReadColmapPoints3DBinary(const fs::path& path) {
  BinaryReader r(path);
  const uint64_t n = r.Count(8 + 3 * 8 + 3 + 8 + 8, "the number of 3D points");
  std::map<uint64_t, ColmapPoint3D> points;
  for (uint64_t i = 0; i < n; ++i) {
    const size_t at = r.pos();
    ColmapPoint3D pt;
    pt.point3d_id = r.U64("point3D_id");
    for (int k = 0; k < 3; ++k) pt.xyz[k] = r.F64("xyz");
    for (uint8_t& c : pt.rgb) c = r.U8("rgb");
    pt.error = r.F64("error");
    pt.track.resize(r.Count(4 + 4, "the track length"));
    for (ColmapTrackElement& e : pt.track) {
      e.image_id = r.U32("track image_id");
      e.point2d_idx = r.U32("track point2D_idx");
    }
    CheckUnique(points.emplace(pt.point3d_id, std::move(pt)).second, path, at, "point3D_id");
  }
  if (!r.AtEnd()) r.Fail("end of file after " + std::to_string(n) + " points");
  return points;
}

ColmapModel ReadColmapModelBinary(const fs::path& dir) {
  ColmapModel model;
  model.cameras = ReadColmapCamerasBinary(dir / "cameras.bin");
  model.images = ReadColmapImagesBinary(dir / "images.bin");
  model.points3d = ReadColmapPoints3DBinary(dir / "points3D.bin");
  return model;
}

void WriteColmapModelBinary(const fs::path& dir, const ColmapModel& model) {
  CheckColmapParamCounts(model);
  WriteStreamAtomically(dir / "cameras.bin", [&](std::ostream& out) {
    BinaryWriter w(out);
    w.U64(model.cameras.size());
    for (const auto& [id, cam] : model.cameras) {
      w.U32(cam.camera_id);
      w.I32(cam.model_id);
      w.U64(cam.width);
      w.U64(cam.height);
      for (double p : cam.params) w.F64(p);
    }
  });
  WriteStreamAtomically(dir / "images.bin", [&](std::ostream& out) {
    BinaryWriter w(out);
    w.U64(model.images.size());
    for (const auto& [id, im] : model.images) {
      w.U32(im.image_id);
      for (double q : im.qvec) w.F64(q);
      for (double t : im.tvec) w.F64(t);
      w.U32(im.camera_id);
      w.CString(im.name);
      w.U64(im.points2d.size());
      for (const ColmapPoint2D& p : im.points2d) {
        w.F64(p.x);
        w.F64(p.y);
        w.U64(p.point3d_id < 0 ? kInvalidPoint3DId : static_cast<uint64_t>(p.point3d_id));
      }
    }
  });
  WriteStreamAtomically(dir / "points3D.bin", [&](std::ostream& out) {
    BinaryWriter w(out);
    w.U64(model.points3d.size());
    for (const auto& [id, pt] : model.points3d) {
      w.U64(pt.point3d_id);
      for (int k = 0; k < 3; ++k) w.F64(pt.xyz[k]);
      for (uint8_t c : pt.rgb) w.U8(c);
      w.F64(pt.error);
      w.U64(pt.track.size());
      for (const ColmapTrackElement& e : pt.track) {
        w.U32(e.image_id);
        w.U32(e.point2d_idx);
      }
    }
  });
}

}  // namespace m3vs::io
