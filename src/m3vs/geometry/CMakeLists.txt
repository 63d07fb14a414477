m3vs_add_module(geometry TORCH SRCS
  camera.cc
  projection.cc
  homography_warp.cc
  views.cc
  DEPS m3vs_util
)
m3vs_add_test(geometry_test TORCH SRCS
  camera_test.cc
  homography_warp_test.cc
  views_test.cc
  DEPS m3vs_geometry
)
