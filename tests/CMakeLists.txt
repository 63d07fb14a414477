add_library(m3vs_testing STATIC testing.cc)
target_include_directories(m3vs_testing PUBLIC ${PROJECT_SOURCE_DIR}/src ${PROJECT_SOURCE_DIR})
target_link_libraries(m3vs_testing PUBLIC GTest::gtest ${TORCH_LIBRARIES})
m3vs_use_pch(m3vs_testing)

# End-to-end tests over several modules (they sit above every module they use).
if(NOT M3VS_TORCH_ONLY)
  m3vs_add_test(integration_test TORCH SRCS
    learning_test.cc
    precision_test.cc
    real_scan_test.cc
    DEPS m3vs_train m3vs_infer m3vs_eval m3vs_synth m3vs_data
  )
endif()
