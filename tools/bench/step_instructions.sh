#!/usr/bin/env bash
# Instructions per row of the whole per-sample step (filter + EKF), and of
# its parts, under callgrind (see step_instructions.cc): a measure that the
# machine's load does not move, for comparing two versions of the code.
#   tools/bench/step_instructions.sh [BUILD_DIR] [LOG.csv]
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
build=${1:-$root/build-bench}
log=${2:-$root/../shared/data/broad/02_undisturbed_slow_rotation_B.csv}
command -v valgrind >/dev/null || { echo "step_instructions: needs valgrind (apt-get install valgrind)" >&2; exit 1; }
if [ ! -x "$build/ironcal_bench_step" ]; then
  cmake -S "$root" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=Release -DIRONCAL_BUILD_TESTS=OFF >/dev/null
fi
cmake --build "$build" --target ironcal_bench_step >/dev/null
out=$(mktemp)
trap 'rm -f "$out"' EXIT
rows=$(valgrind --tool=callgrind --callgrind-out-file="$out" --toggle-collect='ironcal::measured_pass*' \
  "$build/ironcal_bench_step" "$log" 2>/dev/null | sed -n 's/^rows \([0-9]*\),.*/\1/p')
callgrind_annotate --inclusive=yes "$out" 2>/dev/null | awk -v rows="$rows" '
  /PROGRAM TOTALS/ { gsub(",", "", $1); printf "whole step: %.0f instructions per row (%d rows)\n", $1 / rows, rows }
  /MahonyFilter::update\(|MagEkf::predict\(|MagEkf::update\(|MagEkf::calibrate\(|ChangeDetector::watch\(/ {
    n = $1; gsub(",", "", n); match($0, /ironcal::[A-Za-z]+::[a-z_]+\(/); name = substr($0, RSTART + 9, RLENGTH - 10)
    printf "  %-24s %6.0f per row\n", name, n / rows }'
