#include "m3vs/infer/depth_inference.h"

#include <ATen/ATen.h>
#include <c10/core/Device.h>
#include <opencv2/core.hpp>
#include <torch/csrc/autograd/grad_mode.h>
#include <torch/cuda.h>

#include <cstdio>
#include <sstream>

#include "m3vs/io/image.h"
#include "m3vs/io/layout.h"
#include "m3vs/io/pfm.h"
#include "m3vs/io/visualize.h"
#include "m3vs/model/checkpoint.h"
#include "m3vs/model/model_file.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"
#include "m3vs/util/logging.h"
#include "m3vs/util/progress.h"
#include "m3vs/util/system.h"

namespace m3vs::infer {

DepthOutput ParseDepthOutput(const std::string& name) {
  if (name == "initial") return DepthOutput::kInitial;
  if (name == "refined") return DepthOutput::kRefined;
  throw InvalidArgument("unknown depth output '" + name + "' (initial or refined)");
}

const char* DepthOutputName(DepthOutput output) {
  return output == DepthOutput::kInitial ? "initial" : "refined";
}
namespace {

namespace fs = std::filesystem;

// (H, W) or (C, H, W) float tensor -> CV_32FC1 / CV_32FC3 (H, W) Mat (a copy).
cv::Mat ToMat(const at::Tensor& t) {
  auto cpu = t.detach().to(at::kCPU, at::kFloat);
  if (cpu.dim() == 3) cpu = cpu.permute({1, 2, 0});
  cpu = cpu.contiguous();
  const int channels = cpu.dim() == 3 ? static_cast<int>(cpu.size(2)) : 1;
  cv::Mat m(static_cast<int>(cpu.size(0)),
            static_cast<int>(cpu.size(1)),
            CV_32FC(channels),
            cpu.data_ptr<float>());
  return m.clone();
}

// The depth map's camera (DEPTHS/cams/): the reference cam with K scaled from the (H, W) image
// grid to the depth map, per axis. A sample without ref_camera (a dataset that does not use
// data::AssembleSample) falls back to its float32 tensors, with the hypotheses as depth line.
io::MvsCamera DepthMapCamera(const data::MvsSample& sample, const cv::Size& depth_size) {
  io::MvsCamera camera = sample.ref_camera;
  const at::Tensor k = sample.intrinsics[0].to(at::kDouble).contiguous();
  Eigen::Matrix3d k_tensor;
  for (int i = 0; i < 9; ++i) k_tensor(i / 3, i % 3) = k.data_ptr<double>()[i];
  if (!k_tensor.isApprox(camera.K, 1e-5)) {
    const at::Tensor e = sample.extrinsics[0].to(at::kDouble).contiguous();
    for (int i = 0; i < 16; ++i) camera.cam_from_world(i / 4, i % 4) = e.data_ptr<double>()[i];
    camera.K = k_tensor;
    const at::Tensor dv = sample.depth_values.to(at::kDouble);
    camera.depth_min = dv[0].item<double>();
    camera.depth_interval = dv.size(0) > 1 ? (dv[1] - dv[0]).item<double>() : 0.0;
    camera.depth_num = static_cast<double>(dv.size(0));
    camera.depth_max.reset();
  }
  return camera.Scaled(static_cast<double>(depth_size.width) / sample.width(),
                       static_cast<double>(depth_size.height) / sample.height());
}

c10::Device ParseDevice(const std::string& name) {
  try {
    return c10::Device(name);
  } catch (const c10::Error&) {
    throw InvalidArgument("InferOptions.device: cannot parse '" + name + "' (cpu, cuda, cuda:N)");
  }
}

}  // namespace

void InferOptions::Check() const {
  const auto device_parsed = ParseDevice(device);
  CheckArg(device_parsed.is_cpu() || device_parsed.is_cuda(),
           "InferOptions.device must be cpu or cuda[:N]");
  CheckArg(!device_parsed.is_cuda() || torch::cuda::is_available(),
           "InferOptions.device is '" + device + "' but no CUDA device is available");
  CheckArg(tile_size >= 0 && tile_size % 8 == 0,
           "InferOptions.tile_size must be 0 or a positive multiple of 8");
  CheckArg(depth_chunk >= 0, "InferOptions.depth_chunk must be >= 0");
}

std::string InferOptions::ToString() const {
  std::ostringstream os;
  os << "device=" << device << " precision=" << model::ToString(precision)
     << " tile_size=" << tile_size << " depth_chunk=" << depth_chunk
     << " depth_output=" << DepthOutputName(depth_output) << " write_normals=" << write_normals
     << " write_previews=" << write_previews;
  return os.str();
}

std::string InferSummary::ToString() const {
  std::ostringstream os;
  os.precision(3);
  os << views << " views in " << seconds << " s (" << (views ? seconds / views : 0.0)
     << " s/view), peak RSS " << peak_rss / (1 << 20) << " MiB";
  return os.str();
}

model::M3vsNet LoadInferenceModel(const fs::path& path, const model::M3vsNetOptions& fallback) {
  return model::LoadAnyModel(path, fallback);
}

InferSummary InferDataset(model::M3vsNet& net,
                          const data::MvsDataset& dataset,
                          const fs::path& out_dir,
                          const InferOptions& options,
                          bool per_scan_folders) {
  options.Check();
  Timer timer;
  const c10::Device device = ParseDevice(options.device);
  auto model_options = net->options();
  model_options.precision = model::ResolvePrecision(options.precision, device.type());
  model_options.tile_size = options.tile_size;
  model_options.depth_chunk = options.depth_chunk;
  model_options.return_prob_volume = false;
  if (options.depth_output == DepthOutput::kRefined) model_options.normal_depth = true;
  net->SetOptions(model_options);
  net->eval();
  net->to(device);
  torch::InferenceMode inference;

  InferSummary summary;
  ProgressBar progress("infer", dataset.size(), "view", options.show_progress);
  for (int64_t i = 0; i < dataset.size(); ++i) {
    const data::MvsSample sample = dataset.Get(i);
    auto out = net->forward(data::AsBatch(sample).To(device));
    const io::DepthsLayout layout{per_scan_folders ? out_dir / sample.scan : out_dir};
    const int view = sample.ref_view;
    const auto& depth =
        options.depth_output == DepthOutput::kRefined ? out.refined_depth : out.depth;
    const cv::Mat depth_mat = ToMat(depth[0]), confidence_mat = ToMat(out.confidence[0]);
    io::WritePfm(layout.DepthPath(view), depth_mat);
    io::WritePfm(layout.ConfidencePath(view), confidence_mat);
    io::WriteMvsCamera(layout.CameraPath(view), DepthMapCamera(sample, depth_mat.size()));
    if (options.write_normals && out.normals.defined()) {
      io::WritePfm(layout.NormalPath(view), ToMat(out.normals[0]));
    }
    if (options.write_previews) {
      const double lo = sample.depth_values[0].item<double>();
      const double hi = sample.depth_values[-1].item<double>();
      // Previews at least 384 px wide: a 1/4-scale map of a 768x512 photo is only 192 px.
      constexpr int kPreviewWidth = 384;
      io::WriteImage(layout.DepthPreviewPath(view),
                     io::UpscaleToWidth(io::ColorizeMap(depth_mat, lo, hi), kPreviewWidth));
      io::WriteImage(
          layout.ConfidencePreviewPath(view),
          io::UpscaleToWidth(io::ColorizeMap(confidence_mat, 0.0, 1.0, false), kPreviewWidth));
    }
    ++summary.views;
    progress.Tick(1, dataset.Describe(i));
  }
  progress.Finish();
  summary.seconds = timer.Seconds();
  summary.peak_rss = PeakRssBytes();
  return summary;
}

}  // namespace m3vs::infer
