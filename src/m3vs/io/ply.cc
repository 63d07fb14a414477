#include "m3vs/io/ply.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "m3vs/io/text_tokens.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"

namespace m3vs::io {

namespace fs = std::filesystem;

namespace {

static_assert(sizeof(float) == 4, "PLY float must be 32-bit");
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "the PLY reader/writer assumes a little-endian host"
#endif

enum class PlyType { kInt8, kUInt8, kInt16, kUInt16, kInt32, kUInt32, kFloat32, kFloat64 };

std::optional<PlyType> ParseType(const std::string& name) {
  if (name == "char" || name == "int8") return PlyType::kInt8;
  if (name == "uchar" || name == "uint8") return PlyType::kUInt8;
  if (name == "short" || name == "int16") return PlyType::kInt16;
  if (name == "ushort" || name == "uint16") return PlyType::kUInt16;
  if (name == "int" || name == "int32") return PlyType::kInt32;
  if (name == "uint" || name == "uint32") return PlyType::kUInt32;
  if (name == "float" || name == "float32") return PlyType::kFloat32;
  if (name == "double" || name == "float64") return PlyType::kFloat64;
  return std::nullopt;
}

int TypeSize(PlyType type) {
  switch (type) {
    case PlyType::kInt8:
    case PlyType::kUInt8:
      return 1;
    case PlyType::kInt16:
    case PlyType::kUInt16:
      return 2;
    case PlyType::kInt32:
    case PlyType::kUInt32:
    case PlyType::kFloat32:
      return 4;
    case PlyType::kFloat64:
      return 8;
  }
  return 0;
}

bool IsFloatType(PlyType type) { return type == PlyType::kFloat32 || type == PlyType::kFloat64; }

struct Property {
  std::string name;
  PlyType type = PlyType::kFloat32;
  bool is_list = false;
  PlyType count_type = PlyType::kUInt8;
};

struct Element {
  std::string name;
  int64_t count = 0;
  std::vector<Property> properties;
  int header_line = 0;

