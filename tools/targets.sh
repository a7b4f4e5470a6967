#!/usr/bin/env bash
# Measures the core issue's targets on the full shared BROAD logs and prints
# one line per figure. Usage: tools/targets.sh [BROAD_DIR] [EXTRA calibrate OPTIONS...]
# (default ../shared/data/broad). Builds first.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
broad=${1:-$root/../shared/data/broad}
shift || true
extra=("$@")
"$root/tools/build.sh" >/dev/null
B=$root/build/ironcal
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
json() { python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(' '.join(str(eval(e, {'d': d})) for e in sys.argv[2:]))" "$@"; }
vt="[-8.3567, -11.7763, -70.5351]"
echo "field strength 44.3 uT (lab field) for every run; Table 2 W, V for the distorted trials"
for trial in 02_undisturbed_slow_rotation_B 07_undisturbed_fast_rotation_B; do
  "$B" distort "$broad/$trial.csv" "$tmp/$trial.csv"
  "$B" calibrate "$broad/$trial.csv" --method ellipsoid --field-strength 44.3 --json "$tmp/floor.json" >/dev/null
  floor=$(json "$tmp/floor.json" "round(d['rms_before'],3)")
  for m in ekf gyro-ekf ellipsoid; do
    "$B" calibrate "$tmp/$trial.csv" --method $m --field-strength 44.3 "${extra[@]}" --json "$tmp/r.json" >/dev/null || true
    json "$tmp/r.json" "'$trial $m:'" "'|Bc| RMS'" "round(d['rms_after'],3)" "'uT = x'" "round(d['rms_after']/$floor,3)" "'of the undistorted floor $floor; |V - V_true| ='" "round(sum((a-b)**2 for a,b in zip(d['V'],$vt))**0.5,3)" "'uT'"
  done
done
trial=34_disturbed_attached_magnet_3cm
for m in ekf gyro-ekf ellipsoid; do
  "$B" calibrate "$broad/$trial.csv" --t-start 46 --t-end 99.5 --method $m --field-strength 44.3 "${extra[@]}" --json "$tmp/r.json" >/dev/null || true
  json "$tmp/r.json" "'$trial (46-99.5 s) $m: RMS |Bc| - 44.3 ='" "round(d['rms_after'],3)" "'uT; world direction RMS'" "round(d['world_rms_angle_deg_after'],2)" "'deg (raw'" "round(d['world_rms_angle_deg_raw'],2)" "')'"
done
trial=11_undisturbed_slow_translation_B
for m in ekf gyro-ekf ellipsoid; do
  "$B" calibrate "$broad/$trial.csv" --method $m --field-strength 44.3 "${extra[@]}" --json "$tmp/r.json" >/dev/null || true
  json "$tmp/r.json" "'$trial $m: world direction RMS'" "round(d['world_rms_angle_deg_after'],2)" "'deg (raw'" "round(d['world_rms_angle_deg_raw'],2)" "'); |Bc| RMS'" "round(d['rms_after'],3)" "'uT (raw'" "round(d['rms_before'],3)" "'); undetermined:'" "d['undetermined']"
done
