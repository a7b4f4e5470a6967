"""Python batch API against the `ironcal` command on the same 1 M-sample log.

Prints medians of N runs of:
  cli      ironcal calibrate LOG.csv --method ekf --mag-time-offset 0   (parse CSV + run + report)
  py       ironcal.calibrate(t, gyr, acc, mag, mag_time_offset=0)       (arrays in memory)
  py+load  ironcal.load_csv(LOG.csv) + ironcal.calibrate(...)           (same work as the command)
and the ratios. Usage: python3 tools/bench/python_vs_cli.py [ROWS] [REPEATS]
"""
from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time

import ironcal

root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def measure(rows: int, repeats: int, cli: str | None = None) -> dict:
    """Median seconds of cli, py and py+load on a simulated walking log of `rows` rows."""
    cli = cli or os.environ.get("IRONCAL_CLI", os.path.join(root, "build", "ironcal"))
    duration = (rows - 1) / 100.0
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "log.csv")
        subprocess.run([cli, "simulate", path, "--motion", "walking", "--duration", str(duration)], check=True)
        log = ironcal.load_csv(path)
        print(f"log: {len(log.t)} rows (simulated walking, 100 Hz IMU and magnetometer)")

        def run_cli():
            subprocess.run([cli, "calibrate", path, "--method", "ekf", "--mag-time-offset", "0"], check=True,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

        def run_py():
            ironcal.calibrate(log.t, log.gyr, log.acc, log.mag, mag_time_offset=0.0)

        def run_py_load():
            g = ironcal.load_csv(path)
            ironcal.calibrate(g.t, g.gyr, g.acc, g.mag, mag_time_offset=0.0)

        times = {}
        for name, fn in [("cli", run_cli), ("py", run_py), ("py+load", run_py_load)]:
            fn()  # warm-up (page cache, imports)
            ts = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                fn()
                ts.append(time.perf_counter() - t0)
            times[name] = statistics.median(ts)
            print(f"{name:8s} median {times[name]:.3f} s  (runs: {', '.join(f'{x:.3f}' for x in ts)})")
        print(f"ratio py/cli {times['py'] / times['cli']:.3f}, (py+load)/cli {times['py+load'] / times['cli']:.3f}")
        return times


if __name__ == "__main__":
    measure(int(sys.argv[1]) if len(sys.argv) > 1 else 1_000_000, int(sys.argv[2]) if len(sys.argv) > 2 else 3)
