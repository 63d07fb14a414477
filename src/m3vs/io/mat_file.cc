#include "m3vs/io/mat_file.h"

#include <matio.h>
#include <zlib.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <fstream>
#include <memory>
#include <mutex>
#include <string>

#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"

namespace m3vs::io {

namespace fs = std::filesystem;

namespace {

// matio reports problems through its log function; keep the last message for our errors instead
// of letting it print to stderr.
thread_local std::string last_matio_message;

void MatioLog(int /*level*/, char* message) {
  if (message) last_matio_message = message;
}

void InstallMatioLogger() {
  static std::once_flag once;
  std::call_once(once, [] { Mat_LogInitFunc("m3vs", MatioLog); });
}

std::string MatioDetail() {
  if (last_matio_message.empty()) return "";
  return " (matio: " + last_matio_message + ")";
}

struct MatCloser {
  void operator()(mat_t* m) const { Mat_Close(m); }
};
struct VarFreer {
  void operator()(matvar_t* v) const { Mat_VarFree(v); }
};
using MatPtr = std::unique_ptr<mat_t, MatCloser>;
using VarPtr = std::unique_ptr<matvar_t, VarFreer>;

uint32_t u32raw(const std::string& bytes, size_t offset, bool swap) {
  uint32_t v;
  std::memcpy(&v, bytes.data() + offset, 4);
  return swap ? __builtin_bswap32(v) : v;
}

// matio allocates the array dims and the name of a matrix from their subelements' declared byte
// counts before it reads them, so those subelements (flags, dims, name) must fit in the matrix
// (found by fuzz/fuzz_mat: a dims tag claiming 1 GB made matio malloc 2 GB, uncompressed or
// zlib-compressed). `head`: the first bytes of the matrix's content (after its tag), `length`:
// its declared size; `at`: its file offset, for messages.
void CheckMatrixHeader(
    const fs::path& path, const std::string& head, uint64_t length, uint64_t at, bool swap) {
  // matio reads the array flags as a fixed 16 bytes (tag and two words), whatever their tag
  // says, then the dims and the name subelements.
  if (length < 16) {
    throw FormatError::AtOffset(path, static_cast<long long>(at), "a matrix without array flags");
  }
  // m3vs reads numeric and logical arrays only (and reports a char array as the wrong type);
  // matio allocates a cell's, struct's or function handle's members from dims it has not
  // checked (found by fuzz/fuzz_mat: a 1 x 2.5e9 cell took over 10 s, a 4e9 x 1 function class
  // asked for 33 GB), so refuse every other class (cell 1, struct 2, object 3, sparse 5,
  // function 16, opaque 17, ...) before matio reads it.
  if (head.size() >= 16) {
    const uint32_t array_class = u32raw(head, 8, swap) & 0xff;
    if (array_class != 4 && (array_class < 6 || array_class > 15)) {
      throw FormatError::AtOffset(path,
                                  static_cast<long long>(at),
                                  "an array of class " + std::to_string(array_class) +
                                      " (cell, struct, object, sparse or function); expected "
                                      "numeric arrays");
    }
  }
  // The dims, the name, and the real and imaginary parts: each must fit in the matrix (matio
  // allocates a char array's data from its tag: found by the 10-minute fuzz/fuzz_mat run, a
  // 956 MB real part declared inside a 96-byte matrix).
  uint64_t sub = 16;
  for (int k = 0; k < 4 && sub + 8 <= head.size() && sub + 8 <= length; ++k) {
    const uint32_t sub_type = u32raw(head, sub, swap);
    // The dims are always a plain miINT32 element (matio reads their tag's second word as the
    // byte count even in the small-element form).
    if (k == 0 && sub_type != 5) {
      throw FormatError::AtOffset(
          path, static_cast<long long>(at + sub), "a matrix whose dims are not an int32 element");
    }
    const uint64_t sub_length = (sub_type >> 16) != 0 ? 4 : u32raw(head, sub + 4, swap);
    const uint64_t sub_padded = (sub_type >> 16) != 0 ? 0 : (sub_length + 7) / 8 * 8;
    if (sub_padded > length - sub - 8) {
      throw FormatError::AtOffset(path,
                                  static_cast<long long>(at + sub),
                                  "a matrix subelement declares " + std::to_string(sub_length) +
                                      " bytes, more than its matrix holds");
    }
    sub += 8 + sub_padded;
  }
}

// matio does not notice a v5 file whose last element is cut short (it reads what is there), so
// walk the top-level element tags (type, byte count) and check that each fits in the file.
void CheckV5Elements(const fs::path& path) {
  const std::string bytes = ReadFileToString(path);
  constexpr size_t kHeaderBytes = 128;
  if (bytes.size() < kHeaderBytes) {
    throw FormatError::AtOffset(path, 0, "truncated MAT header");
  }
  const bool swap = bytes[126] == 'M' && bytes[127] == 'I';  // written on a big-endian machine
  auto u32 = [&](size_t offset) {
    uint32_t v;
    std::memcpy(&v, bytes.data() + offset, 4);
    if (swap) v = __builtin_bswap32(v);
    return v;
  };
  size_t offset = kHeaderBytes;
  while (offset < bytes.size()) {
    if (bytes.size() - offset < 8) {
      throw FormatError::AtOffset(path, static_cast<long long>(offset), "truncated element tag");
    }
    const uint32_t type = u32(offset);
    uint64_t length = u32(offset + 4);
    if ((type >> 16) != 0) {
      length = 0;  // small data element: the data lives in the tag
    } else if (type != 14 && type != 15) {
      throw FormatError::AtOffset(path,
                                  static_cast<long long>(offset),
                                  "expected a matrix or compressed element at the top level");
    }
    const uint64_t padded = type == 15 ? length : (length + 7) / 8 * 8;
    if (padded > bytes.size() - offset - 8) {
      throw FormatError::AtOffset(path,
                                  static_cast<long long>(offset),
                                  "truncated MAT file: an element declares " +
                                      std::to_string(length) + " bytes, only " +
                                      std::to_string(bytes.size() - offset - 8) + " remain");
    }
    if (type == 14) {
      CheckMatrixHeader(path,
                        bytes.substr(offset + 8, std::min<uint64_t>(length, 4096)),
                        length,
                        offset + 8,
                        swap);
    } else if (type == 15) {
      // Inflate the start of the compressed element: the matrix tag and its first subelements.
      std::string head(4096, '\0');
      z_stream z{};
      size_t got = 0;
      if (inflateInit(&z) == Z_OK) {
        z.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(bytes.data() + offset + 8));
        z.avail_in = static_cast<uInt>(length);
        z.next_out = reinterpret_cast<Bytef*>(head.data());
        z.avail_out = static_cast<uInt>(head.size());
        inflate(&z, Z_SYNC_FLUSH);
        got = head.size() - z.avail_out;
        inflateEnd(&z);
      }
      if (got >= 8 && u32raw(head, 0, swap) == 14) {
        // Deflate expands at most 1032:1, so a matrix cannot be longer than that.
        const uint64_t inner = u32raw(head, 4, swap);
        if (inner > (length + 64) * 1032) {
          throw FormatError::AtOffset(path,
                                      static_cast<long long>(offset),
                                      "a compressed matrix declares " + std::to_string(inner) +
                                          " bytes, more than its " + std::to_string(length) +
                                          " compressed bytes can hold");
        }
        CheckMatrixHeader(path, head.substr(8, got - 8), inner, offset, swap);
      }
    }
    offset += 8 + padded;
  }
}

MatPtr OpenForReading(const fs::path& path) {
  InstallMatioLogger();
  RequireFile(path);
  last_matio_message.clear();
  // Only level 5 / 7 / 7.3 files: a 128-byte header ending with the version (0x0100, or 0x0200
  // for 7.3) and the endian mark "IM" (or "MI", big-endian). For anything else Mat_Open tries the
  // level 4 format, whose reader allocates whatever the first bytes claim (found by
  // fuzz/fuzz_mat: a 1.7 GB malloc for a 505-byte file without the mark, and 514 MB for a
  // 137-byte file with the mark but version 0).
  {
    unsigned char header[128] = {};
    std::ifstream in(path, std::ios::binary);
    in.read(reinterpret_cast<char*>(header), sizeof(header));
    const bool little = header[126] == 'I' && header[127] == 'M';
    const bool big = header[126] == 'M' && header[127] == 'I';
    if (in.gcount() != sizeof(header) || (!little && !big)) {
      throw FormatError(
          path, 0, "not a MATLAB .mat file (no level 5 header; level 4 is unsupported)");
    }
    const unsigned version =
        little ? header[124] | (header[125] << 8u) : (header[124] << 8u) | header[125];
    if (version != 0x0100 && version != 0x0200) {
      throw FormatError::AtOffset(path,
                                  124,
                                  "not a MATLAB .mat file: header version " +
                                      std::to_string(version) +
                                      ", expected 256 (level 5/7) or 512 (7.3)");
    }
  }
  MatPtr mat(Mat_Open(path.c_str(), MAT_ACC_RDONLY));
  if (!mat) throw FormatError(path, 0, "not a MATLAB .mat file" + MatioDetail());
  if (Mat_GetVersion(mat.get()) == MAT_FT_MAT5) CheckV5Elements(path);
  return mat;
}

std::string DimsString(const matvar_t& var) {
  std::string s;
  for (int i = 0; i < var.rank; ++i) s += (i ? "x" : "") + std::to_string(var.dims[i]);
  return s;
}

VarPtr ReadVariable(mat_t* mat, const char* name, const fs::path& path) {
  last_matio_message.clear();
  VarPtr var(Mat_VarReadInfo(mat, name));
  if (!var) throw FormatError(path, 0, std::string("missing variable '") + name + "'");
  // matio allocates what the dims declare before it reads the data: refuse dims the file cannot
  // back (each element takes at least one byte on disk, or 1/1032 of one under zlib, deflate's
  // largest ratio) or whose product overflows, so a lying header never causes a huge allocation.
  {
    std::error_code ec;
    const uint64_t file_bytes = fs::file_size(path, ec);
    const uint64_t ratio = var->compression == MAT_COMPRESSION_NONE ? 1 : 1032;
    uint64_t n = var->rank > 0 ? 1 : 0;
    bool overflow = var->rank < 0;
    for (int i = 0; i < var->rank && !overflow; ++i) {
      overflow = __builtin_mul_overflow(n, static_cast<uint64_t>(var->dims[i]), &n);
    }
    if (overflow || ec || n > (file_bytes + 64) * ratio) {
      throw FormatError(path,
                        0,
                        std::string("variable '") + name + "' declares dims " + DimsString(*var) +
                            ", more elements than the file's " + std::to_string(file_bytes) +
                            " bytes can hold");
    }
  }
  var.reset(Mat_VarRead(mat, name));
  if (!var || (!var->data && var->nbytes > 0)) {
    throw FormatError(path, 0, std::string("cannot read variable '") + name + "'" + MatioDetail());
  }
  return var;
}

size_t NumElements(const matvar_t& var) {
  size_t n = var.rank > 0 ? 1 : 0;
  for (int i = 0; i < var.rank; ++i) n *= var.dims[i];
  return n;
}

size_t ElementBytes(matio_classes c) {
  switch (c) {
    case MAT_C_DOUBLE:
    case MAT_C_INT64:
    case MAT_C_UINT64:
      return 8;
    case MAT_C_SINGLE:
    case MAT_C_INT32:
    case MAT_C_UINT32:
      return 4;
    case MAT_C_INT16:
    case MAT_C_UINT16:
      return 2;
    case MAT_C_INT8:
    case MAT_C_UINT8:
      return 1;
    default:
      return 0;
  }
}

template <typename T>
double Load(const char* p) {
  T v;
  std::memcpy(&v, p, sizeof(T));  // MAT data need not be aligned for T
  return static_cast<double>(v);
}

double ElementAt(const matvar_t& var, size_t i) {
  const char* p = static_cast<const char*>(var.data) + i * ElementBytes(var.class_type);
  switch (var.class_type) {
    case MAT_C_DOUBLE:
      return Load<double>(p);
    case MAT_C_SINGLE:
      return Load<float>(p);
    case MAT_C_INT64:
      return Load<int64_t>(p);
    case MAT_C_UINT64:
      return Load<uint64_t>(p);
    case MAT_C_INT32:
      return Load<int32_t>(p);
    case MAT_C_UINT32:
      return Load<uint32_t>(p);
    case MAT_C_INT16:
      return Load<int16_t>(p);
    case MAT_C_UINT16:
      return Load<uint16_t>(p);
    case MAT_C_INT8:
      return Load<int8_t>(p);
    case MAT_C_UINT8:
      return Load<uint8_t>(p);
    default:
      return 0.0;
  }
}

// Checks that `var` is a real numeric array with the data to back its dims.
void RequireNumeric(const matvar_t& var, const char* name, const fs::path& path) {
  if (ElementBytes(var.class_type) == 0 || var.isComplex) {
    throw FormatError(path,
                      0,
                      std::string("variable '") + name +
                          "' must be a real numeric or logical array (found class " +
                          std::to_string(static_cast<int>(var.class_type)) + ")");
  }
  if (var.nbytes < NumElements(var) * ElementBytes(var.class_type) || !var.data) {
    throw FormatError(path, 0, std::string("variable '") + name + "' has truncated data");
  }
}

// Reads a numeric variable of exactly rows x cols (column-major) into doubles.
std::vector<double> ReadMatrix(mat_t* mat,
                               const char* name,
                               size_t rows,
                               size_t cols,
                               const fs::path& path,
                               bool allow_transposed = false) {
  VarPtr var = ReadVariable(mat, name, path);
  RequireNumeric(*var, name, path);
  const bool exact = var->rank == 2 && var->dims[0] == rows && var->dims[1] == cols;
  const bool transposed = allow_transposed && var->rank == 2 && var->dims[0] == cols &&
                          var->dims[1] == rows && (rows == 1 || cols == 1);
  if (!exact && !transposed) {
    throw FormatError(path,
                      0,
                      std::string("variable '") + name + "' must be " + std::to_string(rows) + "x" +
                          std::to_string(cols) + ", found " + DimsString(*var));
  }
  std::vector<double> values(rows * cols);
  for (size_t i = 0; i < values.size(); ++i) {
    values[i] = ElementAt(*var, i);
    if (!std::isfinite(values[i])) {
      throw FormatError(path, 0, std::string("variable '") + name + "' has non-finite values");
    }
  }
  return values;
}

MatPtr CreateForWriting(const fs::path& tmp) {
  InstallMatioLogger();
  last_matio_message.clear();
  // A fixed header: matio's default carries the creation time, so the same data written a second
  // later would differ in its bytes and reproducible outputs (synth, eval) would not be.
  static constexpr char kHeader[] = "MATLAB 5.0 MAT-file, Platform: any, Created by: m3vs";
  MatPtr mat(Mat_CreateVer(tmp.c_str(), kHeader, MAT_FT_MAT5));
  if (!mat) throw IoError(tmp, "cannot create the .mat file" + MatioDetail());
  return mat;
}

void WriteVariable(mat_t* mat,
                   const char* name,
                   matio_classes class_type,
                   matio_types data_type,
                   std::vector<size_t> dims,
                   const void* data,
                   int flags,
                   MatVersion version,
                   const fs::path& path) {
  VarPtr var(Mat_VarCreate(name,
                           class_type,
                           data_type,
                           static_cast<int>(dims.size()),
                           dims.data(),
                           const_cast<void*>(data),
                           flags | MAT_F_DONT_COPY_DATA));
  if (!var) throw IoError(path, std::string("cannot create variable ") + name + MatioDetail());
  const matio_compression compression =
      version == MatVersion::kV7Compressed ? MAT_COMPRESSION_ZLIB : MAT_COMPRESSION_NONE;
  if (Mat_VarWrite(mat, var.get(), compression) != 0) {
    throw IoError(path, std::string("cannot write variable ") + name + MatioDetail());
  }
}

}  // namespace

