#!/usr/bin/env bash
# The whole test suite: set up, build (warnings as errors), run every test.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
"$root/tools/setup.sh"
"$root/tools/build.sh"
(cd "$root/build" && ctest --output-on-failure -j "$(nproc)")
# One pytest worker per core; each test file stays on one worker (module fixtures).
(cd "$root/tests/python" && "${PYTHON:-python3}" -m pytest -q -n "$(nproc)" --dist loadfile)
