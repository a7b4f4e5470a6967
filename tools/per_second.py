#!/usr/bin/env python3
"""Second by second: each method's per-row world-direction RMS (deg) over a log's moving phase.

The scoring of tools/online_study.py (the same rows for every method, angles from the mean world
direction of a no-flag batch's final calibration), split into one-second bins from the start of the
motion, then the rest of the log in one bin. It shows where one method gains or loses against
another: `online_study.py` gives only the whole moving phase and its first 10 s.

A log is either a CSV with a reference attitude (`--log`, moving from --rest-before on unless the
log has a `moving` column) or a simulated one (`--motion`, `--seed`: 120 s of motion after 10 s of
rest, as online_study.py makes them).

Bins are --bin seconds wide (default 1); in brackets, the share of the binned span's squared error
reached by the bin's end (where a method's first seconds' error lies).

Usage: python3 tools/per_second.py [--cli build/ironcal] (--log LOG.csv | --motion M --seed N)
                                   [--methods ekf,smoother,online] [--seconds 20] [--bin 1]
                                   [--rest-before S]
"""
import argparse
import os
import subprocess
import sys
import tempfile

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from online_study import in_part, quat_rot, read_final, read_log, read_rows, reference_direction, run, sq_angles  # noqa: E402,E501


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cli", default="build/ironcal")
    ap.add_argument("--log", help="a CSV log with ref_q* columns")
    ap.add_argument("--motion", help="simulate this motion instead (phone_call, walking, figure8, ...)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--rest-before", type=float, default=None,
                    help="seconds of rest before the motion (simulated logs: 10; a CSV log: 0)")
    ap.add_argument("--methods", default="ekf,smoother,online")
    ap.add_argument("--seconds", type=float, default=20, help="binned span from the start of the motion; the rest of the log in one bin")
    ap.add_argument("--bin", type=float, default=1.0, help="bin width, s (default 1)")
    args = ap.parse_args()
    if bool(args.log) == bool(args.motion):
        ap.error("give either --log or --motion")
    tmp = tempfile.mkdtemp(prefix="per_second_")
    if args.motion:
        path = os.path.join(tmp, f"sim_{args.motion}_{args.seed}.csv")
        subprocess.run([args.cli, "simulate", path, "--motion", args.motion, "--duration", "120", "--rest-before",
                        "10", "--seed", str(args.seed)], check=True)
        rest = 10.0 if args.rest_before is None else args.rest_before
    else:
        path = args.log
        rest = 0.0 if args.rest_before is None else args.rest_before
    methods = [m for m in args.methods.split(",") if m]
    log = read_log(path, rest)
    whole = (-1e9, 1e9)
    ref = reference_direction(log, read_final(run(args.cli, path, "batch.ref", (), tmp)), whole)
    cals = {m: read_rows(run(args.cli, path, m, (), tmp)) for m in methods}
    common = set.intersection(*(set(c) for c in cals.values()))
    t, q, _ = log
    sel = in_part(log, common, whole)
    if not sel:
        sys.exit("no moving row that every method calibrated")
    ts = t[sel] - t[sel].min()
    a2 = {m: sq_angles(quat_rot(q[sel], np.array([c[round(t[i], 6)] for i in sel])), ref) for m, c in cals.items()}
    n = int(round(args.seconds / args.bin))
    edges = [k * args.bin for k in range(n + 1)] + [np.inf]
    span = ts < edges[n]
    print(f"{os.path.basename(path)}: world-direction RMS (deg) per {args.bin:g} s of motion, no flags; "
          f"[share of the first {edges[n]:g} s' squared error reached by the bin's end]")
    print("| s | " + " | ".join(methods) + " |")
    print("|---|" + "---|" * len(methods))
    for lo, hi in zip(edges[:-1], edges[1:]):
        inside = (ts >= lo) & (ts < hi)
        if not inside.any():
            continue
        label = f"{lo:g}-{hi:g}" if np.isfinite(hi) else f"{lo:g}-end"
        cells = []
        for m in methods:
            cell = f"{np.sqrt(a2[m][inside].mean()):.3f}"
            if np.isfinite(hi):
                cell += f" [{a2[m][span & (ts < hi)].sum() / a2[m][span].sum():.0%}]"
            cells.append(cell)
        print(f"| {label} | " + " | ".join(cells) + " |")
    print("| all | " + " | ".join(f"{np.sqrt(a2[m].mean()):.3f}" for m in methods) + " |")


if __name__ == "__main__":
    main()
