cmake_minimum_required(VERSION 3.25)
project(clbvh VERSION 0.1.0 DESCRIPTION "BVH build and traversal in OpenCL kernels" LANGUAGES CXX)

include(CTest)  # defines BUILD_TESTING (on by default)
option(CLBVH_BUILD_TESTS "Build the GoogleTest suite" ${PROJECT_IS_TOP_LEVEL})
option(CLBVH_BUILD_TOOLS "Build the clbvh command-line tool and its benchmarks" ${PROJECT_IS_TOP_LEVEL})
option(CLBVH_SANITIZE "Build everything with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(CLBVH_FUZZ "Build the libFuzzer targets (needs clang)" OFF)
option(CLBVH_INSTALL "Generate the install target" ${PROJECT_IS_TOP_LEVEL})

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

find_package(OpenCL REQUIRED)
find_package(glm REQUIRED)
find_package(tinyobjloader REQUIRED)
find_package(ZLIB REQUIRED)
find_path(CLBVH_STB_INCLUDE_DIR stb_image_write.h PATH_SUFFIXES stb REQUIRED)

# Warnings for our own targets only (pbrt's pbrt_warnings pattern).
add_library(clbvh_warnings INTERFACE)
target_compile_options(clbvh_warnings INTERFACE -Wall -Wextra -Wpedantic -Wshadow -Wconversion
                       -Wno-sign-conversion)
if(CLBVH_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "CLBVH_FUZZ needs clang (cmake -DCMAKE_CXX_COMPILER=clang++)")
  endif()
  # Coverage instrumentation and AddressSanitizer everywhere; the fuzzers link libFuzzer.
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()
if(CLBVH_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

# --- kernels embedded as strings at build time --------------------------------------------
file(GLOB_RECURSE CLBVH_KERNEL_FILES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/kernels/*.cl
     ${PROJECT_SOURCE_DIR}/kernels/*.h)
set(CLBVH_EMBEDDED ${PROJECT_BINARY_DIR}/generated/embedded_kernels.cpp)
add_custom_command(
  OUTPUT ${CLBVH_EMBEDDED}
  COMMAND ${CMAKE_COMMAND} -DOUTPUT=${CLBVH_EMBEDDED} -DKERNEL_DIR=${PROJECT_SOURCE_DIR}/kernels
          -P ${PROJECT_SOURCE_DIR}/cmake/embed_kernels.cmake
  DEPENDS ${CLBVH_KERNEL_FILES} ${PROJECT_SOURCE_DIR}/cmake/embed_kernels.cmake
  COMMENT "Embedding OpenCL kernels")

# --- the library ---------------------------------------------------------------------------
file(GLOB CLBVH_LIB_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/lib/*.cpp
     ${PROJECT_SOURCE_DIR}/host/*.cpp)
add_library(clbvh ${CLBVH_LIB_SOURCES} ${CLBVH_EMBEDDED})
add_library(clbvh::clbvh ALIAS clbvh)
target_compile_features(clbvh PUBLIC cxx_std_20)
set_target_properties(clbvh PROPERTIES CXX_EXTENSIONS OFF POSITION_INDEPENDENT_CODE ON
                                       VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR})
target_include_directories(clbvh
  PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/lib/include> $<INSTALL_INTERFACE:include>
  PRIVATE ${PROJECT_SOURCE_DIR} ${CLBVH_STB_INCLUDE_DIR})
target_compile_definitions(clbvh PRIVATE CL_HPP_TARGET_OPENCL_VERSION=300
                           CL_HPP_MINIMUM_OPENCL_VERSION=110 CL_TARGET_OPENCL_VERSION=300
                           CLBVH_VERSION="${PROJECT_VERSION}")
# The CPU references must do the kernels' float operations one rounding at a time, never fused
# (the kernels say #pragma OPENCL FP_CONTRACT OFF); the sources also pin it with pragmas.
target_compile_options(clbvh PRIVATE -ffp-contract=off)
target_link_libraries(clbvh PUBLIC glm::glm PRIVATE OpenCL::OpenCL tinyobjloader::tinyobjloader ZLIB::ZLIB
                      $<BUILD_INTERFACE:clbvh_warnings>)
# The brute-force oracle is the test suite's ground truth and its largest host cost: under
# AddressSanitizer it ran 5x slower and made up 98% of the time of the slowest sanitized tests
# (Trace.MatchesOracleOnIcosphere 64 s against 12 s plain), and UBSan's pointer-overflow checks
# of its corner indexing cost as much again. Its loops read only the corner array they size
# themselves, so the sanitized build leaves out those two checks there (and keeps it at -O2
# where scripts/sanitize.sh compiles the rest at -O1); the rest of UBSan stays.
if(CLBVH_SANITIZE)
  set_source_files_properties(${PROJECT_SOURCE_DIR}/lib/oracle.cpp PROPERTIES
                              COMPILE_OPTIONS "-fno-sanitize=address,pointer-overflow;-O2")
endif()

# (opencl.hpp of Debian 12 fails to compile with a minimum of 120: it then calls a helper it
# only defines below 120; 110 keeps the 1.2 API and compiles.)
# Internal headers (lib/, host/, kernels/types.h) for the in-tree tools and tests.
add_library(clbvh_internal INTERFACE)
target_include_directories(clbvh_internal INTERFACE ${PROJECT_SOURCE_DIR})
target_compile_definitions(clbvh_internal INTERFACE CL_HPP_TARGET_OPENCL_VERSION=300
                           CL_HPP_MINIMUM_OPENCL_VERSION=110 CL_TARGET_OPENCL_VERSION=300)
target_link_libraries(clbvh_internal INTERFACE clbvh OpenCL::OpenCL clbvh_warnings)

# --- the command-line tool (info, bench, render) -------------------------------------------
if(CLBVH_BUILD_TOOLS)
  file(GLOB CLBVH_TOOL_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/tools/*.cpp
       ${PROJECT_SOURCE_DIR}/benchmarks/*.cpp)
  add_executable(clbvh_cli ${CLBVH_TOOL_SOURCES})
  set_target_properties(clbvh_cli PROPERTIES OUTPUT_NAME clbvh)
  target_include_directories(clbvh_cli SYSTEM PRIVATE ${CLBVH_STB_INCLUDE_DIR})
  target_link_libraries(clbvh_cli PRIVATE clbvh_internal)
  target_compile_definitions(clbvh_cli PRIVATE
    CLBVH_DEFAULT_SCENES_DIR="${PROJECT_SOURCE_DIR}/../shared/scenes")
  # Embree 3 (Debian: libembree-dev) is the benchmark's optional peer; without it the benchmark
  # says "Embree not found" and measures clbvh alone. Nothing else links it.
  find_package(embree 3 CONFIG QUIET)
  if(embree_FOUND)
    message(STATUS "clbvh bench: Embree ${EMBREE_VERSION} found, measured as the peer")
    target_compile_definitions(clbvh_cli PRIVATE CLBVH_HAVE_EMBREE=1)
    target_link_libraries(clbvh_cli PRIVATE embree)
  else()
    message(STATUS "clbvh bench: Embree not found (libembree-dev); the benchmark skips the peer")
  endif()
endif()

if(CLBVH_BUILD_TESTS AND BUILD_TESTING)
  add_subdirectory(tests)
endif()

if(CLBVH_FUZZ)
  file(GLOB CLBVH_FUZZERS CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/tests/fuzz/*_fuzz.cpp)
  foreach(source IN LISTS CLBVH_FUZZERS)
    get_filename_component(name ${source} NAME_WE)
    add_executable(${name} ${source})
    target_link_libraries(${name} PRIVATE clbvh_internal)
    target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  endforeach()
endif()

if(CLBVH_INSTALL)
  include(cmake/install.cmake)
endif()
