# train: the training loop, checkpoints, schedule and data-parallel training (LibTorch only).
m3vs_add_module(train TORCH SRCS
  checkpoint.cc
  distributed.cc
  json_text.cc
  lr_schedule.cc
  machine_peaks.cc
  profile.cc
  profile_flops.cc
  train_config.cc
  train_options.cc
  train_step.cc
  trainer.cc
  DEPS m3vs_model m3vs_loss m3vs_util
)
# The dataset adapter needs the data module (OpenCV), absent from the LibTorch-only build.
if(NOT M3VS_TORCH_ONLY)
  target_sources(m3vs_train PRIVATE adapt.cc dataset_source.cc training_data.cc)
  target_link_libraries(m3vs_train PUBLIC m3vs_data)
endif()
if(TARGET gloo)
  target_link_libraries(m3vs_train PUBLIC gloo)
endif()
option(M3VS_WITH_NCCL "Use NCCL for distributed training (CUDA LibTorch only)" OFF)
if(M3VS_WITH_NCCL)
  target_compile_definitions(m3vs_train PRIVATE M3VS_WITH_NCCL)
endif()
m3vs_add_test(train_test TORCH SRCS
  checkpoint_test.cc
  distributed_test.cc
  profile_test.cc
  trainer_test.cc
  DEPS m3vs_train
)
if(TARGET train_test AND NOT M3VS_TORCH_ONLY)
  target_sources(train_test PRIVATE training_data_test.cc)
endif()
# The profile test parses ToJson's output when the JSON library is there (not in M3VS_TORCH_ONLY).
if(TARGET train_test AND TARGET nlohmann_json::nlohmann_json)
  target_link_libraries(train_test PRIVATE nlohmann_json::nlohmann_json)
  target_compile_definitions(train_test PRIVATE M3VS_HAVE_NLOHMANN_JSON)
endif()
