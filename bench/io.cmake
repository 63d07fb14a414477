m3vs_add_bench(io_bench SRCS ${CMAKE_CURRENT_SOURCE_DIR}/io_bench.cc DEPS m3vs_io)
