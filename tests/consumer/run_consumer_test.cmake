# Installs the built library into a scratch prefix, then configures, builds and runs a small
# outside project that finds it with find_package(clbvh) and links clbvh::clbvh: one program on
# the current names, one on the names that moved in 0.2 (CHANGELOG.md).
file(REMOVE_RECURSE ${WORK_DIR})
set(prefix ${WORK_DIR}/prefix)
execute_process(COMMAND ${CMAKE_COMMAND} --install ${BUILD_DIR} --prefix ${prefix}
                RESULT_VARIABLE rc)
if(rc)
  message(FATAL_ERROR "cmake --install failed: ${rc}")
endif()
execute_process(COMMAND ${CMAKE_COMMAND} -S ${SOURCE_DIR} -B ${WORK_DIR}/build
                -DCMAKE_PREFIX_PATH=${prefix} -DCMAKE_BUILD_TYPE=Release RESULT_VARIABLE rc)
if(rc)
  message(FATAL_ERROR "configuring the consumer failed: ${rc}")
endif()
# The program on the current names builds without a deprecation warning; the one on the names
# that moved (CHANGELOG.md) builds too, warning at its uses of them.
foreach(target consumer consumer_old_names)
  execute_process(COMMAND ${CMAKE_COMMAND} --build ${WORK_DIR}/build --target ${target}
                  RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
  message("${out}")
  if(rc)
    message(FATAL_ERROR "building ${target} failed: ${rc}")
  endif()
  string(FIND "${out}" "deprecated" warned)
  if(target STREQUAL "consumer" AND NOT warned EQUAL -1)
    message(FATAL_ERROR "${target}: a deprecation warning without an old name in the program")
  elseif(target STREQUAL "consumer_old_names" AND warned EQUAL -1)
    message(FATAL_ERROR "${target}: the old names compiled without a deprecation warning")
  endif()
  execute_process(COMMAND ${WORK_DIR}/build/${target} RESULT_VARIABLE rc OUTPUT_VARIABLE out
                  ERROR_VARIABLE out)
  message("${out}")
  if(rc)
    message(FATAL_ERROR "${target} failed: ${rc}")
  endif()
endforeach()
