m3vs_add_bench(model_bench TORCH SRCS ${CMAKE_CURRENT_SOURCE_DIR}/model_bench.cc DEPS m3vs_model)
