// Table-driven malformed-input tests: every reader must throw its specific typed error (never
// crash, hang or allocate what a lying header declares).
#include <matio.h>
#include <opencv2/core.hpp>
#include <unistd.h>

#include <cstdint>
#include <fstream>
#include <functional>
#include <ostream>
#include <set>
#include <string>
#include <tuple>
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

enum class Reader { kCam, kPair, kPfm, kPly, kImage, kObsMask, kPlane };
enum class Expect { kFormatError, kIoError };

struct MalformedCase {
  const char* name;
  Reader reader;
  const char* file;  // file name; the content is written unless `missing`
  std::function<std::string()> content;
  Expect expect;
  int line;              // expected FormatError::line(), -1 = not checked
  const char* message;   // substring of what()
  bool missing = false;  // do not create the file
};

const char* kGoodCam =
    "extrinsic\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n\nintrinsic\n100 0 50\n0 100 40\n0 0 1\n\n"
    "425 2.5\n";

std::string ReplaceFirst(std::string s, const std::string& from, const std::string& to) {
  s.replace(s.find(from), from.size(), to);
  return s;
}

std::string Floats(int n) { return std::string(n * sizeof(float), '\0'); }

// A scratch file of this process: ctest runs the table's cases as parallel processes, which
// shared one fixed name and raced (one case read another's half-written file).
fs::path ScratchPath(const std::string& name) {
  return fs::temp_directory_path() /
         ("m3vs_io_malformed_" + std::to_string(::getpid()) + "_" + name);
}

std::string ValidPng() {
  const fs::path path = ScratchPath("valid.png");
  cv::Mat image(32, 32, CV_8UC3, cv::Scalar(10, 20, 30));
  cv::randu(image, 0, 255);
  WriteImage(path, image);
  std::string bytes = ReadFileToString(path);
  fs::remove(path);
  return bytes;
}

std::string ValidObsMaskFile() {
  const fs::path path = ScratchPath("valid.mat");
  ObsMask mask;
  mask.dims = {20, 20, 20};
  mask.mask.assign(8000, 1);
  mask.bb_max = Eigen::Vector3d(1, 1, 1);
  WriteObsMask(path, mask, MatVersion::kV5);
  std::string bytes = ReadFileToString(path);
  fs::remove(path);
  return bytes;
}

// A .mat file with the given double variables (name, rows, cols) and optionally a logical mask.
std::string MatFileWith(const std::vector<std::tuple<std::string, size_t, size_t>>& vars,
                        matio_classes mask_class = MAT_C_EMPTY) {
  const fs::path path = ScratchPath("custom.mat");
  mat_t* mat = Mat_CreateVer(path.c_str(), nullptr, MAT_FT_MAT5);
  for (const auto& [name, rows, cols] : vars) {
    std::vector<double> data(rows * cols, 1.0);
    size_t dims[2] = {rows, cols};
    matvar_t* var =
        Mat_VarCreate(name.c_str(), MAT_C_DOUBLE, MAT_T_DOUBLE, 2, dims, data.data(), 0);
    Mat_VarWrite(mat, var, MAT_COMPRESSION_NONE);
    Mat_VarFree(var);
  }
  if (mask_class == MAT_C_CHAR) {
    size_t dims[2] = {1, 3};
    char text[] = "abc";
    matvar_t* var = Mat_VarCreate("ObsMask", MAT_C_CHAR, MAT_T_UINT8, 2, dims, text, 0);
    Mat_VarWrite(mat, var, MAT_COMPRESSION_NONE);
    Mat_VarFree(var);
  }
  Mat_Close(mat);
  std::string bytes = ReadFileToString(path);
  fs::remove(path);
  return bytes;
}

// A valid 2x2x2 ObsMask file whose ObsMask dims are rewritten to claim `claim` (the fuzz
// regression fuzz/regressions/mat/hostile-dims-*: matio allocated what the dims declared).
std::string ObsMaskClaiming(int32_t claim) {
  const fs::path path = ScratchPath("claim.mat");
  ObsMask mask;
  mask.dims = {2, 2, 2};
  mask.mask.assign(8, 1);
  mask.bb_max = Eigen::Vector3d(1, 1, 1);
  WriteObsMask(path, mask, MatVersion::kV5);
  std::string bytes = ReadFileToString(path);
  fs::remove(path);
  const int32_t from[3] = {2, 2, 2}, to[3] = {claim, claim, claim};
  const size_t at = bytes.find(std::string(reinterpret_cast<const char*>(from), 12));
  if (at == std::string::npos) return bytes;
  bytes.replace(at, 12, std::string(reinterpret_cast<const char*>(to), 12));
  return bytes;
}

