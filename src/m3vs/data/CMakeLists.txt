# data: MVS samples and batches, the DTU training / scan / BlendedMVS datasets, the factory that
# picks one for a data root (open_dataset.h) and resolution transforms.
m3vs_add_module(data TORCH SRCS
  blendedmvs_dataset.cc
  dataset.cc
  dtu_dataset.cc
  mixed_dataset.cc
  open_dataset.cc
  sample.cc
  scan_dataset.cc
  transforms.cc
  DEPS m3vs_io m3vs_geometry m3vs_util Eigen3::Eigen ${OpenCV_LIBS}
)
m3vs_add_test(data_test TORCH SRCS
  dataset_test.cc
  open_dataset_test.cc
  sample_test.cc
  transforms_test.cc
  DEPS m3vs_data
)
