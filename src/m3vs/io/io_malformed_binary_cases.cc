// Malformed image and .mat inputs for io_malformed_test.cc, including the fuzzing regressions.
#include <matio.h>
#include <opencv2/core.hpp>
#include <unistd.h>

#include <cstdint>
#include <filesystem>
#include <string>
#include <tuple>
#include <vector>

#include "m3vs/io/image.h"
#include "m3vs/io/mat_file.h"
#include "m3vs/util/file_utils.h"

#include "tests/fixtures/io_malformed_cases.h"
#include "tests/testing.h"

namespace m3vs::io::malformed {
namespace {

namespace fs = std::filesystem;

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

}  // namespace

std::vector<MalformedCase> BinaryFormatCases() {
  return {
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
      // Found by the 10-minute fuzz/fuzz_mat run: the "MI" mark with header version 0 also sent
      // Mat_Open to its level 4 reader, which allocated 514 MB from the header text.
      {"mat_header_version_0",
       Reader::kObsMask,
       "a.mat",
       [] {
         return ReadFileToString(m3vs::testing::SourceDir() /
                                 "fuzz/regressions/mat/oom-header-version-0.mat");
       },
       Expect::kFormatError,
       0,
       "header version 0, expected 256"},
      // Found by the 10-minute fuzz/fuzz_mat run: a char array whose real part declares 956 MB
      // inside a 96-byte matrix; matio allocated it.
      {"mat_real_part_956mb",
       Reader::kObsMask,
       "a.mat",
       [] {
         return ReadFileToString(m3vs::testing::SourceDir() /
                                 "fuzz/regressions/mat/oom-char-real-part-956mb.mat");
       },
       Expect::kFormatError,
       0,
       "declares 956301312 bytes, more than its matrix holds"},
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
}

}  // namespace m3vs::io::malformed
