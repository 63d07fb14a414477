add_library(m3vs_testing STATIC testing.cc)
target_include_directories(m3vs_testing PUBLIC ${PROJECT_SOURCE_DIR}/src ${PROJECT_SOURCE_DIR})
target_link_libraries(m3vs_testing PUBLIC GTest::gtest ${TORCH_LIBRARIES})
m3vs_use_pch(m3vs_testing)
