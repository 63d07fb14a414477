cmake_minimum_required(VERSION 3.18)
project(m3vs VERSION 0.1.0 LANGUAGES CXX)

# M3VS_TORCH_ONLY builds the modules that need nothing but LibTorch (util, geometry, model, loss,
# train): this is how the project is built against an official CUDA LibTorch on a GPU machine that
# has none of the Debian packages.
option(M3VS_TORCH_ONLY "Build only the LibTorch-only modules (util geometry model loss train)" OFF)
option(M3VS_BUILD_TESTS "Build the gtest binaries" ON)
option(M3VS_BUILD_BENCH "Build the Google Benchmark programs" ON)
option(M3VS_WERROR "Treat warnings as errors" OFF)
# AddressSanitizer + UndefinedBehaviorSanitizer for m3vs's own code (`make test-asan`,
# scripts/test-asan.sh, docs/reliability.md). The libraries it links (LibTorch, OpenCV) are not
# instrumented; UBSan's vptr check is off because their RTTI is not visible to it.
option(M3VS_SANITIZE "Build with -fsanitize=address,undefined" OFF)
if(M3VS_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-sanitize=vptr
                      -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

# The fuzz build (`make fuzz`, docs/reliability.md "Fuzzing"), configured in its own folder:
#   cmake -S . -B build-fuzz -G Ninja -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ \
#         -DM3VS_FUZZ=ON -DCMAKE_BUILD_TYPE=RelWithDebInfo
# Everything it compiles gets the harnesses' instrumentation without libFuzzer's main, so that
# the gtest binaries of the LibTorch-free modules (`make test-asan-core`) reuse the harnesses'
# m3vs_pch and libraries (a precompiled header must be built with the options of its users).
option(M3VS_FUZZ "Build the libFuzzer harnesses (fuzz/; needs clang)" OFF)
if(M3VS_FUZZ)
  if(M3VS_SANITIZE)
    message(FATAL_ERROR "M3VS_FUZZ already builds with ASan+UBSan: leave M3VS_SANITIZE off")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined
                      -g -O1 -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "" FORCE)
endif()

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)
include(M3vsHelpers)
include(M3vsDependencies)

enable_testing()
add_subdirectory(src/m3vs)
if(M3VS_BUILD_BENCH AND NOT M3VS_TORCH_ONLY)
  add_subdirectory(bench)
endif()

# The layer rules of docs/architecture.md, checked on every test run.
add_test(NAME check_layers COMMAND bash ${PROJECT_SOURCE_DIR}/scripts/check-layers.sh)
# The formatting of every tracked source (Debian's clang-format 14, .clang-format; `make format`
# fixes it). Needs the git checkout and clang-format (scripts/install-deps.sh --tests).
add_test(NAME check_format COMMAND bash ${PROJECT_SOURCE_DIR}/scripts/format.sh --check)

# Fuzzing (docs/reliability.md, `make fuzz`): libFuzzer harnesses for the file parsers, built with
# clang and ASan+UBSan in a separate build folder (fuzz/CMakeLists.txt).
if(M3VS_FUZZ)
  add_subdirectory(fuzz)
endif()