  bool HasLists() const {
    return std::any_of(
        properties.begin(), properties.end(), [](const Property& p) { return p.is_list; });
  }
  int64_t FixedRecordBytes() const {
    int64_t bytes = 0;
    for (const Property& p : properties) bytes += TypeSize(p.is_list ? p.count_type : p.type);
    return bytes;  // the exact size without lists; a lower bound with lists
  }
};

enum class PlyFormat { kAscii, kBinaryLittleEndian };

struct Header {
  PlyFormat format = PlyFormat::kAscii;
  std::vector<Element> elements;
  uint64_t data_offset = 0;
  int lines = 0;
};

std::vector<std::string> SplitWords(const std::string& line) {
  std::istringstream ss(line);
  std::vector<std::string> words;
  std::string w;
  while (ss >> w) words.push_back(w);
  return words;
}

Header ParseHeader(std::istream& in, const fs::path& path, uint64_t file_size) {
  Header header;
  std::string line;
  bool have_format = false;
  constexpr int kMaxHeaderLines = 10000;
  while (true) {
    if (header.lines >= kMaxHeaderLines) {
      throw FormatError(path, header.lines, "no 'end_header' in the first 10000 lines");
    }
    if (!std::getline(in, line)) {
      throw FormatError(path, header.lines, "truncated PLY header, expected 'end_header'");
    }
    ++header.lines;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    const int n = header.lines;
    if (n == 1) {
      if (line != "ply") throw FormatError(path, 1, "expected PLY magic 'ply'");
      continue;
    }
    const std::vector<std::string> w = SplitWords(line);
    if (w.empty() || w[0] == "comment" || w[0] == "obj_info") continue;
    if (w[0] == "format") {
      if (w.size() != 3) throw FormatError(path, n, "expected 'format <type> 1.0'");
      if (w[1] == "ascii") {
        header.format = PlyFormat::kAscii;
      } else if (w[1] == "binary_little_endian") {
        header.format = PlyFormat::kBinaryLittleEndian;
      } else if (w[1] == "binary_big_endian") {
        throw FormatError(path,
                          n,
                          "binary_big_endian PLY is unsupported (expected ascii or "
                          "binary_little_endian)");
      } else {
        throw FormatError(path, n, "unknown PLY format '" + w[1] + "'");
      }
      have_format = true;
    } else if (w[0] == "element") {
      int64_t count = 0;
      if (w.size() != 3 || !ParseInt64(w[2], &count) || count < 0) {
        throw FormatError(path, n, "expected 'element <name> <count>' with a count >= 0");
      }
      // Every record takes at least one byte, so a count above the file size is a lie.
      if (static_cast<uint64_t>(count) > file_size) {
        throw FormatError(path,
                          n,
                          "element '" + w[1] + "' declares " + w[2] +
                              " records, more than the file size (" + std::to_string(file_size) +
                              " bytes)");
      }
      header.elements.push_back({w[1], count, {}, n});
    } else if (w[0] == "property") {
      if (header.elements.empty()) throw FormatError(path, n, "property before any element");
      Property p;
      if (w.size() == 5 && w[1] == "list") {
        const auto count_type = ParseType(w[2]);
        const auto type = ParseType(w[3]);
        if (!count_type || !type || IsFloatType(*count_type)) {
          throw FormatError(path, n, "expected 'property list <int type> <type> <name>'");
        }
        p = {w[4], *type, true, *count_type};
      } else if (w.size() == 3) {
        const auto type = ParseType(w[1]);
        if (!type) throw FormatError(path, n, "unknown property type '" + w[1] + "'");
        p = {w[2], *type, false, PlyType::kUInt8};
      } else {
        throw FormatError(path, n, "expected 'property <type> <name>'");
      }
      header.elements.back().properties.push_back(p);
    } else if (w[0] == "end_header") {
      break;
    } else {
      throw FormatError(path, n, "unexpected header keyword '" + w[0] + "'");
    }
  }
  if (!have_format) throw FormatError(path, 2, "missing 'format' line");
  header.data_offset = static_cast<uint64_t>(in.tellg());
  return header;
}

// Buffered binary reader over an istream; throws FormatError at the end of the data.
class BinaryReader {
 public:
  BinaryReader(std::istream& in, const fs::path& path, uint64_t offset)
      : in_(in), path_(path), offset_(offset) {}

  void Read(void* dst, size_t n) {
    auto* out = static_cast<char*>(dst);
    while (n > 0) {
      if (pos_ == size_) Fill();
      const size_t k = std::min(n, size_ - pos_);
      std::memcpy(out, buffer_.data() + pos_, k);
      pos_ += k;
      out += k;
      n -= k;
      offset_ += k;
    }
  }

  double ReadValue(PlyType type) {
    unsigned char b[8];
    Read(b, TypeSize(type));
    switch (type) {
      case PlyType::kInt8:
        return static_cast<int8_t>(b[0]);
      case PlyType::kUInt8:
        return b[0];
      case PlyType::kInt16: {
        int16_t v;
        std::memcpy(&v, b, 2);
        return v;
      }
      case PlyType::kUInt16: {
        uint16_t v;
        std::memcpy(&v, b, 2);
        return v;
      }
      case PlyType::kInt32: {
        int32_t v;
        std::memcpy(&v, b, 4);
        return v;
      }
      case PlyType::kUInt32: {
        uint32_t v;
        std::memcpy(&v, b, 4);
        return v;
      }
      case PlyType::kFloat32: {
        float v;
        std::memcpy(&v, b, 4);
        return v;
      }
      case PlyType::kFloat64: {
        double v;
        std::memcpy(&v, b, 8);
        return v;
      }
    }
    return 0.0;
  }

  uint64_t offset() const { return offset_; }

 private:
  void Fill() {
    buffer_.resize(1 << 20);
    in_.read(buffer_.data(), static_cast<std::streamsize>(buffer_.size()));
    size_ = static_cast<size_t>(in_.gcount());
    pos_ = 0;
    if (size_ == 0) {
      throw FormatError::AtOffset(path_,
                                  static_cast<long long>(offset_),
                                  "truncated PLY data (fewer records than declared)");
    }
  }

