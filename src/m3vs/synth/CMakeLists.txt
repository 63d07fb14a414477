# synth: analytic synthetic scenes with exact GT, written in the DTU layouts (not a TORCH module).
m3vs_add_module(synth SRCS
  ground_truth.cc
  random_scene.cc
  render.cc
  rig.cc
  scene.cc
  synthesize.cc
  DEPS m3vs_io m3vs_util Eigen3::Eigen ${OpenCV_LIBS}
)
m3vs_add_test(synth_test SRCS
  scene_test.cc
  synth_test.cc
  DEPS m3vs_synth
)
