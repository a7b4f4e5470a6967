#!/usr/bin/env bash
# Builds the libFuzzer targets with clang (AddressSanitizer + UBSan) into
# build-fuzz/ and runs each for a bounded time from the seed corpus in
# tests/fuzz/corpus/. Inputs that crash are written to build-fuzz/crashes/;
# copy each into tests/fuzz/corpus/<target>/ so the suite replays it
# (FuzzRegression.*), and fix the bug.
#   tools/fuzz.sh [SECONDS_PER_TARGET (default 60)]
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
seconds=${1:-60}
if ! command -v clang++ >/dev/null || ! ls /usr/lib/llvm-*/lib/clang/*/lib/linux/libclang_rt.fuzzer-x86_64.a >/dev/null 2>&1; then
  sudo_cmd=""
  [ "$(id -u)" -eq 0 ] || sudo_cmd="sudo"
  $sudo_cmd apt-get update -q
  DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y -q clang libclang-rt-dev || \
    DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y -q clang libclang-rt-14-dev
fi
flags="-fsanitize=address,undefined,fuzzer-no-link -fno-sanitize-recover=all -fno-omit-frame-pointer -g -O1"
CC=clang CXX=clang++ cmake -S "$root" -B "$root/build-fuzz" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_CXX_FLAGS="$flags" -DCMAKE_EXE_LINKER_FLAGS="-fsanitize=address,undefined" \
  -DIRONCAL_BUILD_FUZZERS=ON -DIRONCAL_BUILD_PYTHON=OFF -DIRONCAL_BUILD_TOOLS=ON >/dev/null
cmake --build "$root/build-fuzz" -j "$(nproc)" --target fuzz_csv_reader fuzz_update_api
mkdir -p "$root/build-fuzz/crashes"
status=0
for target in csv_reader update_api; do
  corpus_in="$root/tests/fuzz/corpus/${target%%_*}"
  [ "$target" = update_api ] && corpus_in="$root/tests/fuzz/corpus/update"
  [ "$target" = csv_reader ] && corpus_in="$root/tests/fuzz/corpus/csv"
  work="$root/build-fuzz/corpus_$target"
  mkdir -p "$work"
  echo "fuzz: $target for ${seconds} s (seed corpus $corpus_in)"
  ASAN_OPTIONS=detect_leaks=0 "$root/build-fuzz/tests/fuzz_$target" -max_total_time="$seconds" -max_len=65536 \
    -artifact_prefix="$root/build-fuzz/crashes/${target}-" -print_final_stats=1 "$work" "$corpus_in" \
    2>&1 | grep -E "^#[0-9]+.*(DONE|pulse)|stat::number_of_executed_units|stat::peak_rss|ERROR|SUMMARY|Test unit written" || true
  if ls "$root/build-fuzz/crashes/${target}-"* >/dev/null 2>&1; then
    echo "fuzz: $target found crashing inputs: $(ls "$root/build-fuzz/crashes/${target}-"*)"
    status=1
  fi
done
exit $status
