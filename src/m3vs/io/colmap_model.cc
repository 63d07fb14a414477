// The text half of colmap_model.h plus the shared parts; colmap_model_binary.cc has the .bin
// readers and writer.
#include "m3vs/io/colmap_model.h"

#include <Eigen/Geometry>
#include <charconv>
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
    {"SIMPLE_PINHOLE", 3},
    {"PINHOLE", 4},
    {"SIMPLE_RADIAL", 4},
    {"RADIAL", 5},
    {"OPENCV", 8},
    {"OPENCV_FISHEYE", 8},
    {"FULL_OPENCV", 12},
    {"FOV", 5},
    {"SIMPLE_RADIAL_FISHEYE", 4},
    {"RADIAL_FISHEYE", 5},
    {"THIN_PRISM_FISHEYE", 12},
    {"RAD_TAN_THIN_PRISM_FISHEYE", 16},
    {"SIMPLE_DIVISION", 4},
    {"DIVISION", 5},
    {"SIMPLE_FISHEYE", 3},
    {"FISHEYE", 4},
    {"EUCM", 6},
    {"EQUIRECTANGULAR", 2},
};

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
    if (i >= tokens_.size())
      Fail(std::string(what) + " (line has only " + std::to_string(tokens_.size()) + " fields)");
    return tokens_[i];
  }
  template <typename T>
  T Num(size_t i, const char* what) const {
    const std::string& s = Str(i, what);
    T value{};
    const char* begin = s.data();
    if (!s.empty() && s[0] == '+') ++begin;
    const auto [ptr, ec] = std::from_chars(begin, s.data() + s.size(), value);
    if (ec != std::errc() || ptr != s.data() + s.size())
      Fail(std::string(what) + ", got '" + s + "'");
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

void CheckUnique(bool inserted, const fs::path& path, int line, const std::string& what) {
  if (!inserted) throw FormatError(path, line, "a unique " + what);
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
    if (!id)
      t.Fail("a COLMAP camera model name (SIMPLE_PINHOLE, PINHOLE, ...), got '" + model + "'");
    cam.model_id = *id;
    cam.width = t.Num<uint64_t>(2, "WIDTH");
    cam.height = t.Num<uint64_t>(3, "HEIGHT");
    if (cam.width > kMaxColmapImageSide || cam.height > kMaxColmapImageSide) {
      t.Fail("WIDTH and HEIGHT of at most " + std::to_string(kMaxColmapImageSide) + ", got " +
             std::to_string(cam.width) + "x" + std::to_string(cam.height));
    }
    const size_t n = ColmapNumParams(cam.model_id);
    if (t.size() != 4 + n) {
      t.Fail(std::to_string(n) + " parameters for " + ColmapModelName(cam.model_id) + ", got " +
             std::to_string(t.size() < 4 ? 0 : t.size() - 4));
    }
    for (size_t k = 0; k < n; ++k) cam.params.push_back(t.Num<double>(4 + k, "a parameter"));
    CheckUnique(cameras.emplace(cam.camera_id, cam).second, path, line_no, "CAMERA_ID");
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
    // The separators of LineTokens (operator>>: isspace), or a \f between fields leaves name_pos
    // at npos (found by fuzz/fuzz_colmap_text).
    const char* const ws = " \t\n\v\f\r";
    size_t name_pos = 0;
    for (size_t skipped = 0, p = 0; skipped < 9; ++skipped) {
      p = line.find_first_not_of(ws, p);
      p = line.find_first_of(ws, p);
      name_pos = line.find_first_not_of(ws, p);
    }
    im.name = line.substr(name_pos);
    im.name.erase(im.name.find_last_not_of(ws) + 1);
    // Line 2 (possibly empty): X Y POINT3D_ID triplets.
    if (i + 1 >= lines.size()) {
      throw FormatError(
          path,
          line_no + 1,
          "the POINTS2D line of image " + std::to_string(im.image_id) + " (file truncated)");
    }
    ++i;
    const LineTokens p(lines[i], path, line_no + 1);
    if (p.size() % 3 != 0)
      p.Fail("X Y POINT3D_ID triplets (" + std::to_string(p.size()) + " fields)");
    im.points2d.resize(p.size() / 3);
    for (size_t k = 0; k < im.points2d.size(); ++k) {
      im.points2d[k].x = p.Num<double>(3 * k, "X");
      im.points2d[k].y = p.Num<double>(3 * k + 1, "Y");
      im.points2d[k].point3d_id = p.Num<int64_t>(3 * k + 2, "POINT3D_ID (int64, -1 = none)");
      if (im.points2d[k].point3d_id < -1) p.Fail("POINT3D_ID >= -1");
    }
    CheckUnique(images.emplace(im.image_id, std::move(im)).second, path, line_no, "IMAGE_ID");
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
    CheckUnique(points.emplace(pt.point3d_id, std::move(pt)).second, path, line_no, "POINT3D_ID");
  }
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
    for (const auto& [ext, format] :
         {std::pair{".bin", ColmapFormat::kBinary}, std::pair{".txt", ColmapFormat::kText}}) {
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

ColmapModel ReadColmapModel(const fs::path& dir) {
  fs::path model_dir;
  return DetectColmapFormat(dir, &model_dir) == ColmapFormat::kBinary
             ? ReadColmapModelBinary(model_dir)
             : ReadColmapModelText(model_dir);
}

void CheckColmapParamCounts(const ColmapModel& model) {
  for (const auto& [id, cam] : model.cameras) {
    if (ColmapNumParams(cam.model_id) != static_cast<int>(cam.params.size())) {
      throw InvalidArgument("camera " + std::to_string(id) + ": model id " +
                            std::to_string(cam.model_id) + " needs " +
                            std::to_string(ColmapNumParams(cam.model_id)) + " parameters, has " +
                            std::to_string(cam.params.size()));
    }
  }
}

void WriteColmapModelText(const fs::path& dir, const ColmapModel& model) {
  CheckColmapParamCounts(model);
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

void WriteColmapModel(const fs::path& dir, const ColmapModel& model, ColmapFormat format) {
  if (format == ColmapFormat::kBinary) {
    WriteColmapModelBinary(dir, model);
  } else {
    WriteColmapModelText(dir, model);
  }
}

}  // namespace m3vs::io
