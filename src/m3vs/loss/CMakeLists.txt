# loss: the M3VSNet multi-metric loss (pixel-wise + VGG16 feature-wise) and the supervised depth
# loss. LibTorch only.
m3vs_add_module(loss TORCH SRCS
  loss_config.cc
  loss_options.cc
  multi_metric_loss.cc
  pixel_loss.cc
  pixel_sampler.cc
  reproject.cc
  vgg16.cc
  vgg16_winograd.cc
  window_sum.cc
  DEPS m3vs_geometry m3vs_util
)
if(M3VS_HAVE_DNNL)
  set_source_files_properties(vgg16_winograd.cc PROPERTIES COMPILE_DEFINITIONS M3VS_HAVE_DNNL=1)
  target_include_directories(m3vs_loss SYSTEM PRIVATE ${M3VS_DNNL_INCLUDE_DIR})
  target_link_libraries(m3vs_loss PRIVATE ${M3VS_DNNL_LIBRARY})
endif()
m3vs_add_test(loss_test TORCH SRCS
  loss_config_test.cc
  loss_test.cc
  pixel_sampler_test.cc
  release_loss_test.cc
  vgg16_test.cc
  vgg16_winograd_test.cc
  window_sum_test.cc
  DEPS m3vs_loss
)
