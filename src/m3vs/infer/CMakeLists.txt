# infer: depth, confidence and normal maps for scan folders with a trained model.
m3vs_add_module(infer TORCH SRCS
  depth_inference.cc
  DEPS m3vs_model m3vs_data m3vs_io m3vs_util ${OpenCV_LIBS}
)
# The test writes a training checkpoint (train::SaveCheckpoint) to load it.
m3vs_add_test(infer_test TORCH SRCS
  depth_inference_test.cc
  DEPS m3vs_infer m3vs_train
)
