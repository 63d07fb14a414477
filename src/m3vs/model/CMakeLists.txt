m3vs_add_module(model TORCH SRCS
  precision.cc
  layers.cc
  batch_norm_relu.cc
  feature_net.cc
  cost_volume.cc
  fused_cost_volume.cc
  fused_cost_volume_kernel.cc
  fused_cost_volume_fixed.cc
  direct_conv3d.cc
  direct_conv3d_grad.cc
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

# The fused cost volume's projection vectorises only when comparisons and selects may be
# evaluated unconditionally (no floating-point traps are enabled anywhere in m3vs).
set_source_files_properties(fused_cost_volume_fixed.cc PROPERTIES COMPILE_OPTIONS -fno-trapping-math)

# The direct 3-D convolution's SIMD rows: one translation unit per ISA, each with its own -m
# flags and without the precompiled header (they include no LibTorch); picked at run time.
# They form their own library, m3vs_model_kernels, so that model_kernels_test can check them
# without LibTorch in the sanitizer build of `make test-asan-core` (CI).
if(CMAKE_SYSTEM_PROCESSOR MATCHES "^(x86_64|AMD64|amd64)$" AND
   CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  add_library(m3vs_model_kernels STATIC
      direct_conv3d_avx512.cc direct_conv3d_avx512bf16.cc direct_conv3d_avx2.cc)
  target_include_directories(m3vs_model_kernels PUBLIC
      $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/src> $<INSTALL_INTERFACE:include>)
  m3vs_set_warnings(m3vs_model_kernels)
  set_source_files_properties(direct_conv3d_avx512.cc PROPERTIES
      COMPILE_OPTIONS "-mavx512f;-mavx2;-mfma")
  set_source_files_properties(direct_conv3d_avx512bf16.cc PROPERTIES
      COMPILE_OPTIONS "-mavx512f;-mavx512bw;-mavx512vl;-mavx512bf16;-mavx2;-mfma")
  set_source_files_properties(direct_conv3d_avx2.cc PROPERTIES COMPILE_OPTIONS "-mavx2;-mfma")
  target_link_libraries(m3vs_model PUBLIC m3vs_model_kernels)
  set_source_files_properties(direct_conv3d.cc PROPERTIES
      COMPILE_DEFINITIONS M3VS_HAVE_DIRECT_CONV3D)
  m3vs_add_test(model_kernels_test SRCS direct_conv3d_kernel_test.cc DEPS m3vs_model_kernels)
endif()
m3vs_add_test(model_test TORCH SRCS
  layers_test.cc
  batch_norm_relu_test.cc
  feature_net_test.cc
  normal_depth_test.cc
  m3vsnet_test.cc
  precision_test.cc
  checkpoint_test.cc
  model_file_test.cc
  zip_check_test.cc
  fused_cost_volume_test.cc
  direct_conv3d_test.cc
  DEPS m3vs_model
)
