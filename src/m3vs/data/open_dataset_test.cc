#include "m3vs/data/open_dataset.h"

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

#include "m3vs/data/blendedmvs_dataset.h"
#include "m3vs/data/dtu_dataset.h"
#include "m3vs/data/mixed_dataset.h"
#include "m3vs/data/scan_dataset.h"
#include "m3vs/io/image.h"
#include "m3vs/io/layout.h"
#include "m3vs/io/mvsnet_cam.h"
#include "m3vs/io/pfm.h"
#include "m3vs/util/errors.h"

#include "tests/testing.h"

namespace m3vs::data {
namespace {

namespace fs = std::filesystem;

constexpr int kViews = 3;

io::PairFile Pairs() {
  io::PairFile pairs;
  for (int i = 0; i < kViews; ++i) {
    pairs.views.push_back({i, {{(i + 1) % kViews, 1.0}, {(i + 2) % kViews, 0.5}}});
  }
  return pairs;
}

io::MvsCamera Cam() {
  io::MvsCamera cam;
  cam.K << 40, 0, 16, 0, 40, 16, 0, 0, 1;
  cam.depth_min = 2.0;
  cam.depth_interval = 0.05;
  cam.depth_num = 64;
  cam.depth_max = 5.0;
  return cam;
}

std::string Stem(int v) {
  char stem[16];
  std::snprintf(stem, sizeof(stem), "%08d", v);
  return stem;
}

// A DTU training layout with scans scan1..scan3 (no images: the dataset only checks that each
// scan's folder exists until a sample is read) and root/train.txt = scan1, scan2.
void WriteDtu(const fs::path& root) {
  const io::TrainingLayout layout{root};
  io::WritePairFile(layout.PairPath(), Pairs());
  for (int v = 0; v < kViews; ++v) io::WriteMvsCamera(layout.CameraPath(v), Cam());
  for (const char* scan : {"scan1", "scan2", "scan3"}) {
    fs::create_directories(layout.ImagePath(scan, 0, 0).parent_path());
  }
  std::ofstream(root / "train.txt") << "scan1\nscan2\n";
}

// A scan folder: 3 views of 32x32 images with cams and pair.txt (every view a reference).
void WriteScan(const fs::path& dir) {
  const io::ScanLayout layout{dir};
  io::WritePairFile(layout.PairPath(), Pairs());
  for (int v = 0; v < kViews; ++v) {
    io::WriteMvsCamera(layout.CameraPath(v), Cam());
    io::WriteImage(dir / "images" / (Stem(v) + ".png"), cv::Mat(32, 32, CV_8UC3, cv::Scalar(9)));
  }
}

// BlendedMVS: scenes "a" and "b" (cams/pair.txt inside each scene), listed in all.txt.
void WriteBlendedMvs(const fs::path& root) {
  for (const char* scene : {"a", "b"}) {
    io::WritePairFile(root / scene / "cams" / "pair.txt", Pairs());
    for (int v = 0; v < kViews; ++v) {
      io::WriteMvsCamera(root / scene / "cams" / (Stem(v) + "_cam.txt"), Cam());
      io::WriteImage(root / scene / "blended_images" / (Stem(v) + ".jpg"),
                     cv::Mat(32, 32, CV_8UC3, cv::Scalar(9)));
      io::WritePfm(root / scene / "rendered_depth_maps" / (Stem(v) + ".pfm"),
                   cv::Mat(32, 32, CV_32FC1, cv::Scalar(3.0f)));
    }
  }
  std::ofstream(root / "all.txt") << "a\nb\n";
}

template <typename T>
const T* As(const OpenedDataset& d) {
  return dynamic_cast<const T*>(d.dataset.get());
}

TEST(OpenDataset, FormatNamesRoundTrip) {
  for (DatasetFormat f : {DatasetFormat::kAuto,
                          DatasetFormat::kDtuTraining,
                          DatasetFormat::kScans,
                          DatasetFormat::kBlendedMvs}) {
    EXPECT_EQ(ParseDatasetFormat(ToString(f)), f);
  }
  EXPECT_THROW(ParseDatasetFormat("blended"), InvalidArgument);
}

TEST(OpenDataset, EachFormatBuildsItsDataset) {
  const fs::path dir = m3vs::testing::CreateTestDir();
  WriteDtu(dir / "dtu");
  WriteScan(dir / "scan7");
  WriteScan(dir / "collection" / "s1");
  WriteScan(dir / "collection" / "s2");
  WriteBlendedMvs(dir / "blended");

  OpenDatasetOptions o;
  o.views.num_depth = 8;
  // DTU layout, by detection and by name: the list's scans, 3 references x 7 lights each.
  o.root = dir / "dtu";
  for (DatasetFormat f : {DatasetFormat::kAuto, DatasetFormat::kDtuTraining}) {
    o.format = f;
    const OpenedDataset d = OpenDataset(o);
    ASSERT_NE(As<DtuTrainingDataset>(d), nullptr) << ToString(f);
    EXPECT_EQ(As<DtuTrainingDataset>(d)->scans(), (std::vector<std::string>{"scan1", "scan2"}));
    EXPECT_EQ(d.description, (dir / "dtu").string() + ": 42 samples\n");
  }
  // A single scan (lists do not apply) and a collection (no list found: all its scans).
  o.root = dir / "scan7";
  for (DatasetFormat f : {DatasetFormat::kAuto, DatasetFormat::kScans}) {
    o.format = f;
    const OpenedDataset d = OpenDataset(o);
    ASSERT_NE(As<ScanDataset>(d), nullptr) << ToString(f);
    EXPECT_EQ(As<ScanDataset>(d)->scan_dirs(), std::vector<fs::path>{dir / "scan7"});
  }
  o.root = dir / "collection";
  o.format = DatasetFormat::kScans;
  ASSERT_NE(As<ScanDataset>(OpenDataset(o)), nullptr);
  EXPECT_EQ(As<ScanDataset>(OpenDataset(o))->size(), 2 * kViews);
  std::ofstream(dir / "collection" / "train.txt") << "s2\n";
  EXPECT_EQ(As<ScanDataset>(OpenDataset(o))->scan_dirs(),
            std::vector<fs::path>{dir / "collection" / "s2"});
  // BlendedMVS only by name (its scenes keep pair.txt under cams/, so no layout matches), with
  // the hypotheses fitted to the cams' range whatever the views say.
  o.root = dir / "blended";
  o.list = "all.txt";
  o.format = DatasetFormat::kAuto;
  EXPECT_THROW(OpenDataset(o), DataError);
  o.format = DatasetFormat::kBlendedMvs;
  const OpenedDataset blended = OpenDataset(o);
  ASSERT_NE(As<BlendedMvsDataset>(blended), nullptr);
  EXPECT_EQ(blended.dataset->size(), 2 * kViews);
  EXPECT_EQ(blended.dataset->Describe(kViews), "b ref 0");
  const MvsSample sample = blended.dataset->Get(0);
  ASSERT_EQ(sample.depth_values.size(0), 8);
  EXPECT_FLOAT_EQ(sample.depth_values[0].item<float>(), 2.0f);  // depth_min
  // Fitted: min + (max - min) * interval_scale, not min + 7 intervals (2.37).
  EXPECT_NEAR(sample.depth_values[7].item<float>(), 2.0 + 3.0 * o.views.interval_scale, 1e-5);
  // A list given relative to the current directory is found and read from there.
  const fs::path cwd = fs::current_path();
  fs::current_path(dir);
  o.list = "blended/all.txt";
  EXPECT_EQ(OpenDataset(o).dataset->size(), 2 * kViews);
  fs::current_path(cwd);
  // The wrong format for a folder is an error, not another dataset.
  o.root = dir / "dtu";
  o.format = DatasetFormat::kScans;
  EXPECT_THROW(OpenDataset(o), DataError);
  o.root = dir / "nothing";
  o.format = DatasetFormat::kAuto;
  EXPECT_THROW(OpenDataset(o), DataError);
}

TEST(OpenDataset, ListsScansMixingAndValidation) {
  const fs::path dir = m3vs::testing::CreateTestDir();
  WriteDtu(dir / "dtu");
  WriteScan(dir / "scan7");
  WriteBlendedMvs(dir / "blended");
  OpenDatasetOptions o;
  o.views.num_depth = 8;
  o.root = dir / "dtu";
  o.list = "missing.txt";
  try {
    OpenDataset(o);
    FAIL() << "no DataError";
  } catch (const DataError& e) {
    EXPECT_NE(std::string(e.what()).find((dir / "dtu" / "missing.txt").string()),
              std::string::npos);
  }
  o.list = "all";  // no such file: every scan of the layout
  EXPECT_EQ(As<DtuTrainingDataset>(OpenDataset(o))->scans().size(), 3u);
  // Not required (validation): a missing list, a single scan or a missing BlendedMVS list give
  // no dataset.
  o.required = false;
  EXPECT_EQ(OpenDataset(o).dataset, nullptr);
  o.list = "train.txt";
  EXPECT_NE(As<DtuTrainingDataset>(OpenDataset(o)), nullptr);
  o.root = dir / "scan7";
  EXPECT_EQ(OpenDataset(o).dataset, nullptr);
  o.root = dir / "blended";
  o.format = DatasetFormat::kBlendedMvs;
  EXPECT_EQ(OpenDataset(o).dataset, nullptr);
  // Scans mixed in: a MixedDataset with the shares asked for, described line by line.
  o = OpenDatasetOptions{};
  o.views.num_depth = 8;
  o.root = dir / "dtu";
  o.scans = {dir / "scan7"};
  o.scans_weight = 0.25;
  const OpenedDataset mixed = OpenDataset(o);
  const auto* m = As<MixedDataset>(mixed);
  ASSERT_NE(m, nullptr);
  EXPECT_EQ(m->CountOf(0) + m->CountOf(1), 42 + kViews);
  EXPECT_NEAR(static_cast<double>(m->CountOf(1)) / m->size(), 0.25, 0.02);
  EXPECT_NE(mixed.description.find("mixed: "), std::string::npos);
  // Scans alone; neither root nor scans is an error.
  o.root.clear();
  EXPECT_NE(As<ScanDataset>(OpenDataset(o)), nullptr);
  o.scans.clear();
  EXPECT_THROW(OpenDataset(o), DataError);
}

}  // namespace
}  // namespace m3vs::data
