# pipeline: the main jobs in one call (reconstruct, demo) and their report pages; the top layer
# of the library, above every module it chains, so that applications and tests can call it.
m3vs_add_module(pipeline TORCH SRCS
  default_model.cc
  demo.cc
  reconstruct.cc
  summary_page.cc
  DEPS m3vs_infer m3vs_fusion m3vs_eval m3vs_train m3vs_synth m3vs_data m3vs_io m3vs_util
       nlohmann_json::nlohmann_json ${OpenCV_LIBS}
)
target_compile_definitions(m3vs_pipeline PRIVATE M3VS_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
