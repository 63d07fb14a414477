#include "m3vs/io/colmap_model.h"

#include <Eigen/Geometry>

#include <charconv>
#include <cstdio>
#include <cstring>
#include <limits>
#include <ostream>
#include <sstream>
#include <utility>

#include "m3vs/io/text_tokens.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"

namespace m3vs::io {
namespace fs = std::filesystem;

namespace {

struct ModelInfo {
  const char* name;
  int num_params;
};

constexpr ModelInfo kModels[kNumColmapCameraModels] = {
    {"SIMPLE_PINHOLE", 3},  {"PINHOLE", 4},
    {"SIMPLE_RADIAL", 4},   {"RADIAL", 5},
    {"OPENCV", 8},          {"OPENCV_FISHEYE", 8},
    {"FULL_OPENCV", 12},    {"FOV", 5},
    {"SIMPLE_RADIAL_FISHEYE", 4}, {"RADIAL_FISHEYE", 5},
    {"THIN_PRISM_FISHEYE", 12},   {"RAD_TAN_THIN_PRISM_FISHEYE", 16},
    {"SIMPLE_DIVISION", 4}, {"DIVISION", 5},
    {"SIMPLE_FISHEYE", 3},  {"FISHEYE", 4},
    {"EUCM", 6},            {"EQUIRECTANGULAR", 2},
};

constexpr uint64_t kInvalidPoint3DId = std::numeric_limits<uint64_t>::max();

// ---- text parsing ----------------------------------------------------------------------------

// The whitespace-separated tokens of one line, with typed accessors that throw FormatError.
class LineTokens {
 public:
  LineTokens(const std::string& line, const fs::path& path, int line_no)
      : path_(path), line_no_(line_no) {
    std::istringstream in(line);
    std::string token;
    while (in >> token) tokens_.push_back(std::move(token));
  }
  size_t size() const { return tokens_.size(); }
  const std::string& Str(size_t i, const char* what) const {
    if (i >= tokens_.size()) Fail(std::string(what) + " (line has only " +
                                  std::to_string(tokens_.size()) + " fields)");
    return tokens_[i];
  }
  template <typename T>
  T Num(size_t i, const char* what) const {
    const std::string& s = Str(i, what);
    T value{};
    const char* begin = s.data();
    if (!s.empty() && s[0] == '+') ++begin;
    const auto [ptr, ec] = std::from_chars(begin, s.data() + s.size(), value);
    if (ec != std::errc() || ptr != s.data() + s.size()) Fail(std::string(what) + ", got '" + s + "'");
    return value;
  }
  [[noreturn]] void Fail(const std::string& expected) const {
    throw FormatError(path_, line_no_, expected);
  }

