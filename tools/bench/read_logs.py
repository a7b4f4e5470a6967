#!/usr/bin/env python3
"""Reading speed of `ironcal.load_logs` per format, on a simulated log of
MINUTES (default 60) at 200 Hz IMU / 100 Hz magnetometer, written as CSV,
ULog (the tests' writer: pyulog's, sensor_combined and sensor_mag), DataFlash (the
tests' writer, read back through pymavlink), ROS 1 and ROS 2 bags (sqlite3,
MCAP; rosbags' writers). Prints one row per format: file size, read time
(median of --repeat reads), rows. Target: an hour in under 20 s.

Usage: python3 tools/bench/read_logs.py [--minutes 60] [--repeat 1] [--formats csv,ulog,dataflash,ros1,ros2,mcap]
"""
import argparse
import os
import pathlib
import statistics
import sys
import tempfile
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "python"))

import ironcal  # noqa: E402
from ironcal import command  # noqa: E402

import flightlog_writers as fw  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--formats", default="csv,ulog,dataflash,ros1,ros2,mcap")
    a = ap.parse_args()
    log = ironcal.simulate("walking", duration=a.minutes * 60.0, imu_rate=200.0, mag_rate=100.0, seed=1)
    writers = {
        "csv": ("log.csv", lambda p: command.write_rows_csv(str(p), log)),
        "ulog": ("log.ulg", lambda p: fw.write_ulog(p, log)),
        "dataflash": ("log.bin", lambda p: fw.write_dataflash(p, log)),
        "ros1": ("log.bag", lambda p: fw.write_ros(p, log, 1)),
        "ros2": ("log_db3", lambda p: fw.write_ros(p, log, 2, "sqlite3")),
        "mcap": ("log_mcap", lambda p: fw.write_ros(p, log, 2, "mcap")),
    }
    print(f"{a.minutes:g} min at 200 Hz IMU / 100 Hz magnetometer: {len(log.t)} rows; read with ironcal.load_logs, "
          f"median of {a.repeat}")
    print(f"| format | file MB | read s | rows |")
    print("|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for name in a.formats.split(","):
            fname, write = writers[name]
            path = pathlib.Path(tmp) / fname
            write(path)
            size = sum(f.stat().st_size for f in path.rglob("*")) if path.is_dir() else path.stat().st_size
            times = []
            for _ in range(a.repeat):
                t0 = time.perf_counter()
                got = ironcal.load_logs(path)
                times.append(time.perf_counter() - t0)
            print(f"| {name} | {size / 1e6:.1f} | {statistics.median(times):.2f} | {len(got[0].t)} |", flush=True)
            if path.is_dir():
                import shutil

                shutil.rmtree(path)
            else:
                os.remove(path)


if __name__ == "__main__":
    main()