std::string PlyHeader(const std::string& format, const std::string& rest) {
  return "ply\nformat " + format + " 1.0\n" + rest + "end_header\n";
}

const std::vector<MalformedCase>& Cases() {
  static const std::vector<MalformedCase> cases = {
      // cam.txt
      {"cam_empty",
       Reader::kCam,
       "a_cam.txt",
       [] { return std::string(); },
       Expect::kFormatError,
       1,
       "expected 29, 30 or 31 tokens"},
      {"cam_28_tokens",
       Reader::kCam,
       "a_cam.txt",
       [] { return ReplaceFirst(kGoodCam, "425 2.5", "425"); },
       Expect::kFormatError,
       12,
       "file ends after 28"},
      {"cam_32_tokens",
       Reader::kCam,
       "a_cam.txt",
       [] { return ReplaceFirst(kGoodCam, "425 2.5", "425 2.5 192 933\n7"); },
       Expect::kFormatError,
       13,
       "extra token '7'"},
      {"cam_bad_extrinsic_keyword",
       Reader::kCam,
       "a_cam.txt",
       [] { return ReplaceFirst(kGoodCam, "extrinsic", "extrinsics"); },
       Expect::kFormatError,
       1,
       "expected keyword 'extrinsic'"},
      {"cam_missing_intrinsic_keyword",
       Reader::kCam,
       "a_cam.txt",
       [] { return ReplaceFirst(kGoodCam, "intrinsic", "1"); },
       Expect::kFormatError,
       7,
       "expected keyword 'intrinsic'"},
      {"cam_nan_in_extrinsic",
       Reader::kCam,
       "a_cam.txt",
       [] { return ReplaceFirst(kGoodCam, "0 1 0 0", "0 nan 0 0"); },
       Expect::kFormatError,
       3,
       "extrinsic element 5"},
      {"cam_inf_depth",
       Reader::kCam,
       "a_cam.txt",
       [] { return ReplaceFirst(kGoodCam, "425 2.5", "inf 2.5"); },
       Expect::kFormatError,
       12,
       "depth_min"},
      {"cam_text_in_intrinsic",
       Reader::kCam,
       "a_cam.txt",
       [] { return ReplaceFirst(kGoodCam, "0 100 40", "0 abc 40"); },
       Expect::kFormatError,
       9,
       "intrinsic element 4, found 'abc'"},
      {"cam_trailing_garbage_in_number",
       Reader::kCam,
       "a_cam.txt",
       [] { return ReplaceFirst(kGoodCam, "425 2.5", "425 2.5x"); },
       Expect::kFormatError,
       12,
       "depth_interval"},
      {"cam_bad_bottom_row",
       Reader::kCam,
       "a_cam.txt",
       [] { return ReplaceFirst(kGoodCam, "0 0 0 1", "0 0 1 1"); },
       Expect::kFormatError,
       5,
       "0 0 0 1"},
      {"cam_missing_file",
       Reader::kCam,
       "none_cam.txt",
       nullptr,
       Expect::kIoError,
       -1,
       "no such file",
       true},
      // pair.txt
      {"pair_empty",
       Reader::kPair,
       "pair.txt",
       [] { return std::string("\n"); },
       Expect::kFormatError,
       1,
       "unexpected end of file"},
      {"pair_negative_count",
       Reader::kPair,
       "pair.txt",
       [] { return std::string("-1\n"); },
       Expect::kFormatError,
       1,
       "non-negative view count"},
      {"pair_huge_count",
       Reader::kPair,
       "pair.txt",
       [] { return std::string("99999999999\n0\n0\n"); },
       Expect::kFormatError,
       1,
       "larger than the file can hold"},
      {"pair_overflowing_count",
       Reader::kPair,
       "pair.txt",
       [] { return std::string("99999999999999999999999\n"); },
       Expect::kFormatError,
       1,
       "expected an integer view count"},
      {"pair_missing_view",
       Reader::kPair,
       "pair.txt",
       [] { return std::string("2\n0\n1 1 5.0\n1\n"); },
       Expect::kFormatError,
       4,
       "unexpected end of file, expected source count of view 1"},
      {"pair_source_count_too_big",
       Reader::kPair,
       "pair.txt",
       [] { return std::string("1\n0\n5 1 2.0\n"); },
       Expect::kFormatError,
       3,
       "source count of view 0"},
      {"pair_huge_source_count",
       Reader::kPair,
       "pair.txt",
       [] { return std::string("1\n0\n4000000000 1 2.0\n"); },
       Expect::kFormatError,
       3,
       "larger than the file can hold"},
      {"pair_fractional_id",
       Reader::kPair,
       "pair.txt",
       [] { return std::string("1\n0\n1 1.5 2.0\n"); },
       Expect::kFormatError,
       3,
       "expected an integer source view id, found '1.5'"},
      {"pair_nan_score",
       Reader::kPair,
       "pair.txt",
       [] { return std::string("1\n0\n1 1 nan\n"); },
       Expect::kFormatError,
       3,
       "finite score"},
      {"pair_trailing_tokens",
       Reader::kPair,
       "pair.txt",
       [] { return std::string("1\n0\n0\n7\n"); },
       Expect::kFormatError,
       4,
       "expected end of file"},
      {"pair_duplicate_reference",
       Reader::kPair,
       "pair.txt",
       [] { return std::string("2\n0\n0\n0\n0\n"); },
       Expect::kFormatError,
       4,
       "appears twice"},
      // PFM
      {"pfm_bad_magic",
       Reader::kPfm,
       "a.pfm",
       [] { return "P6\n1 1\n-1\n" + Floats(1); },
       Expect::kFormatError,
       1,
       "expected PFM magic"},
      {"pfm_empty",
       Reader::kPfm,
       "a.pfm",
       [] { return std::string(); },
       Expect::kFormatError,
       1,
       "truncated PFM header"},
      {"pfm_negative_width",
       Reader::kPfm,
       "a.pfm",
       [] { return "Pf\n-2 1\n-1\n" + Floats(2); },
       Expect::kFormatError,
       2,
       "the width"},
      {"pfm_zero_height",
       Reader::kPfm,
       "a.pfm",
       [] { return std::string("Pf\n2 0\n-1\n"); },
       Expect::kFormatError,
       2,
       "the height"},
      {"pfm_huge_size",
       Reader::kPfm,
       "a.pfm",
       [] { return "PF\n1000000 1000000\n-1\n" + Floats(3); },
       Expect::kFormatError,
       0,
       "truncated PFM data"},
      {"pfm_fractional_width",
       Reader::kPfm,
       "a.pfm",
       [] { return "Pf\n2.5 1\n-1\n" + Floats(2); },
       Expect::kFormatError,
       2,
       "found '2.5'"},
      {"pfm_truncated_data",
       Reader::kPfm,
       "a.pfm",
       [] { return "Pf\n3 2\n-1\n" + Floats(5); },
       Expect::kFormatError,
       0,
       "need 24 bytes, file has 20"},
      {"pfm_header_only",
       Reader::kPfm,
       "a.pfm",
       [] { return std::string("PF\n3 2\n-1.0\n"); },
       Expect::kFormatError,
       0,
       "truncated PFM data"},
      {"pfm_trailing_bytes",
       Reader::kPfm,
       "a.pfm",
       [] { return "Pf\n2 1\n-1\n" + Floats(3); },
       Expect::kFormatError,
       0,
       "unexpected bytes"},
      {"pfm_text_scale",
       Reader::kPfm,
       "a.pfm",
       [] { return "Pf\n1 1\nabc\n" + Floats(1); },
       Expect::kFormatError,
       3,
       "nonzero finite scale"},
      {"pfm_zero_scale",
       Reader::kPfm,
       "a.pfm",
       [] { return "Pf\n1 1\n0.0\n" + Floats(1); },
       Expect::kFormatError,
       3,
       "nonzero finite scale"},
      {"pfm_nan_scale",
       Reader::kPfm,
       "a.pfm",
       [] { return "Pf\n1 1\nnan\n" + Floats(1); },
       Expect::kFormatError,
       3,
       "nonzero finite scale"},
      {"pfm_missing_file",
       Reader::kPfm,
       "none.pfm",
       nullptr,
       Expect::kIoError,
       -1,
       "no such file",
       true},
      // PLY
      {"ply_bad_magic",
       Reader::kPly,
       "a.ply",
       [] { return std::string("plx\nformat ascii 1.0\n"); },
       Expect::kFormatError,
       1,
       "expected PLY magic"},
      {"ply_big_endian",
       Reader::kPly,
       "a.ply",
       [] { return PlyHeader("binary_big_endian", "element vertex 0\nproperty float x\n"); },
       Expect::kFormatError,
       2,
       "binary_big_endian PLY is unsupported"},
      {"ply_count_larger_than_file",
       Reader::kPly,
       "a.ply",
       [] {
         return PlyHeader("binary_little_endian",
                          "element vertex 1000000000\nproperty float x\nproperty float y\n"
                          "property float z\n");
       },
       Expect::kFormatError,
       3,
       "more than the file size"},
      {"ply_truncated_binary",
       Reader::kPly,
       "a.ply",
       [] {
         return PlyHeader("binary_little_endian",
                          "element vertex 3\nproperty float x\nproperty float y\n"
                          "property float z\n") +
                Floats(7);
       },
       Expect::kFormatError,
       3,
       "need at least 36 bytes"},
      {"ply_truncated_binary_with_lists",
       Reader::kPly,
       "a.ply",
       [] {
         return PlyHeader("binary_little_endian",
                          "element vertex 2\nproperty float x\nproperty float y\n"
                          "property float z\nproperty list uchar float l\n") +
                Floats(3) + std::string(1, '\x05') + Floats(3) + std::string(1, '\0');
       },
       Expect::kFormatError,
       0,
       "truncated PLY data"},
      {"ply_no_end_header",
       Reader::kPly,
       "a.ply",
       [] { return std::string("ply\nformat ascii 1.0\nelement vertex 0\n"); },
       Expect::kFormatError,
       3,
       "expected 'end_header'"},
      {"ply_no_vertex_element",
       Reader::kPly,
       "a.ply",
       [] { return PlyHeader("ascii", "element face 0\nproperty list uchar int v\n"); },
       Expect::kFormatError,
       5,
       "no 'vertex' element"},
      {"ply_no_z",
       Reader::kPly,
       "a.ply",
       [] {
         return PlyHeader("ascii", "element vertex 1\nproperty float x\nproperty float y\n") +
                "1 2\n";
       },
       Expect::kFormatError,
       3,
       "no x, y, z"},
      {"ply_ascii_text_value",
       Reader::kPly,
       "a.ply",
       [] {
         return PlyHeader("ascii",
                          "element vertex 2\nproperty float x\nproperty float y\n"
                          "property float z\n") +
                "1 2 3\n4 five 6\n";
       },
       Expect::kFormatError,
       9,
       "found 'five'"},
      {"ply_ascii_truncated",
       Reader::kPly,
       "a.ply",
       [] {
         return PlyHeader("ascii",
                          "element vertex 2\nproperty float x\nproperty float y\n"
                          "property float z\n") +
                "1 2 3\n4 5\n";
       },
       Expect::kFormatError,
       9,
       "truncated PLY data"},
      {"ply_negative_count",
       Reader::kPly,
       "a.ply",
       [] { return PlyHeader("ascii", "element vertex -4\nproperty float x\n"); },
       Expect::kFormatError,
       3,
       "count >= 0"},
      {"ply_unknown_type",
       Reader::kPly,
       "a.ply",
       [] { return PlyHeader("ascii", "element vertex 1\nproperty float128 x\n"); },
       Expect::kFormatError,
       4,
       "unknown property type 'float128'"},
      {"ply_unknown_format",
       Reader::kPly,
       "a.ply",
       [] { return PlyHeader("binary_middle_endian", "element vertex 0\n"); },
       Expect::kFormatError,
       2,
       "unknown PLY format"},
      // Images
      {"image_garbage_png",
       Reader::kImage,
       "a.png",
       [] { return std::string("this is not a png at all, just some text"); },
       Expect::kFormatError,
       0,
       "cannot decode"},
      {"image_truncated_png",
       Reader::kImage,
       "a.png",
       [] {
         const std::string png = ValidPng();
         return png.substr(0, png.size() / 2);
       },
       Expect::kFormatError,
       0,
       "cannot decode"},
      {"image_empty_jpg",
       Reader::kImage,
       "a.jpg",
       [] { return std::string(); },
       Expect::kFormatError,
       0,
       "cannot decode"},
      {"image_missing",
       Reader::kImage,
       "none.png",
       nullptr,
       Expect::kIoError,
       -1,
       "no such file",
       true},
      // .mat
      {"mat_garbage",
       Reader::kObsMask,
       "a.mat",
       [] { return std::string(300, 'x'); },
       Expect::kFormatError,
       0,
       "not a MATLAB .mat file"},
      {"mat_truncated",
       Reader::kObsMask,
       "a.mat",
       [] {
         const std::string m = ValidObsMaskFile();
         return m.substr(0, m.size() / 2);
       },
       Expect::kFormatError,
       0,
       "truncated MAT file"},
      {"mat_missing_bb",
       Reader::kObsMask,
       "a.mat",
       [] {
         return MatFileWith({{"Res", 1, 1}});
       },
       Expect::kFormatError,
       0,
       "missing variable 'BB'"},
      {"mat_bb_wrong_size",
       Reader::kObsMask,
       "a.mat",
       [] {
         return MatFileWith({{"BB", 3, 2}, {"Res", 1, 1}});
       },
       Expect::kFormatError,
       0,
       "'BB' must be 2x3, found 3x2"},
      {"mat_mask_wrong_type",
       Reader::kObsMask,
       "a.mat",
       [] {
         return MatFileWith({{"BB", 2, 3}, {"Res", 1, 1}}, MAT_C_CHAR);
       },
       Expect::kFormatError,
       0,
       "'ObsMask' must be a real numeric or logical array"},
      // Found by fuzz/fuzz_mat (docs/reliability.md): dims claiming 10^15 elements, or whose
      // product overflows, in a 300-byte file; matio allocated them before reading.
      {"mat_dims_claim_1e15",
       Reader::kObsMask,
       "a.mat",
       [] { return ObsMaskClaiming(100000); },
       Expect::kFormatError,
       0,
       "declares dims 100000x100000x100000, more elements than the file"},
      {"mat_dims_overflow",
       Reader::kObsMask,
       "a.mat",
       [] { return ObsMaskClaiming(0x7fffffff); },
       Expect::kFormatError,
       0,
       "more elements than the file"},
      {"mat_dims_claim_1e15_compressed",
       Reader::kObsMask,
       "a.mat",
       [] {
         return ReadFileToString(m3vs::testing::SourceDir() /
                                 "fuzz/regressions/mat/hostile-dims-1e15-v7-compressed.mat");
       },
       Expect::kFormatError,
       0,
       "declares dims 100000x100000x100000, more elements than the file"},
      // Found by fuzz/fuzz_mat: a dims subelement declaring 1 GB in a 504-byte file; matio
      // allocated 2 GB for the dims array while it read the variable's header.
      {"mat_dims_subelement_1gb",
       Reader::kObsMask,
       "a.mat",
       [] {
         return ReadFileToString(m3vs::testing::SourceDir() /
                                 "fuzz/regressions/mat/oom-dims-tag-1gb.mat");
       },
       Expect::kFormatError,
       0,
       "more than its matrix holds"},
      {"mat_compressed_dims_subelement_4gb",
       Reader::kObsMask,
       "a.mat",
       [] {
         return ReadFileToString(m3vs::testing::SourceDir() /
                                 "fuzz/regressions/mat/oom-compressed-dims-tag-2gb.mat");
       },
       Expect::kFormatError,
       0,
       "more than its matrix holds"},
      // Found by fuzz/fuzz_mat: a header without the "IM" endian mark sent Mat_Open to its
      // level 4 reader, which allocated 1.7 GB from the first bytes.
      {"mat_level4_header",
       Reader::kObsMask,
       "a.mat",
       [] {
         return ReadFileToString(m3vs::testing::SourceDir() /
                                 "fuzz/regressions/mat/oom-level4-header.mat");
       },
       Expect::kFormatError,
       0,
       "not a MATLAB .mat file (no level 5 header"},
      // Found by fuzz/fuzz_mat: a name subelement claiming 512 MB behind small-format array flags.
      {"mat_name_subelement_512mb",
       Reader::kObsMask,
       "a.mat",
       [] {
         return ReadFileToString(m3vs::testing::SourceDir() /
                                 "fuzz/regressions/mat/oom-name-length-512mb.mat");
       },
       Expect::kFormatError,
       0,
       "more than its matrix holds"},
      // Found by fuzz/fuzz_mat: a compressed matrix whose dims tag has the small-element form;
      // matio took its second word as the byte count and allocated 2.5 GB. (Its array flags
      // also name class 38, which the class check now refuses first.)
      {"mat_compressed_dims_small_tag",
       Reader::kObsMask,
       "a.mat",
       [] {
         return ReadFileToString(m3vs::testing::SourceDir() /
                                 "fuzz/regressions/mat/oom-compressed-dims-small-tag.mat");
       },
       Expect::kFormatError,
       0,
       "an array of class 38"},
      // Found by fuzz/fuzz_mat: a 1 x 2.5e9 cell array made matio's header reader run > 10 s.
      {"mat_huge_cell",
       Reader::kObsMask,
       "a.mat",
       [] {
         return ReadFileToString(m3vs::testing::SourceDir() /
                                 "fuzz/regressions/mat/timeout-huge-cell.mat");
       },
       Expect::kFormatError,
       0,
       "an array of class 1 (cell, struct, object, sparse or function)"},
      // Found by fuzz/fuzz_mat: a 4e9 x 1 array of the function class made matio ask for 33 GB.
      {"mat_huge_function_class",
       Reader::kObsMask,
       "a.mat",
       [] {
         return ReadFileToString(m3vs::testing::SourceDir() /
                                 "fuzz/regressions/mat/oom-function-class-33gb.mat");
       },
       Expect::kFormatError,
       0,
       "an array of class 16"},
      {"mat_plane_wrong_size",
       Reader::kPlane,
       "p.mat",
       [] {
         return MatFileWith({{"P", 3, 1}});
       },
       Expect::kFormatError,
       0,
       "'P' must be 4x1, found 3x1"},
      {"mat_plane_missing_p",
       Reader::kPlane,
       "p.mat",
       [] {
         return MatFileWith({{"Q", 4, 1}});
       },
       Expect::kFormatError,
       0,
       "missing variable 'P'"},
      {"mat_missing_file",
       Reader::kPlane,
       "none.mat",
       nullptr,
       Expect::kIoError,
       -1,
       "no such file",
       true},
  };
  return cases;
}