 private:
  fs::path path_;
  int line_no_;
  std::vector<std::string> tokens_;
};

// Lines of a text file with 1-based numbers.
std::vector<std::string> ReadLines(const fs::path& path) {
  const std::string text = ReadFileToString(path);
  std::vector<std::string> lines;
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    lines.push_back(line);
  }
  return lines;
}

bool IsSkippable(const std::string& line) {
  const size_t first = line.find_first_not_of(" \t");
  return first == std::string::npos || line[first] == '#';
}

// ---- binary parsing --------------------------------------------------------------------------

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
      throw FormatError::AtOffset(path_, static_cast<long long>(at),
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

void CheckUnique(bool inserted, const fs::path& path, int line, size_t offset,
                 const std::string& what) {
  if (inserted) return;
  if (line > 0) throw FormatError(path, line, "a unique " + what);
  throw FormatError::AtOffset(path, static_cast<long long>(offset), "a unique " + what);
}

}  // namespace

int ColmapNumParams(int model_id) {
  return model_id >= 0 && model_id < kNumColmapCameraModels ? kModels[model_id].num_params : -1;
}

std::string ColmapModelName(int model_id) {
  return model_id >= 0 && model_id < kNumColmapCameraModels ? kModels[model_id].name : "";
}

std::optional<int> ColmapModelIdFromName(const std::string& name) {
  for (int i = 0; i < kNumColmapCameraModels; ++i) {
    if (name == kModels[i].name) return i;
  }
  return std::nullopt;
}

bool ColmapCamera::operator==(const ColmapCamera& o) const {
  return camera_id == o.camera_id && model_id == o.model_id && width == o.width &&
         height == o.height && params == o.params;
}
bool ColmapPoint2D::operator==(const ColmapPoint2D& o) const {
  return x == o.x && y == o.y && point3d_id == o.point3d_id;
}
bool ColmapImage::operator==(const ColmapImage& o) const {
  return image_id == o.image_id && qvec == o.qvec && tvec == o.tvec && camera_id == o.camera_id &&
         name == o.name && points2d == o.points2d;
}
bool ColmapTrackElement::operator==(const ColmapTrackElement& o) const {
  return image_id == o.image_id && point2d_idx == o.point2d_idx;
}
bool ColmapPoint3D::operator==(const ColmapPoint3D& o) const {
  return point3d_id == o.point3d_id && xyz == o.xyz && rgb == o.rgb && error == o.error &&
         track == o.track;
}
bool ColmapModel::operator==(const ColmapModel& o) const {
  return cameras == o.cameras && images == o.images && points3d == o.points3d;
}

Eigen::Matrix3d ColmapImage::Rotation() const {
  Eigen::Quaterniond q(qvec[0], qvec[1], qvec[2], qvec[3]);
  return q.normalized().toRotationMatrix();
}

Eigen::Matrix4d ColmapImage::CamFromWorld() const {
  Eigen::Matrix4d E = Eigen::Matrix4d::Identity();
  E.topLeftCorner<3, 3>() = Rotation();
  E.topRightCorner<3, 1>() = Eigen::Vector3d(tvec[0], tvec[1], tvec[2]);
  return E;
}

Eigen::Vector3d ColmapImage::Center() const {
  return -Rotation().transpose() * Eigen::Vector3d(tvec[0], tvec[1], tvec[2]);
}

// ---- text ------------------------------------------------------------------------------------

std::map<uint32_t, ColmapCamera> ReadColmapCamerasText(const fs::path& path) {
  const std::vector<std::string> lines = ReadLines(path);
  std::map<uint32_t, ColmapCamera> cameras;
  for (size_t i = 0; i < lines.size(); ++i) {
    if (IsSkippable(lines[i])) continue;
    const int line_no = static_cast<int>(i) + 1;
    const LineTokens t(lines[i], path, line_no);
    ColmapCamera cam;
    cam.camera_id = t.Num<uint32_t>(0, "CAMERA_ID (uint32)");
    const std::string& model = t.Str(1, "MODEL");
    std::optional<int> id = ColmapModelIdFromName(model);
    if (!id) {
      int numeric = -1;
      const auto [p, ec] = std::from_chars(model.data(), model.data() + model.size(), numeric);
      if (ec == std::errc() && p == model.data() + model.size() && ColmapNumParams(numeric) > 0) {
        id = numeric;
      }
    }
    if (!id) t.Fail("a COLMAP camera model name (SIMPLE_PINHOLE, PINHOLE, ...), got '" + model + "'");
    cam.model_id = *id;
    cam.width = t.Num<uint64_t>(2, "WIDTH");
    cam.height = t.Num<uint64_t>(3, "HEIGHT");
    const size_t n = ColmapNumParams(cam.model_id);
    if (t.size() != 4 + n) {
      t.Fail(std::to_string(n) + " parameters for " + ColmapModelName(cam.model_id) + ", got " +
             std::to_string(t.size() < 4 ? 0 : t.size() - 4));
    }
    for (size_t k = 0; k < n; ++k) cam.params.push_back(t.Num<double>(4 + k, "a parameter"));
    CheckUnique(cameras.emplace(cam.camera_id, cam).second, path, line_no, 0, "CAMERA_ID");
  }
  return cameras;
}

std::map<uint32_t, ColmapImage> ReadColmapImagesText(const fs::path& path) {
  const std::vector<std::string> lines = ReadLines(path);
  std::map<uint32_t, ColmapImage> images;
  for (size_t i = 0; i < lines.size(); ++i) {
    if (IsSkippable(lines[i])) continue;
    const int line_no = static_cast<int>(i) + 1;
    const LineTokens t(lines[i], path, line_no);
    ColmapImage im;
    im.image_id = t.Num<uint32_t>(0, "IMAGE_ID (uint32)");
    for (int k = 0; k < 4; ++k) im.qvec[k] = t.Num<double>(1 + k, "QW QX QY QZ");
    for (int k = 0; k < 3; ++k) im.tvec[k] = t.Num<double>(5 + k, "TX TY TZ");
    im.camera_id = t.Num<uint32_t>(8, "CAMERA_ID");
    // The name is the rest of the line (COLMAP allows no spaces in it, but be lenient).
    t.Str(9, "NAME");
    const std::string& line = lines[i];
    size_t name_pos = 0;
    for (size_t skipped = 0, p = 0; skipped < 9; ++skipped) {
      p = line.find_first_not_of(" \t", p);
      p = line.find_first_of(" \t", p);
      name_pos = line.find_first_not_of(" \t", p);
    }
    im.name = line.substr(name_pos);
    im.name.erase(im.name.find_last_not_of(" \t") + 1);
    // Line 2 (possibly empty): X Y POINT3D_ID triplets.
    if (i + 1 >= lines.size()) {
      throw FormatError(path, line_no + 1, "the POINTS2D line of image " +
                                               std::to_string(im.image_id) + " (file truncated)");
    }
    ++i;
    const LineTokens p(lines[i], path, line_no + 1);
    if (p.size() % 3 != 0) p.Fail("X Y POINT3D_ID triplets (" + std::to_string(p.size()) + " fields)");
    im.points2d.resize(p.size() / 3);
    for (size_t k = 0; k < im.points2d.size(); ++k) {
      im.points2d[k].x = p.Num<double>(3 * k, "X");
      im.points2d[k].y = p.Num<double>(3 * k + 1, "Y");
      im.points2d[k].point3d_id = p.Num<int64_t>(3 * k + 2, "POINT3D_ID (int64, -1 = none)");
      if (im.points2d[k].point3d_id < -1) p.Fail("POINT3D_ID >= -1");
    }
    CheckUnique(images.emplace(im.image_id, std::move(im)).second, path, line_no, 0, "IMAGE_ID");
  }
  return images;
}

std::map<uint64_t, ColmapPoint3D> ReadColmapPoints3DText(const fs::path& path) {
  const std::vector<std::string> lines = ReadLines(path);
  std::map<uint64_t, ColmapPoint3D> points;
  for (size_t i = 0; i < lines.size(); ++i) {
    if (IsSkippable(lines[i])) continue;
    const int line_no = static_cast<int>(i) + 1;
    const LineTokens t(lines[i], path, line_no);
    ColmapPoint3D pt;
    pt.point3d_id = t.Num<uint64_t>(0, "POINT3D_ID (uint64)");
    for (int k = 0; k < 3; ++k) pt.xyz[k] = t.Num<double>(1 + k, "X Y Z");
    for (int k = 0; k < 3; ++k) {
      const unsigned c = t.Num<unsigned>(4 + k, "R G B");
      if (c > 255) t.Fail("R G B in 0..255");
      pt.rgb[k] = static_cast<uint8_t>(c);
    }
    pt.error = t.Num<double>(7, "ERROR");
    if ((t.size() - 8) % 2 != 0) t.Fail("(IMAGE_ID POINT2D_IDX) pairs after ERROR");
    pt.track.resize((t.size() - 8) / 2);
    for (size_t k = 0; k < pt.track.size(); ++k) {
      pt.track[k].image_id = t.Num<uint32_t>(8 + 2 * k, "IMAGE_ID");
      pt.track[k].point2d_idx = t.Num<uint32_t>(9 + 2 * k, "POINT2D_IDX");
    }
    CheckUnique(points.emplace(pt.point3d_id, std::move(pt)).second, path, line_no, 0,
                "POINT3D_ID");
  }
  return points;
}

// ---- binary ----------------------------------------------------------------------------------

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
    cam.width = r.U64("width");
    cam.height = r.U64("height");
    for (int k = 0; k < num_params; ++k) cam.params.push_back(r.F64("camera parameters"));
    CheckUnique(cameras.emplace(cam.camera_id, cam).second, path, 0, at, "camera_id");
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
    CheckUnique(images.emplace(im.image_id, std::move(im)).second, path, 0, at, "image_id");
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
    CheckUnique(points.emplace(pt.point3d_id, std::move(pt)).second, path, 0, at, "point3D_id");
  }
  if (!r.AtEnd()) r.Fail("end of file after " + std::to_string(n) + " points");
  return points;
}

