# Finds every dependency. In M3VS_TORCH_ONLY mode only LibTorch (and optionally GTest) is needed.
find_program(M3VS_CCACHE ccache)
if(M3VS_CCACHE)
  # PCH and ccache agree only with this sloppiness (ccache manual, "Precompiled headers").
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CMAKE_COMMAND} -E env
      CCACHE_SLOPPINESS=pch_defines,time_macros,include_file_mtime,include_file_ctime ${M3VS_CCACHE})
endif()

find_package(Torch REQUIRED)
# ATen's at::parallel_for is an inline template: without OpenMP (_OPENMP) in m3vs's own
# translation units it runs its body on one thread, so the direct 3-D convolution, the fused cost
# volume and the pixel sampler used one core of two. -fopenmp gives them ATen's pool (the same
# libgomp as Debian's LibTorch; an official LibTorch bundles its own copy, so no m3vs kernel
# relies on thread ids). The clang fuzz build keeps them serial (its libomp is not LibTorch's
# runtime).
if(NOT M3VS_FUZZ)
  find_package(OpenMP COMPONENTS CXX)
  if(OpenMP_CXX_FOUND)
    list(APPEND TORCH_LIBRARIES OpenMP::OpenMP_CXX)
  else()
    message(WARNING "OpenMP not found: m3vs's own kernels (at::parallel_for) run on one thread")
  endif()
endif()
find_package(Threads REQUIRED)

# oneDNN called directly for VGG16's Winograd convolutions (loss/vgg16_winograd.h), only where
# LibTorch links the same shared libdnnl (Debian's 2.x), so one oneDNN runs in the process. An
# official LibTorch carries its own copy inside libtorch_cpu: there VGG16 runs through ATen.
option(M3VS_WITH_DNNL "Run VGG16 on oneDNN's Winograd convolutions where LibTorch links libdnnl" ON)
set(M3VS_HAVE_DNNL OFF)
if(M3VS_WITH_DNNL)
  find_path(M3VS_DNNL_INCLUDE_DIR dnnl.hpp)
  find_library(M3VS_DNNL_LIBRARY dnnl)
  find_library(M3VS_TORCH_CPU_LIBRARY torch_cpu HINTS "${TORCH_INSTALL_PREFIX}/lib")
  set(why "")
  if(NOT M3VS_DNNL_INCLUDE_DIR OR NOT M3VS_DNNL_LIBRARY)
    set(why "no oneDNN headers or library (apt-get install libdnnl-dev)")
  elseif(NOT M3VS_TORCH_CPU_LIBRARY OR NOT CMAKE_OBJDUMP)
    set(why "cannot inspect libtorch_cpu")
  else()
    find_file(M3VS_DNNL_VERSION_H oneapi/dnnl/dnnl_version.h HINTS "${M3VS_DNNL_INCLUDE_DIR}")
    file(STRINGS "${M3VS_DNNL_VERSION_H}" dnnl_major REGEX "define DNNL_VERSION_MAJOR")
    execute_process(COMMAND ${CMAKE_OBJDUMP} -p ${M3VS_TORCH_CPU_LIBRARY}
                    OUTPUT_VARIABLE torch_dynamic ERROR_QUIET)
    if(NOT dnnl_major MATCHES "MAJOR +2$")
      set(why "oneDNN ${dnnl_major} is not 2.x")
    elseif(NOT torch_dynamic MATCHES "NEEDED +libdnnl")
      set(why "LibTorch does not link the shared libdnnl")
    else()
      set(M3VS_HAVE_DNNL ON)
    endif()
  endif()
  if(M3VS_HAVE_DNNL)
    message(STATUS "oneDNN ${M3VS_DNNL_LIBRARY}: VGG16 runs on its Winograd convolutions")
  else()
    message(STATUS "VGG16 runs through ATen: ${why}")
  endif()
endif()

if(NOT M3VS_TORCH_ONLY)
  find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
  find_package(Eigen3 3.3 REQUIRED NO_MODULE)
  find_package(CLI11 REQUIRED)
  find_package(fmt REQUIRED)
  find_package(spdlog REQUIRED)
  find_package(nlohmann_json REQUIRED)
  find_package(PkgConfig REQUIRED)
  pkg_check_modules(MATIO REQUIRED IMPORTED_TARGET matio)
  find_path(NANOFLANN_INCLUDE_DIR nanoflann.hpp REQUIRED)
  find_package(yaml-cpp REQUIRED)
  find_package(tomlplusplus REQUIRED)
  find_package(Gloo QUIET)
endif()

if(M3VS_BUILD_TESTS)
  find_package(GTest QUIET)
  if(NOT GTest_FOUND)
    message(STATUS "GTest not found: tests are not built")
    set(M3VS_BUILD_TESTS OFF)
  else()
    include(GoogleTest)
  endif()
endif()
if(M3VS_BUILD_BENCH AND NOT M3VS_TORCH_ONLY)
  find_package(benchmark QUIET)
  if(NOT benchmark_FOUND)
    set(M3VS_BUILD_BENCH OFF)
  endif()
endif()
