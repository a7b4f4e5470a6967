#!/usr/bin/env bash
# The main job: set up, build, and calibrate the real sample log shipped in
# tests/data (BROAD trial 34, 40-100 s: rest, a magnet put on the board at
# rest at about 45 s, then motion) as a user's first run makes it: the whole
# log, no options beyond the method, with the online EKF, the online pair
# (EKF and sliding-window smoother), the Ceres batch smoother and the
# paper's baselines (gyro-only EKF, ellipsoid fit). The change detector finds
# the magnet; each prints W, V and the quality report, and the EKF and batch
# runs write plots and parameter exports.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
"$root/tools/setup.sh"
"$root/tools/build.sh" >/dev/null
log="$root/tests/data/broad34_attached_magnet_40-100s.csv"
out="$root/out"
mkdir -p "$out"
for method in ekf online batch gyro-ekf ellipsoid; do
  extra=()
  if [[ $method == ekf || $method == batch ]]; then
    mkdir -p "$out/plots_$method"
    extra=(--plot "$out/plots_$method"
           --export "fusion=$out/$method.fusion.h,matlab=$out/$method.magcal.m,ardupilot=$out/$method.parm,px4=$out/$method.px4.params")
  fi
  "$root/build/ironcal" calibrate "$log" --method "$method" --json "$out/demo_$method.json" --output "$out/demo_$method.csv" "${extra[@]}"
  echo
done
echo "JSON reports and calibrated logs: $out/demo_*.json, $out/demo_*.csv"
echo "Plots: $out/plots_ekf/*.png, $out/plots_batch/*.png"
echo "Parameters for other tools (x-io Fusion, MATLAB magcal, ArduPilot, PX4): $out/{ekf,batch}.*"
