# Google Benchmark programs. Results and the commands that produced them live in BENCHMARKS.md.
# Each module's benchmark is added here as m3vs_add_bench(NAME SRCS ... DEPS ...).
function(m3vs_add_bench NAME)
  cmake_parse_arguments(ARG "TORCH" "" "SRCS;DEPS" ${ARGN})
  add_executable(${NAME} ${ARG_SRCS})
  target_link_libraries(${NAME} PRIVATE ${ARG_DEPS} benchmark::benchmark)
  if(ARG_TORCH)
    m3vs_use_pch(${NAME})
  endif()
endfunction()

file(GLOB m3vs_bench_lists ${CMAKE_CURRENT_SOURCE_DIR}/*.cmake)
foreach(f ${m3vs_bench_lists})
  include(${f})
endforeach()
