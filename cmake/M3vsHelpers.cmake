# m3vs_add_module(NAME SRCS a.cc b.cc DEPS m3vs_util ... [TORCH])
#   Builds one layer of the library as a static library m3vs_<NAME>. TORCH modules link LibTorch
#   and reuse one precompiled header (src/m3vs/pch.h) so a one-file rebuild takes seconds.
# While several modules are developed side by side, M3VS_TOLERATE_MISSING_SOURCES skips listed
# sources that do not exist yet (with a warning) instead of failing the whole configure.
option(M3VS_TOLERATE_MISSING_SOURCES "Skip listed sources that do not exist" OFF)
function(m3vs_existing_sources out)
  set(result)
  foreach(src ${ARGN})
    if(M3VS_TOLERATE_MISSING_SOURCES AND NOT IS_ABSOLUTE ${src}
       AND NOT EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${src})
      message(WARNING "${CMAKE_CURRENT_SOURCE_DIR}: skipping missing source ${src}")
    else()
      list(APPEND result ${src})
    endif()
  endforeach()
  set(${out} ${result} PARENT_SCOPE)
endfunction()

function(m3vs_add_module NAME)
  cmake_parse_arguments(ARG "TORCH" "" "SRCS;DEPS" ${ARGN})
  set(target m3vs_${NAME})
  m3vs_existing_sources(ARG_SRCS ${ARG_SRCS})
  if(NOT ARG_SRCS)
    set(ARG_SRCS ${PROJECT_SOURCE_DIR}/src/m3vs/pch.cc)
  endif()
  add_library(${target} STATIC ${ARG_SRCS})
  target_include_directories(${target} PUBLIC
      $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/src> $<INSTALL_INTERFACE:include>)
  target_link_libraries(${target} PUBLIC ${ARG_DEPS} Threads::Threads)
  m3vs_set_warnings(${target})
  if(ARG_TORCH)
    target_link_libraries(${target} PUBLIC ${TORCH_LIBRARIES})
    m3vs_use_pch(${target})
  endif()
  set_property(GLOBAL APPEND PROPERTY M3VS_MODULES ${target})
endfunction()

# m3vs_add_test(NAME SRCS a_test.cc DEPS m3vs_x [TORCH])
#   One gtest binary per module; tests/testing.{h,cc} provides main (it seeds every test).
function(m3vs_add_test NAME)
  if(NOT M3VS_BUILD_TESTS)
    return()
  endif()
  cmake_parse_arguments(ARG "TORCH" "" "SRCS;DEPS" ${ARGN})
  m3vs_existing_sources(ARG_SRCS ${ARG_SRCS})
  if(NOT ARG_SRCS)
    return()
  endif()
  add_executable(${NAME} ${ARG_SRCS})
  target_link_libraries(${NAME} PRIVATE ${ARG_DEPS} m3vs_testing GTest::gtest)
  m3vs_set_warnings(${NAME})
  if(ARG_TORCH)
    m3vs_use_pch(${NAME})
  endif()
  gtest_discover_tests(${NAME} DISCOVERY_MODE PRE_TEST
      WORKING_DIRECTORY ${PROJECT_SOURCE_DIR}
      PROPERTIES ENVIRONMENT "M3VS_SOURCE_DIR=${PROJECT_SOURCE_DIR};M3VS_BINARY_DIR=${PROJECT_BINARY_DIR}")
endfunction()

function(m3vs_use_pch target)
  if(TARGET m3vs_pch)
    get_target_property(type ${target} TYPE)
    if(type STREQUAL "EXECUTABLE")
      # Executables would get -fPIE, which GCC refuses to combine with the -fPIC header.
      set_target_properties(${target} PROPERTIES POSITION_INDEPENDENT_CODE OFF)
      target_compile_options(${target} PRIVATE -fPIC)
    endif()
    target_precompile_headers(${target} REUSE_FROM m3vs_pch)
  endif()
endfunction()

function(m3vs_set_warnings target)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wno-unused-parameter
      -Wno-sign-compare -Wno-missing-field-initializers)
  if(M3VS_WERROR)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
endfunction()
