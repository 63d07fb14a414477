m3vs_add_bench(eval_bench SRCS ${CMAKE_CURRENT_SOURCE_DIR}/eval_bench.cc DEPS m3vs_eval)
