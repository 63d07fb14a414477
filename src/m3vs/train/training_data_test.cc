#include "m3vs/train/training_data.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "m3vs/data/blendedmvs_dataset.h"
#include "m3vs/data/dtu_dataset.h"
#include "m3vs/io/layout.h"
#include "m3vs/io/mvsnet_cam.h"
#include "m3vs/util/errors.h"

#include "tests/testing.h"

namespace m3vs::train {
namespace {

namespace fs = std::filesystem;

// A DTU training layout with scans scan1, scan2, scan3 (3 views; no images: the datasets only
// check that the scan folders exist until a sample is read), and the standard train.txt/val.txt.
fs::path WriteLayout(const fs::path& root) {
  const io::TrainingLayout layout{root};
  io::PairFile pairs;
  for (int i = 0; i < 3; ++i) pairs.views.push_back({i, {{(i + 1) % 3, 1.0}, {(i + 2) % 3, 0.5}}});
  io::WritePairFile(layout.PairPath(), pairs);
  io::MvsCamera cam;
  cam.depth_min = 425;
  cam.depth_interval = 2.5;
  for (int v = 0; v < 3; ++v) io::WriteMvsCamera(layout.CameraPath(v), cam);
  for (const char* scan : {"scan1", "scan2", "scan3"})
    fs::create_directories(layout.ImagePath(scan, 0, 0).parent_path());
  std::ofstream(root / "train.txt") << "scan1\nscan2\nscan3\n";
  std::ofstream(root / "val.txt") << "scan1\n";
  return root;
}

std::vector<std::string> ScansOf(const TrainingData& d) {
  return dynamic_cast<const data::DtuTrainingDataset&>(*d.dataset).scans();
}

// Restores the working directory when the test ends.
struct CurrentDir {
  explicit CurrentDir(const fs::path& p) : old(fs::current_path()) { fs::current_path(p); }
  ~CurrentDir() { fs::current_path(old); }
  fs::path old;
};

TEST(TrainingData, ListFilesOutsideTheRootWithAnyNameAreRead) {
  const fs::path dir = m3vs::testing::CreateTestDir();
  WriteLayout(dir / "dtu");
  fs::create_directories(dir / "lists");
  std::ofstream(dir / "lists" / "fold_a.scans") << "scan3\n";
  std::ofstream(dir / "lists" / "held_out.lst") << "scan2\n";
  TrainConfig c;
  c.data.root = (dir / "dtu").string();
  c.data.train_list = (dir / "lists" / "fold_a.scans").string();  // absolute
  c.data.val_list = "lists/held_out.lst";                         // relative to the cwd
  const CurrentDir cwd(dir);
  EXPECT_EQ(ScansOf(MakeTrainingData(c)), std::vector<std::string>{"scan3"});
  const auto val = MakeValidationData(c);
  ASSERT_TRUE(val.has_value());
  EXPECT_EQ(ScansOf(*val), std::vector<std::string>{"scan2"});  // the file checked is the one read
}

TEST(TrainingData, RelativeListsFallBackToTheRoot) {
  const fs::path dir = m3vs::testing::CreateTestDir();
  WriteLayout(dir / "dtu");
  std::ofstream(dir / "dtu" / "two.txt") << "scan1\nscan2\n";
  TrainConfig c;
  c.data.root = (dir / "dtu").string();
  c.data.train_list = "two.txt";
  const CurrentDir cwd(dir);  // no ./two.txt: root/two.txt
  EXPECT_EQ(ScansOf(MakeTrainingData(c)), (std::vector<std::string>{"scan1", "scan2"}));
  // The defaults are root/train.txt and root/val.txt.
  c.data.train_list = DataOptions{}.train_list;
  EXPECT_EQ(ScansOf(MakeTrainingData(c)).size(), 3u);
  EXPECT_EQ(ScansOf(*MakeValidationData(c)), std::vector<std::string>{"scan1"});
  // "as given" wins over the root when both exist.
  std::ofstream(dir / "two.txt") << "scan3\n";
  c.data.train_list = "two.txt";
  EXPECT_EQ(ScansOf(MakeTrainingData(c)), std::vector<std::string>{"scan3"});
}

TEST(TrainingData, MissingListsAreErrorsForTrainingAndNoValidation) {
  const fs::path dir = m3vs::testing::CreateTestDir();
  WriteLayout(dir / "dtu");
  TrainConfig c;
  c.data.root = (dir / "dtu").string();
  c.data.train_list = "nowhere.txt";
  c.data.val_list = "nowhere_val.txt";
  try {
    MakeTrainingData(c);
    FAIL() << "no DataError";
  } catch (const DataError& e) {
    EXPECT_NE(std::string(e.what()).find((dir / "dtu" / "nowhere.txt").string()),
              std::string::npos);
  }
  EXPECT_FALSE(MakeValidationData(c).has_value());
  c.data.val_list = "";
  EXPECT_FALSE(MakeValidationData(c).has_value());
  std::vector<fs::path> tried;
  EXPECT_FALSE(data::FindListFile("x.txt", dir / "dtu", &tried).has_value());
  EXPECT_EQ(tried, (std::vector<fs::path>{"x.txt", dir / "dtu" / "x.txt"}));
}

// data.format names the dataset class; its words are the data module's.
TEST(TrainingData, DataFormatSelectsBlendedMvs) {
  for (DataFormat f :
       {DataFormat::kAuto, DataFormat::kDtu, DataFormat::kScans, DataFormat::kBlendedMvs}) {
    EXPECT_EQ(ParseDataFormat(ToString(f)), f);
    EXPECT_EQ(data::ParseDatasetFormat(ToString(f)), ToDatasetFormat(f));
  }
  EXPECT_THROW(ParseDataFormat("blended"), InvalidArgument);

  const fs::path dir = m3vs::testing::CreateTestDir();
  const fs::path root = dir / "blended";
  for (const char* scene : {"s1", "s2"}) {
    io::PairFile pairs;
    pairs.views = {{0, {{1, 1.0}}}, {1, {{0, 1.0}}}};
    io::WritePairFile(root / scene / "cams" / "pair.txt", pairs);
    io::MvsCamera cam;
    cam.depth_min = 1;
    cam.depth_interval = 0.1;
    cam.depth_num = 30;
    cam.depth_max = 4;
    io::WriteMvsCamera(root / scene / "cams" / "00000000_cam.txt", cam);
    io::WriteMvsCamera(root / scene / "cams" / "00000001_cam.txt", cam);
  }
  std::ofstream(root / "BlendedMVS_training.txt") << "s1\ns2\n";
  std::ofstream(root / "validation_list.txt") << "s2\n";
  TrainConfig c;
  ApplyTrainConfig({{"data.root", root.string()},
                    {"data.format", "blendedmvs"},
                    {"data.train_list", "BlendedMVS_training.txt"},
                    {"data.val_list", "validation_list.txt"},
                    {"data.views", "2"},
                    {"data.val_views", "2"}},
                   &c);
  EXPECT_EQ(c.data.format, DataFormat::kBlendedMvs);
  EXPECT_NE(c.data.ToString().find("format=blendedmvs"), std::string::npos);
  EXPECT_EQ(DataOptions{}.ToString().find("format="), std::string::npos);  // default unchanged
  const TrainingData train = MakeTrainingData(c);
  ASSERT_NE(dynamic_cast<const data::BlendedMvsDataset*>(train.dataset.get()), nullptr);
  EXPECT_EQ(train.dataset->size(), 4);
  EXPECT_EQ(train.description, root.string() + ": 4 samples\n");
  const auto val = MakeValidationData(c);
  ASSERT_TRUE(val.has_value());
  EXPECT_EQ(val->dataset->size(), 2);
  // Without data.format the folder is no known layout.
  c.data.format = DataFormat::kAuto;
  EXPECT_THROW(MakeTrainingData(c), DataError);
  EXPECT_THROW(ApplyTrainConfig({{"data.format", "blended"}}, &c), InvalidArgument);
}

}  // namespace
}  // namespace m3vs::train
