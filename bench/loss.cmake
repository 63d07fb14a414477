m3vs_add_bench(loss_bench TORCH SRCS ${CMAKE_CURRENT_SOURCE_DIR}/loss_bench.cc DEPS m3vs_loss)