bool ObsMask::At(int64_t x, int64_t y, int64_t z) const {
  if (x < 0 || y < 0 || z < 0 || x >= dims[0] || y >= dims[1] || z >= dims[2]) return false;
  const size_t index = static_cast<size_t>(x + dims[0] * (y + dims[1] * z));
  return index < mask.size() && mask[index] != 0;
}

ObsMask ReadObsMask(const fs::path& path) {
  MatPtr mat = OpenForReading(path);
  ObsMask out;
  const std::vector<double> bb = ReadMatrix(mat.get(), "BB", 2, 3, path);
  for (int k = 0; k < 3; ++k) {
    out.bb_min[k] = bb[0 + 2 * k];  // column-major: row 0 = min corner
    out.bb_max[k] = bb[1 + 2 * k];
  }
  if (!(out.bb_max.array() >= out.bb_min.array()).all()) {
    throw FormatError(path, 0, "variable 'BB' must hold the min corner in row 1, max in row 2");
  }
  out.resolution = ReadMatrix(mat.get(), "Res", 1, 1, path)[0];
  if (!(out.resolution > 0)) throw FormatError(path, 0, "variable 'Res' must be positive");

  VarPtr var = ReadVariable(mat.get(), "ObsMask", path);
  RequireNumeric(*var, "ObsMask", path);
  if (var->rank != 2 && var->rank != 3) {
    throw FormatError(
        path, 0, "variable 'ObsMask' must be a 3-D array X*Y*Z, found " + DimsString(*var));
  }
  out.dims = {static_cast<int64_t>(var->dims[0]),
              static_cast<int64_t>(var->dims[1]),
              var->rank == 3 ? static_cast<int64_t>(var->dims[2]) : 1};
  const size_t n = NumElements(*var);
  out.mask.resize(n);
  if (var->class_type == MAT_C_UINT8) {
    const auto* p = static_cast<const uint8_t*>(var->data);
    for (size_t i = 0; i < n; ++i) out.mask[i] = p[i] != 0;
  } else {
    for (size_t i = 0; i < n; ++i) out.mask[i] = ElementAt(*var, i) != 0.0;
  }
  return out;
}

