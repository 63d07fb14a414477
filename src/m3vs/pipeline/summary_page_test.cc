#include "m3vs/pipeline/summary_page.h"

#include <nlohmann/json.hpp>

#include <cmath>
#include <random>
#include <string>
#include <vector>

#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"

#include "tests/testing.h"

namespace m3vs::pipeline {
namespace {

namespace fs = std::filesystem;

std::vector<uint8_t> DecodeBase64(const std::string& text) {
  auto digit = [](char c) -> int {
    if (c >= 'A' && c <= 'Z') return c - 'A';
    if (c >= 'a' && c <= 'z') return c - 'a' + 26;
    if (c >= '0' && c <= '9') return c - '0' + 52;
    if (c == '+') return 62;
    if (c == '/') return 63;
    return -1;
  };
  std::vector<uint8_t> out;
  uint32_t acc = 0;
  int bits = 0;
  for (char c : text) {
    const int d = digit(c);
    if (d < 0) break;  // '=' padding
    acc = (acc << 6) | d;
    bits += 6;
    if (bits >= 8) {
      bits -= 8;
      out.push_back(static_cast<uint8_t>((acc >> bits) & 0xff));
    }
  }
  return out;
}

// cloud.js is `window.M3VS_CLOUD = {JSON};` after a comment.
nlohmann::json ReadCloudJs(const fs::path& path) {
  const std::string text = ReadFileToString(path);
  const size_t begin = text.find("window.M3VS_CLOUD = ");
  EXPECT_NE(begin, std::string::npos);
  const size_t open = text.find('{', begin), close = text.rfind("};");
  return nlohmann::json::parse(text.substr(open, close + 1 - open));
}

io::PointCloud RandomCloud(size_t n, bool colors) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> u(-1.f, 1.f);
  io::PointCloud cloud;
  for (size_t i = 0; i < n; ++i) {
    cloud.points.emplace_back(400 + 50 * u(rng), -20 + 30 * u(rng), 600 + 80 * u(rng));
    if (colors) cloud.colors.push_back({uint8_t(i % 251), uint8_t(i % 13), uint8_t(i % 7)});
  }
  return cloud;
}

TEST(CloudViewerTest, SubsamplesToTheBudgetAndDecodesWithinQuantisation) {
  const fs::path dir = testing::CreateTestDir();
  const io::PointCloud cloud = RandomCloud(600000, true);
  EXPECT_EQ(WriteCloudViewer(cloud, dir), 500000);
  const nlohmann::json data = ReadCloudJs(dir / "cloud.js");
  ASSERT_EQ(data["count"].get<int64_t>(), 500000);
  EXPECT_EQ(data["total"].get<int64_t>(), 600000);
  const std::vector<uint8_t> q = DecodeBase64(data["positions"].get<std::string>());
  const std::vector<uint8_t> rgb = DecodeBase64(data["colors"].get<std::string>());
  ASSERT_EQ(q.size(), 6u * 500000);
  ASSERT_EQ(rgb.size(), 3u * 500000);
  double lo[3], hi[3];
  for (int k = 0; k < 3; ++k) {
    lo[k] = data["min"][k].get<double>();
    hi[k] = data["max"][k].get<double>();
  }
  double worst = 0;
  for (int64_t i = 0; i < 500000; ++i) {
    const size_t source = static_cast<size_t>(i * 600000 / 500000);  // the even stride
    for (int k = 0; k < 3; ++k) {
      const int v = q[6 * i + 2 * k] | (q[6 * i + 2 * k + 1] << 8);
      const double decoded = lo[k] + v * (hi[k] - lo[k]) / 65535;
      const double step = (hi[k] - lo[k]) / 65535;
      worst = std::max(worst, std::abs(decoded - cloud.points[source][k]) / step);
      ASSERT_EQ(rgb[3 * i + k], cloud.colors[source][k]) << "point " << i;
    }
  }
  EXPECT_LE(worst, 0.5 + 1e-3);  // half a quantisation step
  EXPECT_EQ(ReadFileToString(dir / "viewer.js"), ViewerScript());
}

TEST(CloudViewerTest, DropsNonFinitePointsAndHasNoColoursWithoutThem) {
  const fs::path dir = testing::CreateTestDir();
  io::PointCloud cloud = RandomCloud(10, false);
  cloud.points[3].x() = std::nanf("");
  cloud.points[5].z() = INFINITY;
  EXPECT_EQ(WriteCloudViewer(cloud, dir), 8);
  const nlohmann::json data = ReadCloudJs(dir / "cloud.js");
  EXPECT_EQ(data["total"].get<int64_t>(), 8);
  EXPECT_TRUE(data["colors"].is_null());
  EXPECT_FALSE(data.contains("view"));
  EXPECT_EQ(DecodeBase64(data["positions"].get<std::string>()).size(), 6u * 8);
  for (int k = 0; k < 3; ++k) EXPECT_TRUE(std::isfinite(data["min"][k].get<double>()));
}

TEST(CloudViewerTest, WritesTheViewRotationAndChecksOptions) {
  const fs::path dir = testing::CreateTestDir();
  CloudViewerOptions o;
  o.view_rotation = Eigen::Matrix3d::Identity();
  (*o.view_rotation)(1, 1) = -1;
  (*o.view_rotation)(2, 2) = -1;
  WriteCloudViewer(RandomCloud(5, true), dir, o);
  const nlohmann::json data = ReadCloudJs(dir / "cloud.js");
  EXPECT_EQ(data["view"][1][1].get<double>(), -1);
  o.max_points = 0;
  EXPECT_THROW(WriteCloudViewer(RandomCloud(5, true), dir, o), InvalidArgument);
}

ReconstructReport ReportIn(const fs::path& out, const io::PointCloud& cloud) {
  ReconstructReport r;
  r.out = out;
  r.scan = out / "no-scan";  // no cams: the viewer starts from the default direction
  r.cloud = out / "cloud.ply";
  r.points = static_cast<int64_t>(cloud.size());
  io::WritePly(r.cloud, cloud);
  return r;
}

TEST(SummaryPageTest, ShowsTheViewerTheMetricsTableAndEscapes) {
  const fs::path out = testing::CreateTestDir();
  const ReconstructReport r = ReportIn(out, RandomCloud(1000, true));
  WriteSummaryPages(r, "scan <1> & co", "notes");
  const std::string html = ReadFileToString(out / "summary.html");
  EXPECT_NE(html.find("<canvas"), std::string::npos);
  EXPECT_NE(html.find("<script src=\"viewer/cloud.js\">"), std::string::npos);
  EXPECT_NE(html.find("scan &lt;1&gt; &amp; co"), std::string::npos);
  EXPECT_EQ(html.find("scan <1>"), std::string::npos);
  EXPECT_NE(html.find("<tr><td>fused points</td><td>1000 (confidence"), std::string::npos);
  EXPECT_EQ(ReadCloudJs(out / "viewer" / "cloud.js")["count"].get<int64_t>(), 1000);
  EXPECT_TRUE(fs::exists(out / "viewer" / "viewer.js"));
  EXPECT_TRUE(fs::exists(out / "summary.md"));
}

TEST(SummaryPageTest, AnEmptyCloudShowsAMessageAndNoViewer) {
  const fs::path out = testing::CreateTestDir();
  WriteSummaryPages(ReportIn(out, RandomCloud(1000, true)), "first", "");
  WriteSummaryPages(ReportIn(out, io::PointCloud{}), "again, empty", "");
  const std::string html = ReadFileToString(out / "summary.html");
  EXPECT_NE(html.find("The fused cloud has no points"), std::string::npos);
  EXPECT_EQ(html.find("<canvas"), std::string::npos);
  EXPECT_EQ(html.find("viewer/cloud.js"), std::string::npos);
  EXPECT_FALSE(fs::exists(out / "viewer" / "cloud.js"));  // no stale data from the first run
  EXPECT_NE(ReadFileToString(out / "summary.md").find("no points"), std::string::npos);
}

}  // namespace
}  // namespace m3vs::pipeline
