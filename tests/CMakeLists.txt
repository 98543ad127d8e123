find_package(GTest REQUIRED)
include(GoogleTest)

# One test executable, so the OpenCL context and programs are created once per process.
file(GLOB CLBVH_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cpp
     ${CMAKE_CURRENT_SOURCE_DIR}/support/*.cpp)
add_executable(clbvh_tests ${CLBVH_TEST_SOURCES})
find_package(ZLIB REQUIRED)
target_link_libraries(clbvh_tests PRIVATE clbvh_internal GTest::gtest GTest::gtest_main ZLIB::ZLIB)
target_compile_definitions(clbvh_tests PRIVATE
  CLBVH_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data"
  CLBVH_SHARED_SCENES_DIR="${PROJECT_SOURCE_DIR}/../shared/scenes")

# PoCL compiles each kernel once into this cache; later runs load it in milliseconds.
set(CLBVH_TEST_ENV "POCL_CACHE_DIR=${PROJECT_BINARY_DIR}/pocl-cache")
gtest_discover_tests(clbvh_tests
  PROPERTIES ENVIRONMENT "${CLBVH_TEST_ENV}" LABELS unit
  DISCOVERY_TIMEOUT 60)

# An outside project builds against the installed package: cmake --install, find_package(clbvh).
add_test(NAME Install.FindPackageConsumer
  COMMAND ${CMAKE_COMMAND} -DBUILD_DIR=${PROJECT_BINARY_DIR}
          -DSOURCE_DIR=${CMAKE_CURRENT_SOURCE_DIR}/consumer
          -DWORK_DIR=${PROJECT_BINARY_DIR}/install-test -DCONFIG=$<CONFIG>
          -P ${CMAKE_CURRENT_SOURCE_DIR}/consumer/run_consumer_test.cmake)
set_tests_properties(Install.FindPackageConsumer PROPERTIES LABELS install
  ENVIRONMENT "${CLBVH_TEST_ENV}")

# No OpenCL platform at all: the tool fails with a message saying how to install PoCL.
if(TARGET clbvh_cli)
  add_test(NAME Context.NoPlatformSaysHowToInstallPocl COMMAND clbvh_cli info)
  set_tests_properties(Context.NoPlatformSaysHowToInstallPocl PROPERTIES LABELS unit
    ENVIRONMENT "OCL_ICD_VENDORS=${PROJECT_BINARY_DIR}/no-icd-here;OCL_ICD_FILENAMES="
    PASS_REGULAR_EXPRESSION "no OpenCL platform found.*pocl-opencl-icd")
  add_test(NAME Tool.InfoListsTheChosenDevice COMMAND clbvh_cli info)
  set_tests_properties(Tool.InfoListsTheChosenDevice PROPERTIES LABELS unit
    ENVIRONMENT "${CLBVH_TEST_ENV}" PASS_REGULAR_EXPRESSION "a default Context chooses")
endif()

# The portability label: the Portability.* tests on every OpenCL implementation installed, each
# with both kernel shapes (scripts/portability.sh; skipped where the implementation is absent).
foreach(impl pocl rusticl oclgrind)
  foreach(shape cpu gpu)
    add_test(NAME Portability.${impl}.${shape}
      COMMAND ${PROJECT_SOURCE_DIR}/scripts/portability.sh ${impl} ${shape} ${PROJECT_BINARY_DIR})
    # COST: the slowest tests start first under ctest -j (Oclgrind runs about 100x slower).
    if(impl STREQUAL "oclgrind")
      set(cost 300)
    else()
      set(cost 60)
    endif()
    set_tests_properties(Portability.${impl}.${shape} PROPERTIES LABELS portability
      SKIP_RETURN_CODE 77 TIMEOUT 1200 COST ${cost})
  endforeach()
endforeach()

# docs/RESULTS.md is what scripts/results.py writes from the committed benchmark lines.
find_package(Python3 COMPONENTS Interpreter)
if(Python3_Interpreter_FOUND)
  add_test(NAME Docs.ResultsPageIsGeneratedFromTheBenchmarkLines
    COMMAND Python3::Interpreter scripts/results.py --check docs/RESULTS.md
            docs/bench_quick.jsonl.gz
    WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
  set_tests_properties(Docs.ResultsPageIsGeneratedFromTheBenchmarkLines PROPERTIES LABELS unit)
  # The quick benchmark as a user runs it: exits 0, every builder and traversal, hits agree.
  if(TARGET clbvh_cli)
    add_test(NAME Tool.QuickBenchmarkRunsEveryBuilderAndTraversal
      COMMAND Python3::Interpreter ${CMAKE_CURRENT_SOURCE_DIR}/tool/bench_smoke.py
              $<TARGET_FILE:clbvh_cli>
      WORKING_DIRECTORY ${PROJECT_BINARY_DIR})
    set_tests_properties(Tool.QuickBenchmarkRunsEveryBuilderAndTraversal PROPERTIES LABELS unit
      ENVIRONMENT "${CLBVH_TEST_ENV}" TIMEOUT 600 COST 80)
  endif()
endif()
