m3vs_add_module(util TORCH SRCS
  config_values.cc
  cpu_allocator.cc
  errors.cc
  file_utils.cc
  logging.cc
  progress.cc
  system.cc
  tensor_checks.cc
)
m3vs_add_test(util_test TORCH SRCS util_test.cc cpu_allocator_test.cc DEPS m3vs_util)
