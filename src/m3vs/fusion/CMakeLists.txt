# fusion: depth-map filtering and fusion into point clouds (Eigen/OpenCV, no LibTorch).
m3vs_add_module(fusion SRCS
  consistency.cc
  depth_fusion.cc
  fusion_io.cc
  DEPS m3vs_io m3vs_util Eigen3::Eigen ${OpenCV_LIBS}
)
m3vs_add_test(fusion_test TORCH SRCS
  consistency_test.cc
  depth_camera_test.cc
  depth_fusion_test.cc
  DEPS m3vs_fusion
)
