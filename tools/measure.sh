#!/usr/bin/env bash
# Reruns the commands whose output docs/measurements.md quotes and writes that
# output to out/measurements.md (the machine, the date and the commit first),
# to set beside the docs' tables: the docs add the studies around them, so
# this never overwrites them. Needs the shared data beside the repo
# (../shared/data). About 40 minutes on a 2-core VM, 20 with --accuracy.
#   tools/measure.sh [--quick] [--accuracy]
#     --quick: shorter benchmarks
#     --accuracy: only the estimators' figures (no speed, flight-log reading or fleet benchmarks)
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
quick=()
accuracy=0
for a in "$@"; do
  case "$a" in
    --quick) quick=(--quick) ;;
    --accuracy) accuracy=1 ;;
    *) echo "usage: tools/measure.sh [--quick] [--accuracy]" >&2; exit 1 ;;
  esac
done
data=${IRONCAL_DATA:-$root/../shared/data}
out=$root/out/measurements.md
"$root/tools/setup.sh" >/dev/null
"$root/tools/build.sh" >/dev/null
B=$root/build/ironcal
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
section() { printf '\n## %s\n\n' "$1" >>"$tmp/doc"; }
text() { printf '%s\n' "$@" >>"$tmp/doc"; }
# A command's output, verbatim, with the command that made it.
run() {
  printf '```\n$ %s\n' "$*" | sed "s#$root/##g; s#$data#../shared/data#g" >>"$tmp/doc"
  (cd "$root" && "$@") 2>&1 | sed "s#$root/##g; s#$data#../shared/data#g" >>"$tmp/doc" || true
  printf '```\n' >>"$tmp/doc"
}

{
  echo "# Measurements"
  echo
  echo "The output of \`tools/measure.sh$([ "$accuracy" -eq 1 ] && echo " --accuracy")\`, every command run in this order."
  echo
  echo "- date: $(date -u '+%Y-%m-%d %H:%M UTC')"
  echo "- commit: $(git -C "$root" rev-parse --short HEAD)$(git -C "$root" diff --quiet || echo ' (with local changes)')"
  echo "- machine: $(nproc) cores, $(awk '/MemTotal/ {printf "%.0f GiB", $2 / 1048576}' /proc/meminfo), $(lscpu | sed -n 's/^Model name: *//p' | head -1)"
  echo "- compiler: $(c++ --version | head -1); Python $(python3 -c 'import sys; print(sys.version.split()[0])')"
  echo "- data: the shared logs (../shared/data, see its README) and tests/data"
  echo
  echo "Shared machines are noisy: speed figures are medians, and comparisons are ratios measured in the same run."
} >"$tmp/doc"

section "Defaults: every method, no flags, every shared whole log"
text "What a user's first run gives (\`ironcal calibrate LOG --method M\`, nothing else). Columns and" \
     "targets are explained in the script's docstring; the last lines list the targets not met."
run python3 tools/check_defaults.py --data "$data" --jobs 2

section "Core targets on the shared BROAD logs (field strength given)"
run tools/targets.sh "$data/broad"

section "The first seconds of motion: trial 34, magnet on, given F"
run python3 tools/first_seconds.py --data "$data"
run python3 tools/first_seconds.py --data "$data" --seconds 10

section "Persistent change: trial 34 (magnet removed in motion), trial 30 (a magnet walked past)"
run python3 tools/change_study.py --data "$data/broad" --cli "$B"

section "The online pair: per row, against the EKF alone and the window alone"
text "Whole logs, no flags: the per-row (causal) output's world-direction RMS over the moving phase and over" \
     "its first 10 s (the script's docstring says how each log is scored)."
run python3 tools/online_study.py --cli "$B" --data "$data" --jobs 2 --sims 2

section "The paper's experiments (ironcal reproduce)"
run "$B" reproduce --data tests/data

section "24-hour soak (streaming Calibrator, 100 Hz, generated on the fly)"
text "W and V within 3σ of the truth at the once-a-second checks, with the EKF's default random walk of W, V" \
     "and with them constant (--random-walk off), in both gauges."
for rw in "" "--random-walk off"; do
  for g in unit_determinant field_strength; do
    run build/ironcal_soak --hours 24 --report-hours 6 --gauge "$g" $rw
  done
done

section "Joint calibration on real logs of one sensor"
text "BROAD trials of one IMU: each log's own batch against the batch over them together, no field strength," \
     "judged on each log's own world direction; target: the joint no worse than each log's own."
run python3 tools/joint_study.py
run python3 tools/joint_study.py --trials 02,07

if [ "$accuracy" -eq 0 ]; then
section "Speed: benchmarks beside VQF, filterpy, SciPy and GTSAM"
run tools/bench/run.sh "${quick[@]}"

section "Reading flight logs: an hour per format"
text "\`ironcal.load_logs\` on a simulated hour (200 Hz IMU, 100 Hz magnetometer) written in each format;" \
     "target: under 20 s each."
run python3 tools/bench/read_logs.py --minutes 60

section "Fleets: many logs on Dask"
text "200 simulated 3-minute logs through \`ironcal fleet\`'s defaults, each worker count on a fresh embedded" \
     "LocalCluster; target: 2 workers >= 1.8x the logs per minute of 1."
run python3 tools/bench/fleet.py --logs 200 --duration 180

section "Python against the command"
run python3 tools/bench/python_vs_cli.py

fi

mkdir -p "$root/out"
mv "$tmp/doc" "$out"
echo "wrote $out"
