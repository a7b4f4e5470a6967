find_package(GTest REQUIRED)
find_package(Ceres 2.0 QUIET)  # header-only use of ceres/jet.h in the Jacobian test

set(IRONCAL_CPP_TESTS
  rotation_test mahony_test ekf_test residuals_test ellipsoid_fit_test
  simulator_test metrics_test calibrate_test log_csv_test)
foreach(t ${IRONCAL_CPP_TESTS})
  add_executable(${t} cpp/${t}.cc)
  target_link_libraries(${t} PRIVATE ironcal_io GTest::gtest GTest::gmock GTest::gtest_main)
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