// ---- whole models ----------------------------------------------------------------------------

namespace {

bool HasAll(const fs::path& dir, const char* ext) {
  for (const char* stem : {"cameras", "images", "points3D"}) {
    if (!fs::is_regular_file(dir / (std::string(stem) + ext))) return false;
  }
  return true;
}

}  // namespace

ColmapFormat DetectColmapFormat(const fs::path& dir, fs::path* model_dir) {
  for (const fs::path& d : {dir, dir / "0"}) {
    for (const auto& [ext, format] : {std::pair{".bin", ColmapFormat::kBinary},
                                      std::pair{".txt", ColmapFormat::kText}}) {
      if (HasAll(d, ext)) {
        if (model_dir) *model_dir = d;
        return format;
      }
    }
  }
  if (!fs::is_directory(dir)) throw IoError(dir, "not a directory (expected a COLMAP model)");
  throw IoError(dir,
                "no COLMAP model: expected cameras, images and points3D as .bin or .txt (here or "
                "in 0/)");
}

ColmapModel ReadColmapModelText(const fs::path& dir) {
  ColmapModel model;
  model.cameras = ReadColmapCamerasText(dir / "cameras.txt");
  model.images = ReadColmapImagesText(dir / "images.txt");
  model.points3d = ReadColmapPoints3DText(dir / "points3D.txt");
  return model;
}

