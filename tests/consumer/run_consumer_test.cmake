# Installs the build into a scratch prefix, then configures, builds and runs
# the consumer project against it twice: with every component, and with
# COMPONENTS core while Ceres and zlib cannot be found.
file(REMOVE_RECURSE ${WORK_DIR})
file(MAKE_DIRECTORY ${WORK_DIR})
execute_process(COMMAND ${CMAKE_COMMAND} --install ${BINARY_DIR} --prefix ${WORK_DIR}/prefix
                RESULT_VARIABLE rc)
if(rc)
  message(FATAL_ERROR "install failed: ${rc}")
endif()
# The Python package's files are the wheel's (component python), never a
# plain install's, even from a tree that builds the module.
if(EXISTS ${WORK_DIR}/prefix/ironcal)
  message(FATAL_ERROR "a plain install put the Python package's files in ${WORK_DIR}/prefix/ironcal")
endif()
foreach(variant all core)
  set(extra "")
  if(variant STREQUAL "core")
    set(extra -DIRONCAL_CORE_ONLY=ON -DCMAKE_DISABLE_FIND_PACKAGE_Ceres=TRUE -DCMAKE_DISABLE_FIND_PACKAGE_ZLIB=TRUE)
  endif()
  set(build ${WORK_DIR}/build_${variant})
  execute_process(COMMAND ${CMAKE_COMMAND} -S ${SOURCE_DIR}/tests/consumer -B ${build}
                  -G ${GENERATOR} -DCMAKE_PREFIX_PATH=${WORK_DIR}/prefix -DCMAKE_BUILD_TYPE=Release ${extra}
                  RESULT_VARIABLE rc)
  if(rc)
    message(FATAL_ERROR "consumer (${variant}) configure failed: ${rc}")
  endif()
  execute_process(COMMAND ${CMAKE_COMMAND} --build ${build} RESULT_VARIABLE rc)
  if(rc)
    message(FATAL_ERROR "consumer (${variant}) build failed: ${rc}")
  endif()
  execute_process(COMMAND ${build}/consumer RESULT_VARIABLE rc)
  if(rc)
    message(FATAL_ERROR "consumer (${variant}) run failed: ${rc}")
  endif()
endforeach()
