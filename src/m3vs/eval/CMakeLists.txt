# eval: depth metrics and point-cloud protocols (DTU, Tanks and Temples, plain clouds); Eigen,
# OpenCV, nanoflann, nlohmann_json; no LibTorch.
m3vs_add_module(eval SRCS
  cloud_eval.cc
  depth_metrics.cc
  dtu_eval.cc
  error_cloud.cc
  nearest_neighbor.cc
  point_sampling.cc
  sparse_eval.cc
  sparse_eval_report.cc
  tnt_eval.cc
  DEPS m3vs_io m3vs_util Eigen3::Eigen ${OpenCV_LIBS} nlohmann_json::nlohmann_json
)
target_include_directories(m3vs_eval PRIVATE ${NANOFLANN_INCLUDE_DIR})
m3vs_add_test(eval_test TORCH SRCS
  cloud_eval_test.cc
  depth_metrics_test.cc
  sparse_eval_test.cc
  DEPS m3vs_eval
)