Eigen::Vector4d ReadPlane(const fs::path& path) {
  MatPtr mat = OpenForReading(path);
  const std::vector<double> p = ReadMatrix(mat.get(), "P", 4, 1, path, /*allow_transposed=*/true);
  return Eigen::Vector4d(p[0], p[1], p[2], p[3]);
}

void WriteObsMask(const fs::path& path, const ObsMask& mask, MatVersion version) {
  CheckArg(mask.dims[0] > 0 && mask.dims[1] > 0 && mask.dims[2] > 0,
           "WriteObsMask: dims must be positive");
  CheckArg(static_cast<size_t>(mask.dims[0] * mask.dims[1] * mask.dims[2]) == mask.mask.size(),
           "WriteObsMask: mask.size() must equal X*Y*Z");
  CheckArg(mask.bb_min.allFinite() && mask.bb_max.allFinite() && std::isfinite(mask.resolution) &&
               mask.resolution > 0,
           "WriteObsMask: BB and Res must be finite, Res > 0");
  double bb[6];
  for (int k = 0; k < 3; ++k) {
    bb[0 + 2 * k] = mask.bb_min[k];
    bb[1 + 2 * k] = mask.bb_max[k];
  }
  double res = mask.resolution;
  std::vector<uint8_t> logical(mask.mask.size());
  for (size_t i = 0; i < logical.size(); ++i) logical[i] = mask.mask[i] != 0;
  WriteAtomically(path, [&](const fs::path& tmp) {
    MatPtr mat = CreateForWriting(tmp);
    WriteVariable(mat.get(), "BB", MAT_C_DOUBLE, MAT_T_DOUBLE, {2, 3}, bb, 0, version, path);
    WriteVariable(mat.get(), "Res", MAT_C_DOUBLE, MAT_T_DOUBLE, {1, 1}, &res, 0, version, path);
    WriteVariable(mat.get(),
                  "ObsMask",
                  MAT_C_UINT8,
                  MAT_T_UINT8,
                  {static_cast<size_t>(mask.dims[0]),
                   static_cast<size_t>(mask.dims[1]),
                   static_cast<size_t>(mask.dims[2])},
                  logical.data(),
                  MAT_F_LOGICAL,
                  version,
                  path);
  });
}

void WritePlane(const fs::path& path, const Eigen::Vector4d& plane, MatVersion version) {
  CheckArg(plane.allFinite(), "WritePlane: the plane must be finite");
  double p[4] = {plane[0], plane[1], plane[2], plane[3]};
  WriteAtomically(path, [&](const fs::path& tmp) {
    MatPtr mat = CreateForWriting(tmp);
    WriteVariable(mat.get(), "P", MAT_C_DOUBLE, MAT_T_DOUBLE, {4, 1}, p, 0, version, path);
  });
}

}  // namespace m3vs::io
