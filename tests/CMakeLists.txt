find_package(GTest REQUIRED)

# The suites' own code at -O1 in Release builds: it compiles in about half
# the time of -O3 (smoother_test.cc 25 s against 49 s). The libraries and
# the command they test keep the build's flags.
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" OR CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  add_compile_options($<$<CONFIG:Release>:-O1>)
endif()
find_package(Ceres 2.0 QUIET)  # header-only use of ceres/jet.h in the Jacobian test

set(IRONCAL_CPP_TESTS
  rotation_test mahony_test ekf_test residuals_test ellipsoid_fit_test soft_iron_model_test
  simulator_test metrics_test quality_test calibrator_test calibrate_test log_csv_test alloc_test)
foreach(t ${IRONCAL_CPP_TESTS})
  add_executable(${t} cpp/${t}.cc)
  target_link_libraries(${t} PRIVATE ironcal_io ZLIB::ZLIB GTest::gtest GTest::gmock GTest::gtest_main)
  target_include_directories(${t} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/cpp)
  target_compile_options(${t} PRIVATE ${IRONCAL_WARNINGS})
  target_compile_definitions(${t} PRIVATE
    IRONCAL_TEST_DATA="${CMAKE_CURRENT_SOURCE_DIR}/data"
    IRONCAL_SHARED_DATA="${CMAKE_SOURCE_DIR}/../shared/data")
  gtest_discover_tests(${t} DISCOVERY_TIMEOUT 60)
endforeach()
if(Ceres_FOUND)
  target_include_directories(residuals_test PRIVATE ${CERES_INCLUDE_DIRS})
  target_compile_definitions(residuals_test PRIVATE IRONCAL_HAVE_CERES_JET=1)
endif()

add_executable(smoother_test cpp/smoother_test.cc)
target_link_libraries(smoother_test PRIVATE ironcal_io ironcal_smoother GTest::gtest GTest::gmock GTest::gtest_main)
target_include_directories(smoother_test PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/cpp)
target_compile_options(smoother_test PRIVATE ${IRONCAL_WARNINGS})
target_compile_definitions(smoother_test PRIVATE
  IRONCAL_TEST_DATA="${CMAKE_CURRENT_SOURCE_DIR}/data" IRONCAL_SHARED_DATA="${CMAKE_SOURCE_DIR}/../shared/data")
gtest_discover_tests(smoother_test DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)

add_executable(online_test cpp/online_test.cc)
target_link_libraries(online_test PRIVATE ironcal_smoother GTest::gtest GTest::gmock GTest::gtest_main)
target_include_directories(online_test PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/cpp)
target_compile_options(online_test PRIVATE ${IRONCAL_WARNINGS})
gtest_discover_tests(online_test DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)

add_executable(factors_test cpp/factors_test.cc)
target_link_libraries(factors_test PRIVATE ironcal_smoother GTest::gtest GTest::gtest_main)
target_compile_options(factors_test PRIVATE ${IRONCAL_WARNINGS})
gtest_discover_tests(factors_test DISCOVERY_TIMEOUT 60)

# Install into a scratch prefix, then configure, build and run a tiny
# consumer project against it with find_package(ironcal).
add_test(NAME InstallConsumer
  COMMAND ${CMAKE_COMMAND}
    -DSOURCE_DIR=${CMAKE_SOURCE_DIR} -DBINARY_DIR=${CMAKE_BINARY_DIR}
    -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/consumer_test
    -DGENERATOR=${CMAKE_GENERATOR}
    -P ${CMAKE_CURRENT_SOURCE_DIR}/consumer/run_consumer_test.cmake)
set_tests_properties(InstallConsumer PROPERTIES TIMEOUT 300)

# The ironcal command end to end on the shipped real log: exit codes,
# JSON fields and one output row per input row.
add_test(NAME CliCalibrate
  COMMAND ${CMAKE_COMMAND} -DIRONCAL=$<TARGET_FILE:ironcal> -DDATA=${CMAKE_CURRENT_SOURCE_DIR}/data
    -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/cli_test
    -P ${CMAKE_CURRENT_SOURCE_DIR}/cli/cli_test.cmake)

# Fuzz regression: the corpus in tests/fuzz/corpus through the fuzz entry points.
add_executable(fuzz_regression_test cpp/fuzz_regression_test.cc fuzz/fuzz_targets.cc)
target_link_libraries(fuzz_regression_test PRIVATE ironcal_io GTest::gtest GTest::gtest_main)
target_include_directories(fuzz_regression_test PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/fuzz)
target_compile_options(fuzz_regression_test PRIVATE ${IRONCAL_WARNINGS})
target_compile_definitions(fuzz_regression_test PRIVATE IRONCAL_FUZZ_CORPUS="${CMAKE_CURRENT_SOURCE_DIR}/fuzz/corpus")
gtest_discover_tests(fuzz_regression_test DISCOVERY_TIMEOUT 60)

# libFuzzer binaries (clang only; tools/fuzz.sh configures this).
if(IRONCAL_BUILD_FUZZERS)
  foreach(target csv_reader update_api)
    add_executable(fuzz_${target} fuzz/libfuzzer_main.cc fuzz/fuzz_targets.cc)
    target_link_libraries(fuzz_${target} PRIVATE ironcal_io)
    target_include_directories(fuzz_${target} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/fuzz)
    target_compile_definitions(fuzz_${target} PRIVATE IRONCAL_FUZZ_TARGET=${target})
    target_link_options(fuzz_${target} PRIVATE -fsanitize=fuzzer)
  endforeach()
endif()

# Short soak: 6 simulated minutes through the Calibrator, covariance checked
# every second (the 24-hour run is `build/ironcal_soak`, README).
if(IRONCAL_BUILD_TOOLS)
  add_test(NAME SoakShort COMMAND ironcal_soak --hours 0.1 --report-hours 0.05)
  set_tests_properties(SoakShort PROPERTIES TIMEOUT 300)
endif()

# Every program the tests run, without the benchmarks (tools/sanitize.sh
# builds only these).
add_custom_target(ironcal_test_programs)
add_dependencies(ironcal_test_programs
  ${IRONCAL_CPP_TESTS} smoother_test online_test factors_test fuzz_regression_test)
if(IRONCAL_BUILD_TOOLS)
  add_dependencies(ironcal_test_programs ironcal ironcal_soak)
endif()