  std::istream& in_;
  const fs::path& path_;
  uint64_t offset_ = 0;
  std::vector<char> buffer_;
  size_t pos_ = 0, size_ = 0;
};

// Token reader for ASCII bodies, with line numbers.
class AsciiReader {
 public:
  AsciiReader(std::istream& in, const fs::path& path, int line)
      : in_(in), path_(path), line_(line + 1) {}

  double ReadValue(PlyType type) {
    std::string token;
    int c;
    while ((c = in_.get()) != EOF && std::isspace(c)) line_ += (c == '\n');
    if (c == EOF) {
      throw FormatError(
          path_, last_token_line_, "truncated PLY data (fewer records than declared)");
    }
    last_token_line_ = line_;
    token.push_back(static_cast<char>(c));
    while ((c = in_.peek()) != EOF && !std::isspace(c) && token.size() < 64) {
      token.push_back(static_cast<char>(in_.get()));
    }
    double value = 0.0;
    bool ok = false;
    if (IsFloatType(type)) {
      // Non-finite values ("nan", "inf") are legal PLY data; keep them.
      char* end = nullptr;
      value = std::strtod(token.c_str(), &end);
      ok = end == token.c_str() + token.size();
    } else {
      int64_t i = 0;
      ok = ParseInt64(token, &i);
      value = static_cast<double>(i);
    }
    if (!ok) throw FormatError(path_, line_, "expected a number, found '" + token + "'");
    return value;
  }