void RunReader(Reader reader, const fs::path& path) {
  switch (reader) {
    case Reader::kCam:
      ReadMvsCamera(path);
      break;
    case Reader::kPair:
      ReadPairFile(path);
      break;
    case Reader::kPfm:
      ReadPfm(path);
      break;
    case Reader::kPly:
      ReadPly(path);
      break;
    case Reader::kImage:
      ReadImage(path);
      break;
    case Reader::kObsMask:
      ReadObsMask(path);
      break;
    case Reader::kPlane:
      ReadPlane(path);
      break;
  }
}

// gtest prints parameters; print the case name rather than the struct's bytes.
void PrintTo(const MalformedCase& c, std::ostream* os) { *os << c.name; }

class MalformedInputTest : public ::testing::TestWithParam<MalformedCase> {};

TEST_P(MalformedInputTest, ThrowsTheSpecificTypedError) {
  const MalformedCase& c = GetParam();
  const fs::path dir = testing::CreateTestDir();
  const fs::path path = dir / c.file;
  if (!c.missing) {
    std::ofstream out(path, std::ios::binary);
    const std::string bytes = c.content();
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  }
  try {
    RunReader(c.reader, path);
    FAIL() << "no error for " << c.name;
  } catch (const FormatError& e) {
    ASSERT_EQ(c.expect, Expect::kFormatError) << "unexpected FormatError: " << e.what();
    EXPECT_EQ(e.path(), path);
    if (c.line >= 0) {
      EXPECT_EQ(e.line(), c.line) << e.what();
    }
    EXPECT_NE(std::string(e.what()).find(c.message), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(path.string()), std::string::npos) << e.what();
  } catch (const IoError& e) {
    ASSERT_EQ(c.expect, Expect::kIoError) << "unexpected IoError: " << e.what();
    EXPECT_EQ(e.path(), path);
    EXPECT_NE(std::string(e.what()).find(c.message), std::string::npos) << e.what();
  } catch (const std::exception& e) {
    FAIL() << "untyped exception: " << e.what();
  }
}

INSTANTIATE_TEST_SUITE_P(Table,
                         MalformedInputTest,
                         ::testing::ValuesIn(Cases()),
                         [](const ::testing::TestParamInfo<MalformedCase>& info) {
                           return std::string(info.param.name);
                         });

TEST(MalformedInputTest, TableIsLargeAndCoversEveryReader) {
  EXPECT_GE(Cases().size(), 30u);
  std::set<Reader> readers;
  for (const auto& c : Cases()) readers.insert(c.reader);
  EXPECT_EQ(readers.size(), 7u);
}

}  // namespace
}  // namespace m3vs::io
