#!/usr/bin/env bash
# The main job: set up, build, and calibrate the real sample log shipped in
# tests/data (BROAD trial 34, a magnet attached to the board from 46 s to
# 99.5 s) with the online EKF, the Ceres batch smoother, and the paper's
# baselines (gyro-only EKF, ellipsoid fit).
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
"$root/tools/setup.sh"
"$root/tools/build.sh" >/dev/null
log="$root/tests/data/broad34_attached_magnet_40-100s.csv"
out="$root/out"
mkdir -p "$out"
for method in ekf batch gyro-ekf ellipsoid; do
  "$root/build/ironcal" calibrate "$log" --t-start 46 --t-end 99.5 --field-strength 44.3 \
    --method "$method" --json "$out/demo_$method.json" --output "$out/demo_$method.csv"
  echo
done
echo "JSON reports and calibrated logs: $out/demo_*.json, $out/demo_*.csv"
