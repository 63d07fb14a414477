// Table-driven malformed-input tests: every reader must throw its specific typed error (never
// crash, hang or allocate what a lying header declares). The table is in
// io_malformed_text_cases.cc and io_malformed_binary_cases.cc.
#include <fstream>
#include <ostream>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "m3vs/io/image.h"
#include "m3vs/io/mat_file.h"
#include "m3vs/io/mvsnet_cam.h"
#include "m3vs/io/pfm.h"
#include "m3vs/io/ply.h"
#include "m3vs/util/errors.h"

#include "tests/fixtures/io_malformed_cases.h"
#include "tests/testing.h"

namespace m3vs::io::malformed {

// gtest prints parameters; print the case name rather than the struct's bytes (found by ADL, so
// in the struct's namespace).
void PrintTo(const MalformedCase& c, std::ostream* os) { *os << c.name; }

namespace {

namespace fs = std::filesystem;

const std::vector<MalformedCase>& Cases() {
  static const std::vector<MalformedCase> cases = [] {
    std::vector<MalformedCase> all = TextFormatCases();
    for (auto& c : BinaryFormatCases()) all.push_back(std::move(c));
    return all;
  }();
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
}  // namespace m3vs::io::malformed
