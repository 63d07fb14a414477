m3vs_add_module(model TORCH SRCS
  layers.cc
  feature_net.cc
  cost_volume.cc
  fused_cost_volume.cc
  cost_regularization.cc
  normal_depth.cc
  normal_depth_release.cc
  m3vsnet.cc
  checkpoint.cc
  DEPS m3vs_geometry m3vs_util
)
m3vs_add_test(model_test TORCH SRCS
  layers_test.cc
  feature_net_test.cc
  normal_depth_test.cc
  m3vsnet_test.cc
  checkpoint_test.cc
  fused_cost_volume_test.cc
  DEPS m3vs_model
)
