#!/usr/bin/env bash
# Configures and builds ironcal (Release, warnings as errors) into build/.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cmake -S "$root" -B "$root/build" -G Ninja -DCMAKE_BUILD_TYPE=Release -DIRONCAL_WERROR=ON >/dev/null
cmake --build "$root/build" -j "$(nproc)"
