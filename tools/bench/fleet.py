#!/usr/bin/env python3
"""Fleet throughput on Dask: logs per minute with 1 and 2 workers, the
scaling efficiency, and the engine's per-task overhead against the task's
own time.

    python3 tools/bench/fleet.py [--logs 200] [--duration 180] [--dir /tmp/ironcal-fleet-bench]
                                 [--workers 1,2,2,1,1,2,2,1,1,2]

The simulated fleet (10 devices, every kind of motion) is written once into
--dir and reused. Each worker count runs on a fresh embedded LocalCluster
(one single-threaded process per worker) into a fresh output folder, with
the default `ironcal calibrate` options (no flags). The runs go in the
order given; each consecutive pair (1st and 2nd, 3rd and 4th, ...) gives
one scaling ratio, the larger worker count's logs per minute over the
smaller's, and the scaling quoted is their median: the machine's speed
drifts between minutes, and alternating the order cancels its trend.
"""
import argparse
import os
import shutil
import statistics
import sys
import time


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--logs", type=int, default=200)
    ap.add_argument("--duration", type=float, default=180.0)
    ap.add_argument("--dir", default="/tmp/ironcal-fleet-bench")
    ap.add_argument("--workers", default="1,2,2,1,1,2,2,1,1,2")
    ap.add_argument("--options", default="", help="calibrate options, e.g. '--method batch'")
    a = ap.parse_args()

    from distributed import Client

    from ironcal import fleet

    devices = 10
    per = max(1, a.logs // devices)
    fleet_dir = os.path.join(a.dir, f"fleet-{devices}x{per}-{a.duration:g}s")
    man = os.path.join(fleet_dir, "manifest.csv")
    if not os.path.exists(man):
        t0 = time.perf_counter()
        fleet.simulate_fleet(fleet_dir, devices=devices, logs_per_device=per, duration=a.duration, seed=1)
        print(f"simulated {devices * per} logs of {a.duration:g} s in {time.perf_counter() - t0:.0f} s -> {fleet_dir}")
    n = devices * per
    opts = a.options.split()
    print(f"{n} logs of {a.duration:g} s, calibrate options: {' '.join(opts) or '(none)'}; machine: {os.cpu_count()} cores")
    rows = []
    for w in [int(x) for x in a.workers.split(",")]:
        out = os.path.join(a.dir, f"out-{w}")
        shutil.rmtree(out, ignore_errors=True)
        cluster = fleet.local_cluster(w, dashboard=False)
        with Client(cluster) as client:
            # The engine alone: empty tasks through the same scheduler.
            t0 = time.perf_counter()
            futs = client.map(lambda i: i, range(2000), pure=False)
            client.gather(futs)
            empty = (time.perf_counter() - t0) / 2000
            res = fleet.calibrate_many(man, opts, out=out, client=client, progress=False)
        cluster.close()
        task = [r["run_time_s"] for r in res.rows if r["run_time_s"] is not None]
        task_per_log = {}
        for r in res.rows:
            task_per_log[r["path"]] = r["run_time_s"] or 0.0
        busy = sum(task_per_log.values())
        overhead = (res.wall_s * w - busy) / n
        rows.append((w, res.wall_s, 60.0 * n / res.wall_s, statistics.median(task), overhead, empty,
                     sum(1 for r in res.rows if r["error"])))
    print("| workers | wall s | logs/min | median task s | engine + client overhead per log s | empty task s | failed |")
    print("|---|---|---|---|---|---|---|")
    for w, wall, rate, med, ov, empty, failed in rows:
        print(f"| {w} | {wall:.1f} | {rate:.1f} | {med:.3f} | {ov:.3f} ({100 * ov / med:.1f} % of a task) | "
              f"{empty * 1e3:.2f} ms | {failed} |")
    pairs = [(rows[i], rows[i + 1]) for i in range(0, len(rows) - 1, 2) if rows[i][0] != rows[i + 1][0]]
    if pairs:
        ratios = []
        for a_, b_ in pairs:
            lo, hi = sorted((a_, b_), key=lambda r: r[0])
            ratios.append(hi[2] / lo[2])
        lo_w, hi_w = sorted((pairs[0][0][0], pairs[0][1][0]))
        eff = statistics.median(ratios)
        print(f"scaling {lo_w} -> {hi_w} workers, per pair of runs: " + ", ".join(f"{r:.2f}x" for r in ratios))
        print(f"scaling {lo_w} -> {hi_w} workers: median {eff:.2f}x (target >= 1.8x: "
              f"{'met' if eff >= 1.8 else 'NOT MET'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
