m3vs_add_bench(synth_bench SRCS ${CMAKE_CURRENT_SOURCE_DIR}/synth_bench.cc DEPS m3vs_synth)
