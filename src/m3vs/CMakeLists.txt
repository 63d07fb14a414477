# Layers, bottom to top. A module may include only modules listed before it (see docs/architecture.md;
# scripts/check-layers.sh enforces it):
#   util -> geometry -> io -> synth, data -> model, loss -> train -> infer -> fusion, eval ->
#   pipeline -> cli
# geometry, model, loss and train (and util) need LibTorch only; M3VS_TORCH_ONLY builds just those.
add_library(m3vs_pch OBJECT pch.cc)
target_link_libraries(m3vs_pch PUBLIC ${TORCH_LIBRARIES})
target_precompile_headers(m3vs_pch PRIVATE pch.h)
m3vs_set_warnings(m3vs_pch)

if(M3VS_TORCH_ONLY)
  set(M3VS_LAYERS util geometry model loss train)
else()
  set(M3VS_LAYERS util geometry io synth data model loss train infer fusion eval pipeline)
endif()

# tests/ holds the shared gtest main and helpers (testing.h).
if(M3VS_BUILD_TESTS)
  add_subdirectory(${PROJECT_SOURCE_DIR}/tests ${PROJECT_BINARY_DIR}/tests)
endif()

foreach(layer ${M3VS_LAYERS})
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${layer}/CMakeLists.txt)
    add_subdirectory(${layer})
  endif()
endforeach()

# The one library `m3vs`: every module, for applications that embed m3vs.
get_property(m3vs_modules GLOBAL PROPERTY M3VS_MODULES)
add_library(m3vs INTERFACE)
add_library(m3vs::m3vs ALIAS m3vs)
target_link_libraries(m3vs INTERFACE ${m3vs_modules})

if(NOT M3VS_TORCH_ONLY AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/cli/CMakeLists.txt)
  add_subdirectory(cli)
endif()
