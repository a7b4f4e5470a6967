#!/usr/bin/env bash
# Builds the C++ suites with AddressSanitizer and UndefinedBehaviorSanitizer
# (build-asan/) and runs them. Any report fails the run. Left out: the
# benchmarks, the install test, and the whole-log accuracy tests that take
# minutes under the sanitizers (their code paths run in the shorter tests;
# the online pair's concurrent code runs in OnlineCalibrator.*).
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
flags="-fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer"
# -O1 and line tables only: at RelWithDebInfo's -O2 -g the instrumented
# EKF (core/src/ekf_window.cc) took 814 s to compile, at -O1 -g1 92 s (on
# the 2-core VM with another build running).
cmake -S "$root" -B "$root/build-asan" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -g1 -DNDEBUG" -DCMAKE_CXX_FLAGS="$flags" -DCMAKE_EXE_LINKER_FLAGS="-fsanitize=address,undefined" \
  -DCMAKE_SHARED_LINKER_FLAGS="-fsanitize=address,undefined" -DIRONCAL_BUILD_PYTHON=OFF >/dev/null
cmake --build "$root/build-asan" -j "$(nproc)" --target ironcal_test_programs
cd "$root/build-asan"
# detect_leaks: Ceres/glog keep some allocations for the process lifetime.
ASAN_OPTIONS=detect_leaks=0:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
  ctest --output-on-failure -j "$(nproc)" -E "InstallConsumer|BatchAndWindowBeatTheEkf|OnlinePair\.|NoFieldStrengthOnTheWhole|WithARestFirst|TheFirstSecondsOfMotion"
