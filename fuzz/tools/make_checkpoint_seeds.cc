// Writes the seeds of fuzz/corpus/checkpoint/: one small file of each checkpoint format, with the
// keys m3vs reads but a few tiny tensors instead of the ~2.8 MB of weights, so the fuzzer mutates
// the containers and keys, not megabytes of floats. Built by the fuzz build on request:
//   cmake --build build-fuzz --target fuzz_make_checkpoint_seeds &&
//   build-fuzz/fuzz/fuzz_make_checkpoint_seeds fuzz/corpus/checkpoint
// The release-style state dict written by Python's torch.save comes from
// fuzz/tools/make_checkpoint_files.py.
#include <ATen/ATen.h>
#include <torch/serialize/output-archive.h>

#include <cstdio>
#include <filesystem>
#include <fstream>

#include "m3vs/model/checkpoint.h"
#include "m3vs/model/m3vsnet.h"

namespace {

namespace fs = std::filesystem;

// A "feature" sub-archive with the first convolution's weight at a wrong (tiny) shape: loading
// reaches the weights and stops at the shape check.
void WriteTinyWeights(torch::serialize::OutputArchive& root) {
  torch::serialize::OutputArchive feature(root.compilation_unit()), conv0(root.compilation_unit());
  conv0.write("weight", at::arange(6, at::kFloat).reshape({2, 3}));
  feature.write("conv0", conv0);
  root.write("feature", feature);
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: %s OUT_DIR\n", argv[0]);
    return 2;
  }
  const fs::path out = argv[1];
  fs::create_directories(out);
  const std::string options = m3vs::model::M3vsNetOptions{}.ToString();

  {  // model::SaveCheckpoint's layout: "m3vs_options", optional "m3vs_provenance", the weights
    torch::serialize::OutputArchive root;
    root.write("m3vs_options", c10::IValue(options));
    root.write("m3vs_provenance", c10::IValue(std::string("fuzz seed")));
    WriteTinyWeights(root);
    root.save_to((out / "model-small.ckpt").string());
  }
  {  // train::SaveCheckpoint's layout: the state keys, "model" and "optimizer" sub-archives
    torch::serialize::OutputArchive root, model(root.compilation_unit()),
        optimizer(root.compilation_unit());
    WriteTinyWeights(model);
    optimizer.write("pytorch_version", c10::IValue(std::string("1.13")));
    root.write("model", model);
    root.write("optimizer", optimizer);
    root.write("m3vs_format", c10::IValue(int64_t{1}));
    root.write("epoch", c10::IValue(int64_t{1}));
    root.write("step_in_epoch", c10::IValue(int64_t{2}));
    root.write("global_step", c10::IValue(int64_t{3}));
    root.write("nonfinite_skipped", c10::IValue(int64_t{0}));
    root.write("config", c10::IValue(std::string("train.lr=0.001\n")));
    root.write("model_options", c10::IValue(options));
    root.write("vgg_source", c10::IValue(std::string("none")));
    root.write("data", c10::IValue(std::string("scan1: 2 samples (data)")));
    root.write("rng_state", at::arange(16, at::kByte), /*is_buffer=*/true);
    root.save_to((out / "training-small.ckpt").string());
  }
  // model::WriteStateDict's pickle (what LoadAnyModel reads as a state dict), with the "module."
  // prefix of a DataParallel release.
  m3vs::model::WriteStateDict(out / "state-dict-small.pt",
                              {{"module.feature.conv0.weight", at::ones({2, 3})},
                               {"module.feature.conv0.bias", at::zeros({2}, at::kDouble)}});
  std::printf("wrote %s/{model-small.ckpt,training-small.ckpt,state-dict-small.pt}\n", out.c_str());
  return 0;
}
