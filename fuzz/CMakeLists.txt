# libFuzzer harnesses for m3vs's file parsers (docs/reliability.md, "Fuzzing"). Included by the
# top-level CMakeLists.txt when M3VS_FUZZ=ON; needs clang (libFuzzer, ASan, UBSan).
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "M3VS_FUZZ needs clang: -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++")
endif()

set(M3VS_FUZZ_SANITIZERS address,undefined)
set(M3VS_FUZZ_COMMON_FLAGS -g -O1 -fno-omit-frame-pointer -fno-sanitize-recover=undefined)

# The parsers' libraries (and what they link) get the instrumentation without libFuzzer's main.
# m3vs_pch is included: every LibTorch module reuses its precompiled header, whose options must
# match (so m3vs_geometry, which m3vs_model links, is instrumented too). LibTorch itself is not.
foreach(lib m3vs_pch m3vs_util m3vs_io m3vs_eval m3vs_geometry m3vs_model)
  if(TARGET ${lib})
    target_compile_options(${lib} PRIVATE
        -fsanitize=fuzzer-no-link,${M3VS_FUZZ_SANITIZERS} ${M3VS_FUZZ_COMMON_FLAGS})
  endif()
endforeach()

add_custom_target(m3vs_fuzz)

# m3vs_add_fuzzer(NAME DEPS m3vs_x ...): fuzz/fuzz_NAME.cc -> build-fuzz/fuzz/fuzz_NAME
# SRCS: library sources compiled into the harness itself (a module's one file, instead of
# building its whole library).
function(m3vs_add_fuzzer NAME)
  cmake_parse_arguments(ARG "" "" "DEPS;SRCS" ${ARGN})
  set(target fuzz_${NAME})
  add_executable(${target} ${target}.cc fuzz_util.h ${ARG_SRCS})
  target_link_libraries(${target} PRIVATE ${ARG_DEPS})
  target_include_directories(${target} PRIVATE ${PROJECT_SOURCE_DIR} ${PROJECT_SOURCE_DIR}/src)
  target_compile_options(${target} PRIVATE
      -fsanitize=fuzzer,${M3VS_FUZZ_SANITIZERS} ${M3VS_FUZZ_COMMON_FLAGS} -Wall -Wextra)
  target_link_options(${target} PRIVATE -fsanitize=fuzzer,${M3VS_FUZZ_SANITIZERS})
  add_dependencies(m3vs_fuzz ${target})
endfunction()

m3vs_add_fuzzer(mvsnet_cam DEPS m3vs_io)
m3vs_add_fuzzer(pair DEPS m3vs_io)
m3vs_add_fuzzer(pfm DEPS m3vs_io)
m3vs_add_fuzzer(ply DEPS m3vs_io)
m3vs_add_fuzzer(colmap_text DEPS m3vs_io)
m3vs_add_fuzzer(colmap_binary DEPS m3vs_io)
m3vs_add_fuzzer(mat DEPS m3vs_io)
m3vs_add_fuzzer(config_json DEPS m3vs_io)
m3vs_add_fuzzer(config_yaml DEPS m3vs_io)
m3vs_add_fuzzer(config_toml DEPS m3vs_io)
m3vs_add_fuzzer(sparse_gt DEPS m3vs_eval)
# The three model-file formats (model/model_file.h) and the training-checkpoint reader; only
# train/checkpoint.cc of the train module (it needs nothing above model).
m3vs_add_fuzzer(checkpoint DEPS m3vs_model SRCS ${PROJECT_SOURCE_DIR}/src/m3vs/train/checkpoint.cc)
# The checkpoint seeds' writer (fuzz/tools/make_checkpoint_seeds.cc), built only on request.
add_executable(fuzz_make_checkpoint_seeds EXCLUDE_FROM_ALL tools/make_checkpoint_seeds.cc)
target_link_libraries(fuzz_make_checkpoint_seeds PRIVATE m3vs_model)
target_link_options(fuzz_make_checkpoint_seeds PRIVATE -fsanitize=${M3VS_FUZZ_SANITIZERS})
