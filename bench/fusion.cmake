m3vs_add_bench(fusion_bench SRCS ${CMAKE_CURRENT_SOURCE_DIR}/fusion_bench.cc DEPS m3vs_fusion)
# The analytic scene is a test fixture (tests/fixtures/fusion_test_scene.h).
target_include_directories(fusion_bench PRIVATE ${PROJECT_SOURCE_DIR})
