#include "m3vs/train/training_data.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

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
  EXPECT_FALSE(FindListFile("x.txt", dir / "dtu", &tried).has_value());
  EXPECT_EQ(tried, (std::vector<fs::path>{"x.txt", dir / "dtu" / "x.txt"}));
}

}  // namespace
}  // namespace m3vs::train
