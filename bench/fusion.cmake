m3vs_add_bench(fusion_bench SRCS ${CMAKE_CURRENT_SOURCE_DIR}/fusion_bench.cc DEPS m3vs_fusion)
