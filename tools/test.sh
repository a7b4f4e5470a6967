#!/usr/bin/env bash
# The whole test suite: set up, build (warnings as errors), run every test.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
"$root/tools/setup.sh"
"$root/tools/build.sh"
(cd "$root/build" && ctest --output-on-failure -j "$(nproc)")
# The Python package, built by scikit-build-core from the same CMake project.
python3 -m pip install --no-build-isolation -q "$root" 2>&1 | grep -v "Running pip as the 'root' user" || true
python3 -c "import ironcal" || { echo "ironcal did not install" >&2; exit 1; }
(cd "$root/tests/python" && python3 -m pytest -q)
