cmake_minimum_required(VERSION 3.16)
project(ironcal VERSION 0.1.0 LANGUAGES CXX)

option(IRONCAL_BUILD_TESTS "Build the GoogleTest suites" ON)
option(IRONCAL_BUILD_TOOLS "Build the ironcal command" ON)
option(IRONCAL_BUILD_PYTHON "Build the Python module (pybind11 >= 2.12)" OFF)
option(IRONCAL_BUILD_FUZZERS "libFuzzer targets (clang; tools/fuzz.sh)" OFF)
option(IRONCAL_WERROR "Treat warnings in ironcal's own code as errors" OFF)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
include(GNUInstallDirs)  # before the targets: their INSTALL_INTERFACE uses it

set(IRONCAL_WARNINGS -Wall -Wextra -Wpedantic)
if(IRONCAL_WERROR)
  list(APPEND IRONCAL_WARNINGS -Werror)
endif()

# ---- ironcal::core: Eigen only ----------------------------------------------
add_library(ironcal_core
  core/src/calibrate.cc
  core/src/log_checks.cc
  core/src/result.cc
  core/src/calibrator.cc
  core/src/change_detector.cc
  core/src/ekf.cc
  core/src/ekf_gauge.cc
  core/src/ekf_window.cc
  core/src/ellipsoid_fit.cc
  core/src/mahony.cc
  core/src/online_run.cc
  core/src/metrics.cc
  core/src/quality.cc
  core/src/residuals.cc
  core/src/rotation.cc
  core/src/sensor_log.cc
  core/src/simulator.cc
  core/src/soft_iron_model.cc
  core/src/status.cc
)
add_library(ironcal::core ALIAS ironcal_core)
set_target_properties(ironcal_core PROPERTIES EXPORT_NAME core OUTPUT_NAME ironcal_core)
target_include_directories(ironcal_core PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/core/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(ironcal_core PUBLIC Eigen3::Eigen)
target_compile_options(ironcal_core PRIVATE ${IRONCAL_WARNINGS})

# ---- ironcal::smoother: Ceres ------------------------------------------------
find_package(Ceres 2.0 REQUIRED)
find_package(Threads REQUIRED)
add_library(ironcal_smoother
  smoother/src/batch.cc
  smoother/src/factors.cc
  smoother/src/keyframes.cc
  smoother/src/pipeline.cc
  smoother/src/problem.cc
  smoother/src/window.cc
  smoother/src/online.cc
)
add_library(ironcal::smoother ALIAS ironcal_smoother)
set_target_properties(ironcal_smoother PROPERTIES EXPORT_NAME smoother OUTPUT_NAME ironcal_smoother)
target_include_directories(ironcal_smoother PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/smoother/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(ironcal_smoother PUBLIC ironcal_core Ceres::ceres Threads::Threads)
target_compile_options(ironcal_smoother PRIVATE ${IRONCAL_WARNINGS})

# ---- ironcal::io: log readers, JSON, exports (zlib) ---------------------------
find_package(ZLIB REQUIRED)
add_library(ironcal_io io/src/log_csv.cc io/src/json.cc io/src/export.cc io/src/result_fields.cc io/src/rows_csv.cc io/src/plot_data.cc)
add_library(ironcal::io ALIAS ironcal_io)
set_target_properties(ironcal_io PROPERTIES EXPORT_NAME io OUTPUT_NAME ironcal_io)
target_include_directories(ironcal_io PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/io/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(ironcal_io PUBLIC ironcal_core PRIVATE ZLIB::ZLIB)
target_compile_options(ironcal_io PRIVATE ${IRONCAL_WARNINGS})

# ---- tools: the ironcal command ----------------------------------------------
if(IRONCAL_BUILD_TOOLS)
  add_executable(ironcal tools/ironcal_main.cc tools/cli/args.cc tools/cli/summary.cc tools/reproduce.cc)
  target_include_directories(ironcal PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/tools)
  target_link_libraries(ironcal PRIVATE ironcal_io ironcal_smoother)
  target_compile_definitions(ironcal PRIVATE IRONCAL_VERSION="${PROJECT_VERSION}")
  target_compile_options(ironcal PRIVATE ${IRONCAL_WARNINGS})
endif()

# ---- Python module (scikit-build-core drives this for `pip install .`) ------
if(IRONCAL_BUILD_PYTHON)
  find_package(Python COMPONENTS Interpreter Development.Module REQUIRED)
  find_package(pybind11 2.12 CONFIG REQUIRED)
  pybind11_add_module(_ironcal bindings/ironcal_py.cc bindings/convert.cc bindings/configs.cc)
  target_link_libraries(_ironcal PRIVATE ironcal_io ironcal_smoother)
  target_compile_options(_ironcal PRIVATE ${IRONCAL_WARNINGS})
  # The wheel's contents: component "python", which scikit-build-core
  # installs (pyproject.toml) and a plain `cmake --install` leaves out.
  install(TARGETS _ironcal LIBRARY DESTINATION ironcal COMPONENT python EXCLUDE_FROM_ALL)
  # The C++ command inside the package: the installed `ironcal` command
  # (ironcal.command) runs it on CSV logs and on the rows it reads from
  # flight logs, so both give the same results, reports and files.
  if(IRONCAL_BUILD_TOOLS)
    install(TARGETS ironcal RUNTIME DESTINATION ironcal/_bin COMPONENT python EXCLUDE_FROM_ALL)
  endif()
  install(DIRECTORY bindings/python/ironcal/ DESTINATION ironcal COMPONENT python EXCLUDE_FROM_ALL
    FILES_MATCHING PATTERN "*.py" PATTERN "*.pyi" PATTERN "py.typed")
endif()

# ---- install and export: find_package(ironcal [COMPONENTS core smoother io]) --
include(CMakePackageConfigHelpers)
# One export set per component, so that a core-only consumer needs Eigen only.
install(TARGETS ironcal_core EXPORT ironcal_coreTargets
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(TARGETS ironcal_smoother EXPORT ironcal_smootherTargets
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY core/include/ironcal smoother/include/ironcal DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(EXPORT ironcal_coreTargets NAMESPACE ironcal:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/ironcal)
install(EXPORT ironcal_smootherTargets NAMESPACE ironcal:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/ironcal)
install(TARGETS ironcal_io EXPORT ironcal_ioTargets
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY io/include/ironcal DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(EXPORT ironcal_ioTargets NAMESPACE ironcal:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/ironcal)
if(IRONCAL_BUILD_TOOLS)
  install(TARGETS ironcal RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
endif()
configure_package_config_file(cmake/ironcalConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/ironcalConfig.cmake
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/ironcal)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/ironcalConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/ironcalConfig.cmake
  ${CMAKE_CURRENT_BINARY_DIR}/ironcalConfigVersion.cmake
  DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/ironcal)

# ---- tests -----------------------------------------------------------------
if(IRONCAL_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

if(IRONCAL_BUILD_TOOLS)
  add_executable(ironcal_bench_smoother tools/bench/smoother_bench.cc)
  target_link_libraries(ironcal_bench_smoother PRIVATE ironcal_io ironcal_smoother)
  target_compile_options(ironcal_bench_smoother PRIVATE ${IRONCAL_WARNINGS})
  add_executable(ironcal_bench_step tools/bench/step_instructions.cc)
  target_link_libraries(ironcal_bench_step PRIVATE ironcal_io)
  target_compile_options(ironcal_bench_step PRIVATE ${IRONCAL_WARNINGS})
  add_executable(ironcal_soak tools/soak.cc)
  target_link_libraries(ironcal_soak PRIVATE ironcal_core)
  target_compile_options(ironcal_soak PRIVATE ${IRONCAL_WARNINGS})
  # Google Benchmark (Debian libbenchmark-dev): per-sample costs of the core.
  find_package(benchmark QUIET)
  if(benchmark_FOUND)
    add_executable(ironcal_bench_core tools/bench/core_bench.cc)
    target_link_libraries(ironcal_bench_core PRIVATE ironcal_io benchmark::benchmark)
    target_compile_options(ironcal_bench_core PRIVATE ${IRONCAL_WARNINGS})
  else()
    message(STATUS "Google Benchmark not found: ironcal_bench_core not built (apt-get install libbenchmark-dev)")
  endif()
endif()
