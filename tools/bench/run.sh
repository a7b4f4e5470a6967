#!/usr/bin/env bash
# The benchmark table: installs what the comparisons need (Google Benchmark;
# VQF, filterpy, GTSAM from PyPI), builds in Release into build-bench/, and
# runs tools/bench/compare.py (all comparisons side by side in one run).
#   tools/bench/run.sh [--quick] [--minutes M] [--repeats N] [--log BROAD.csv]
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
"$root/tools/setup.sh"
py=${PYTHON:-python3}
"$py" - 2>/dev/null <<'PY' || PIP_ROOT_USER_ACTION=ignore "$py" -m pip install -q vqf filterpy gtsam
import vqf, filterpy, gtsam  # noqa: F401
PY
cmake -S "$root" -B "$root/build-bench" -G Ninja -DCMAKE_BUILD_TYPE=Release -DIRONCAL_BUILD_TESTS=OFF >/dev/null
cmake --build "$root/build-bench" -j "$(nproc)" --target ironcal ironcal_bench_core ironcal_bench_smoother >/dev/null
IRONCAL_CLI="$root/build-bench/ironcal" "$py" "$root/tools/bench/compare.py" --build "$root/build-bench" "$@"
