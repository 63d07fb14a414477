# io: file formats (cam.txt, pair.txt, PFM, PLY, images, .mat) and the DTU layouts.
m3vs_add_module(io SRCS
  colmap_import.cc
  colmap_model.cc
  colmap_model_binary.cc
  config_file.cc
  image.cc
  layout.cc
  layout_check.cc
  layout_check_training.cc
  layout_report.cc
  mat_file.cc
  mvsnet_cam.cc
  pfm.cc
  ply.cc
  text_tokens.cc
  visualize.cc
  DEPS m3vs_util Eigen3::Eigen ${OpenCV_LIBS} PkgConfig::MATIO
)
m3vs_add_test(io_test TORCH SRCS
  colmap_import_test.cc
  colmap_model_test.cc
  config_file_test.cc
  io_test.cc
  io_failure_test.cc
  io_malformed_test.cc
  io_malformed_text_cases.cc
  io_malformed_binary_cases.cc
  layout_check_test.cc
  visualize_test.cc
  DEPS m3vs_io
)
# Config files (JSON, YAML, TOML) for the commands' option structs.
target_link_libraries(m3vs_io PRIVATE nlohmann_json::nlohmann_json yaml-cpp tomlplusplus::tomlplusplus)
