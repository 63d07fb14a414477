m3vs_add_module(model TORCH SRCS
  precision.cc
  layers.cc
  feature_net.cc
  cost_volume.cc
  fused_cost_volume.cc
  fused_cost_volume_kernel.cc
  cost_regularization.cc
  normal_depth.cc
  normal_depth_release.cc
  m3vsnet.cc
  stage_observer.cc
  checkpoint.cc
  model_file.cc
  zip_check.cc
  DEPS m3vs_geometry m3vs_util
)
m3vs_add_test(model_test TORCH SRCS
  layers_test.cc
  feature_net_test.cc
  normal_depth_test.cc
  m3vsnet_test.cc
  precision_test.cc
  checkpoint_test.cc
  model_file_test.cc
  zip_check_test.cc
  fused_cost_volume_test.cc
  DEPS m3vs_model
)