 private:
  std::istream& in_;
  const fs::path& path_;
  int line_;
  int last_token_line_ = line_;
};

template <typename Reader>
void SkipElement(Reader& reader, const Element& element) {
  for (int64_t i = 0; i < element.count; ++i) {
    for (const Property& p : element.properties) {
      if (p.is_list) {
        const double n = reader.ReadValue(p.count_type);
        for (int64_t k = 0; k < static_cast<int64_t>(n); ++k) reader.ReadValue(p.type);
      } else {
        reader.ReadValue(p.type);
      }
    }
  }
}

uint8_t ToColor(double v, PlyType type) {
  if (IsFloatType(type)) v *= 255.0;  // float colours are in [0, 1]
  if (!(v > 0.0)) return 0;
  return static_cast<uint8_t>(std::min(255.0, std::round(v)));
}

template <typename Reader>
void ReadVertices(Reader& reader,
                  const Element& element,
                  const fs::path& path,
                  uint64_t bytes_left,
                  PointCloud* cloud) {
  auto find = [&](std::initializer_list<const char*> names) -> int {
    for (size_t i = 0; i < element.properties.size(); ++i) {
      for (const char* n : names) {
        if (element.properties[i].name == n && !element.properties[i].is_list) return int(i);
      }
    }
    return -1;
  };
  const int ix = find({"x"}), iy = find({"y"}), iz = find({"z"});
  if (ix < 0 || iy < 0 || iz < 0) {
    throw FormatError(path, element.header_line, "vertex element has no x, y, z properties");
  }
  const int inx = find({"nx"}), iny = find({"ny"}), inz = find({"nz"});
  const int ir = find({"red", "r", "diffuse_red"}), ig = find({"green", "g", "diffuse_green"}),
            ib = find({"blue", "b", "diffuse_blue"});
  const bool normals = inx >= 0 && iny >= 0 && inz >= 0;
  const bool colors = ir >= 0 && ig >= 0 && ib >= 0;
  // Never reserve more than the remaining bytes can hold.
  const int64_t min_bytes = std::max<int64_t>(1, element.FixedRecordBytes());
  const int64_t reserve = std::min<int64_t>(element.count, bytes_left / min_bytes);
  cloud->points.reserve(reserve);
  if (normals) cloud->normals.reserve(reserve);
  if (colors) cloud->colors.reserve(reserve);
  std::vector<double> values(element.properties.size());
  for (int64_t i = 0; i < element.count; ++i) {
    for (size_t k = 0; k < element.properties.size(); ++k) {
      const Property& p = element.properties[k];
      if (p.is_list) {
        const double n = reader.ReadValue(p.count_type);
        for (int64_t j = 0; j < static_cast<int64_t>(n); ++j) reader.ReadValue(p.type);
      } else {
        values[k] = reader.ReadValue(p.type);
      }
    }
    cloud->points.emplace_back(values[ix], values[iy], values[iz]);
    if (normals) cloud->normals.emplace_back(values[inx], values[iny], values[inz]);
    if (colors) {
      const auto& ps = element.properties;
      cloud->colors.push_back({ToColor(values[ir], ps[ir].type),
                               ToColor(values[ig], ps[ig].type),
                               ToColor(values[ib], ps[ib].type)});
    }
  }
}

}  // namespace

PointCloud ReadPly(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw IoError(path, fs::exists(path) ? "cannot open for reading" : "no such file");
  std::error_code ec;
  const uint64_t file_size = fs::file_size(path, ec);
  if (ec) throw IoError(path, "cannot get the file size: " + ec.message());
  const Header header = ParseHeader(in, path, file_size);
  const uint64_t bytes_left = file_size - std::min(file_size, header.data_offset);

  auto vertex = std::find_if(header.elements.begin(), header.elements.end(), [](const Element& e) {
    return e.name == "vertex";
  });
  if (vertex == header.elements.end()) {
    throw FormatError(path, header.lines, "no 'vertex' element in the PLY header");
  }
  PointCloud cloud;
  if (header.format == PlyFormat::kBinaryLittleEndian) {
    // Elements without lists have a fixed size: check the declared counts against the file.
    uint64_t needed = 0;
    for (auto e = header.elements.begin(); e <= vertex; ++e) {
      needed += static_cast<uint64_t>(e->count) * static_cast<uint64_t>(e->FixedRecordBytes());
    }
    if (needed > bytes_left) {
      throw FormatError(path,
                        vertex->header_line,
                        "declared element counts need at least " + std::to_string(needed) +
                            " bytes but the file has " + std::to_string(bytes_left) +
                            " after the header (truncated?)");
    }
    BinaryReader reader(in, path, header.data_offset);
    for (auto e = header.elements.begin(); e != vertex; ++e) SkipElement(reader, *e);
    ReadVertices(reader, *vertex, path, bytes_left, &cloud);
  } else {
    AsciiReader reader(in, path, header.lines);
    for (auto e = header.elements.begin(); e != vertex; ++e) SkipElement(reader, *e);
    // Each ASCII value takes at least two bytes ("0 ").
    ReadVertices(reader, *vertex, path, bytes_left / 2, &cloud);
  }
  return cloud;
}

void WritePly(const fs::path& path, const PointCloud& cloud) {
  const size_t n = cloud.points.size();
  CheckArg(cloud.normals.empty() || cloud.normals.size() == n,
           "WritePly(" + path.string() + "): normals must be empty or one per point");
  CheckArg(cloud.colors.empty() || cloud.colors.size() == n,
           "WritePly(" + path.string() + "): colors must be empty or one per point");
  const bool normals = !cloud.normals.empty();
  const bool colors = !cloud.colors.empty();
  std::string header = "ply\nformat binary_little_endian 1.0\nelement vertex " + std::to_string(n) +
                       "\nproperty float x\nproperty float y\nproperty float z\n";
  if (normals) header += "property float nx\nproperty float ny\nproperty float nz\n";
  if (colors) header += "property uchar red\nproperty uchar green\nproperty uchar blue\n";
  header += "end_header\n";
  const size_t record = 12 + (normals ? 12 : 0) + (colors ? 3 : 0);
  WriteStreamAtomically(path, [&](std::ostream& out) {
    out.write(header.data(), static_cast<std::streamsize>(header.size()));
    constexpr size_t kChunk = 1 << 16;
    std::vector<char> buffer(kChunk * record);
    for (size_t begin = 0; begin < n; begin += kChunk) {
      const size_t end = std::min(n, begin + kChunk);
      char* p = buffer.data();
      for (size_t i = begin; i < end; ++i) {
        std::memcpy(p, cloud.points[i].data(), 12);
        p += 12;
        if (normals) {
          std::memcpy(p, cloud.normals[i].data(), 12);
          p += 12;
        }
        if (colors) {
          std::memcpy(p, cloud.colors[i].data(), 3);
          p += 3;
        }
      }
      out.write(buffer.data(), p - buffer.data());
    }
  });
}

}  // namespace m3vs::io
