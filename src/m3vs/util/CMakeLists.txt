m3vs_add_module(util TORCH SRCS
  config_values.cc
  cpu_allocator.cc
  cpu_features.cc
  errors.cc
  file_utils.cc
  logging.cc
  parallel.cc
  progress.cc
  system.cc
  tensor_checks.cc
)
m3vs_add_test(util_test TORCH SRCS util_test.cc cpu_allocator_test.cc cpu_features_test.cc parallel_test.cc
  file_utils_test.cc DEPS m3vs_util)
