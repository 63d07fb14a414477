// The real scan that ships in data/real (Strecha Herz-Jesus-P8): adaptation runs on it, resumes,
// and the adapted model scores on its sparse points; bad scans stop with errors naming them.
#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include <filesystem>
#include <fstream>

#include "m3vs/data/scan_dataset.h"
#include "m3vs/eval/sparse_eval.h"
#include "m3vs/infer/depth_inference.h"
#include "m3vs/io/image.h"
#include "m3vs/io/layout.h"
#include "m3vs/io/mvsnet_cam.h"
#include "m3vs/model/checkpoint.h"
#include "m3vs/model/model_file.h"
#include "m3vs/train/adapt.h"
#include "m3vs/train/checkpoint.h"
#include "m3vs/util/errors.h"

#include "tests/testing.h"

namespace m3vs {
namespace {

namespace fs = std::filesystem;

fs::path RealScan() { return testing::SourceDir() / "data" / "real" / "herz-jesus-p8"; }

train::AdaptOptions TinyAdapt(const fs::path& work) {
  train::AdaptOptions o;
  o.steps = 2;
  o.view.num_depth = 16;
  o.view.interval_scale = 12.0;  // 16 planes over the cams' 192-plane range
  o.crop_width = 96;
  o.crop_height = 64;
  o.precision = model::Precision::kFloat32;
  o.checkpoint_every = 1;
  o.work_dir = work;
  o.threads = 2;
  return o;
}

TEST(RealScan, AdaptResumesAndTheAdaptedModelScoresOnSparsePoints) {
  const fs::path dir = testing::CreateTestDir();
  const fs::path start = testing::SourceDir() / "models" / "m3vs-synthetic.ckpt";
  train::AdaptOptions o = TinyAdapt(dir / "work");
  const train::AdaptReport first = train::AdaptToScan(RealScan(), start, dir / "a.ckpt", o);
  EXPECT_EQ(first.steps, 2);
  EXPECT_TRUE(std::isfinite(first.first_loss));
  const std::string provenance = model::ReadCheckpointProvenance(dir / "a.ckpt");
  EXPECT_NE(provenance.find("herz-jesus-p8: "), std::string::npos) << provenance;
  EXPECT_NE(provenance.find("m3vs-synthetic.ckpt"), std::string::npos) << provenance;
  // Rerunning with a larger bound continues from the work folder's checkpoint.
  o.steps = 3;
  const train::AdaptReport resumed = train::AdaptToScan(RealScan(), start, dir / "a.ckpt", o);
  EXPECT_EQ(resumed.steps, 1);
  EXPECT_EQ(resumed.total_steps, 3);
  // ... exactly: one fresh 3-step run gives the same weights as 2 steps then 1 more.
  train::AdaptOptions once = TinyAdapt(dir / "work-once");
  once.steps = 3;
  train::AdaptToScan(RealScan(), start, dir / "once.ckpt", once);
  {
    const auto x = model::GetStateDict(*model::LoadAnyModel(dir / "a.ckpt"));
    const auto y = model::GetStateDict(*model::LoadAnyModel(dir / "once.ckpt"));
    ASSERT_EQ(x.size(), y.size());
    for (size_t k = 0; k < x.size(); ++k) {
      EXPECT_ALLCLOSE(x[k].second, y[k].second, 1e-5, 1e-6) << x[k].first;
    }
  }
  // The adapted weights differ from the start and produce depth maps that eval-sparse scores.
  model::M3vsNet adapted = model::LoadAnyModel(dir / "a.ckpt");
  model::M3vsNet original = model::LoadAnyModel(start);
  const auto a = model::GetStateDict(*adapted), b = model::GetStateDict(*original);
  bool differs = false;
  for (size_t k = 0; k < a.size(); ++k) differs = differs || !a[k].second.equal(b[k].second);
  EXPECT_TRUE(differs);
  data::ScanDatasetOptions d;
  d.scans = {RealScan()};
  d.views.num_depth = 16;
  d.views.interval_scale = 12.0;
  d.views.resolution.max_width = 192;  // quick: 192x128 images, 48x32 depth maps
  const data::ScanDataset dataset(d);
  infer::InferOptions opts;
  opts.show_progress = false;
  opts.write_previews = false;
  infer::InferDataset(adapted, dataset, dir / "depths", opts);
  const eval::SparsePoints sparse =
      eval::SparseFromFile(RealScan() / "sparse_gt_tracks.txt", eval::ReadScanCams(RealScan()));
  const eval::SparseEvalResult r =
      eval::EvaluateSparse(sparse, RealScan(), dir / "depths", nullptr, {});
  EXPECT_EQ(r.observations, 5303);
  EXPECT_EQ(r.rejects.outside_image + r.rejects.unknown_view + r.rejects.no_depth_map, 0);
  EXPECT_EQ(r.evaluated, 5303);
  ASSERT_EQ(r.depth.size(), 3u);
  EXPECT_GT(r.depth[0].coverage, 0.99);   // every depth is valid at confidence > 0
  EXPECT_LT(r.depth[0].median_rel, 0.5);  // within the depth range, so bounded
}

TEST(RealScan, AdaptRefusesScansWithoutSourcesOrDepthRange) {
  const fs::path dir = testing::CreateTestDir();
  const fs::path scan = dir / "broken";
  fs::copy(RealScan(), scan, fs::copy_options::recursive);
  const io::ScanLayout layout{scan};
  io::MvsCamera cam = io::ReadMvsCamera(layout.CameraPath(3));
  cam.depth_interval = 0;
  io::WriteMvsCamera(layout.CameraPath(3), cam);
  const fs::path start = testing::SourceDir() / "models" / "m3vs-synthetic.ckpt";
  try {
    train::AdaptToScan(scan, start, dir / "out.ckpt", TinyAdapt(dir / "work"));
    FAIL() << "expected a DataError";
  } catch (const DataError& e) {
    EXPECT_NE(std::string(e.what()).find("scan broken view 3"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(dir / "out.ckpt"));  // nothing half-written
  // A source image of another size than the reference: the error names that image.
  const fs::path odd = dir / "odd";
  fs::copy(RealScan(), odd, fs::copy_options::recursive);
  const io::ScanLayout odd_layout{odd};
  const int source = io::ReadPairFile(odd_layout.PairPath()).views[0].sources[0].first;
  io::WriteImage(odd_layout.ImagePath(source), cv::Mat(60, 80, CV_8UC3, cv::Scalar(1, 2, 3)));
  try {
    train::AdaptOptions every = TinyAdapt(dir / "work-odd");
    every.steps = 8;  // one epoch: every reference, so the odd image is read
    train::AdaptToScan(odd, start, dir / "odd.ckpt", every);
    FAIL() << "expected a DataError";
  } catch (const DataError& e) {
    EXPECT_NE(std::string(e.what()).find(odd_layout.ImagePath(source).string()), std::string::npos)
        << e.what();
  }
  EXPECT_FALSE(fs::exists(dir / "odd.ckpt"));
}

}  // namespace
}  // namespace m3vs
