#!/usr/bin/env bash
# Installs everything ironcal needs to build and test. Idempotent: a second run
# only checks. Needs root (or sudo) for the Debian packages.
set -euo pipefail

debs=(build-essential cmake ninja-build zlib1g-dev libceres-dev libeigen3-dev libgtest-dev libgmock-dev libbenchmark-dev)
missing=()
for p in "${debs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  sudo_cmd=""
  [ "$(id -u)" -eq 0 ] || sudo_cmd="sudo"
  echo "setup: installing Debian packages: ${missing[*]}"
  $sudo_cmd apt-get update -q
  DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y -q "${missing[@]}"
fi

# Python side: pybind11 from PyPI (>= 2.12; Debian's 2.10 crashes with NumPy 2).
py=${PYTHON:-python3}
need_py=0
"$py" - 2>/dev/null <<'PY' || need_py=1
import importlib, sys
for m in ("numpy", "scipy", "pytest", "pybind11", "scikit_build_core", "matplotlib", "pybind11_stubgen", "xdist"):
    importlib.import_module(m)
import pybind11
# Pinned: the committed type stubs are this version's output.
sys.exit(0 if pybind11.__version__ == "3.1.0" else 1)
PY
if [ "$need_py" -eq 1 ]; then
  echo "setup: installing Python packages"
  PIP_ROOT_USER_ACTION=ignore "$py" -m pip install -q "numpy>=1.24" scipy pytest "pybind11==3.1.0" scikit-build-core matplotlib "pybind11-stubgen==3.0.0" pytest-xdist
fi
# The ironcal Python package itself, built by scikit-build-core in build/:
# the tree tools/build.sh builds the C++ suites in (tests on, warnings as
# errors), so the libraries compile once for both and later runs are
# incremental. (`pip install .` on its own builds in build/python, tests off.)
root=$(cd "$(dirname "$0")/.." && pwd)
PIP_ROOT_USER_ACTION=ignore "$py" -m pip install -q --no-build-isolation -C build-dir="$root/build" \
  -C cmake.define.IRONCAL_BUILD_TESTS=ON -C cmake.define.IRONCAL_WERROR=ON "$root"
"$py" -c "import ironcal" || { echo "setup: the ironcal package did not install" >&2; exit 1; }
echo "setup: dependencies and the ironcal Python package ready"