ColmapModel ReadColmapModelBinary(const fs::path& dir) {
  ColmapModel model;
  model.cameras = ReadColmapCamerasBinary(dir / "cameras.bin");
  model.images = ReadColmapImagesBinary(dir / "images.bin");
  model.points3d = ReadColmapPoints3DBinary(dir / "points3D.bin");
  return model;
}

ColmapModel ReadColmapModel(const fs::path& dir) {
  fs::path model_dir;
  return DetectColmapFormat(dir, &model_dir) == ColmapFormat::kBinary
             ? ReadColmapModelBinary(model_dir)
             : ReadColmapModelText(model_dir);
}

void WriteColmapModel(const fs::path& dir, const ColmapModel& model, ColmapFormat format) {
  for (const auto& [id, cam] : model.cameras) {
    if (ColmapNumParams(cam.model_id) != static_cast<int>(cam.params.size())) {
      throw InvalidArgument("camera " + std::to_string(id) + ": model id " +
                            std::to_string(cam.model_id) + " needs " +
                            std::to_string(ColmapNumParams(cam.model_id)) + " parameters, has " +
                            std::to_string(cam.params.size()));
    }
  }
  if (format == ColmapFormat::kBinary) {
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
    return;
  }
  WriteStreamAtomically(dir / "cameras.txt", [&](std::ostream& out) {
    out << "# Camera list with one line of data per camera:\n"
        << "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
        << "# Number of cameras: " << model.cameras.size() << "\n";
    for (const auto& [id, cam] : model.cameras) {
      out << cam.camera_id << ' ' << ColmapModelName(cam.model_id) << ' ' << cam.width << ' '
          << cam.height;
      for (double p : cam.params) out << ' ' << FormatDouble(p);
      out << '\n';
    }
  });
  WriteStreamAtomically(dir / "images.txt", [&](std::ostream& out) {
    out << "# Image list with two lines of data per image:\n"
        << "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n"
        << "#   POINTS2D[] as (X, Y, POINT3D_ID)\n"
        << "# Number of images: " << model.images.size() << "\n";
    for (const auto& [id, im] : model.images) {
      out << im.image_id;
      for (double q : im.qvec) out << ' ' << FormatDouble(q);
      for (double t : im.tvec) out << ' ' << FormatDouble(t);
      out << ' ' << im.camera_id << ' ' << im.name << '\n';
      for (size_t k = 0; k < im.points2d.size(); ++k) {
        const ColmapPoint2D& p = im.points2d[k];
        out << (k ? " " : "") << FormatDouble(p.x) << ' ' << FormatDouble(p.y) << ' '
            << p.point3d_id;
      }
      out << '\n';
    }
  });
  WriteStreamAtomically(dir / "points3D.txt", [&](std::ostream& out) {
    out << "# 3D point list with one line of data per point:\n"
        << "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n"
        << "# Number of points: " << model.points3d.size() << "\n";
    for (const auto& [id, pt] : model.points3d) {
      out << pt.point3d_id;
      for (int k = 0; k < 3; ++k) out << ' ' << FormatDouble(pt.xyz[k]);
      for (uint8_t c : pt.rgb) out << ' ' << static_cast<int>(c);
      out << ' ' << FormatDouble(pt.error);
      for (const ColmapTrackElement& e : pt.track) out << ' ' << e.image_id << ' ' << e.point2d_idx;
      out << '\n';
    }
  });
}

}  // namespace m3vs::io
