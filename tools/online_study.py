#!/usr/bin/env python3
"""The online pair against the EKF alone and the window alone, per row, on whole logs, no flags.

For each log, runs `ironcal calibrate LOG --method M --output ROWS.csv` for M in ekf, smoother and
online (the pair; also online with --hand-back off) and scores each method's per-row (causal)
output: the world-direction RMS (°) of W⁻¹(Bp − V), rotated into the world by the reference attitude,
over the moving phase, and over its first 10 s, on the same rows for every method (each distinct valid
reading, whether or not the method's gate used it). Angles are measured from one direction per part,
the same for every method: the mean world direction of the batch's final calibration over that part.
A log holding several calibrations (trial 34: magnet on, then off) is scored per part, pooled.

The first 10 s also get a bound no causal method can be expected to beat by much: a batch over the
data seen so far (`--method batch --t-end T`, no flags, from the part's start), re-fitted every
second, each fit applied to the next second's rows. The last column is the EKF's first-10-s RMS over
this bound's.

Logs: the shared BROAD trials 02, 07 and 34, whole; simulated logs (`ironcal simulate`, 10 s rest
then motion, each of phone_call, walking, figure8, seeds 1-2).

Usage: python3 tools/online_study.py [--cli build/ironcal] [--data ../shared/data] [--jobs 2] [--sims 2]
"""
import argparse
import concurrent.futures as cf
import csv
import json
import math
import os
import subprocess
import sys
import tempfile

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from check_defaults import quat_rot  # noqa: E402

METHODS = [("ekf", ()), ("smoother", ()), ("online", ()), ("online-off", ("--hand-back", "off"))]


def sq_angles(vec_world, m):
    """Squared angles (deg²) of world-frame vectors from the unit direction m."""
    n = vec_world / np.linalg.norm(vec_world, axis=1, keepdims=True)
    a = np.arccos(np.clip(n @ m, -1, 1))
    return np.degrees(a) ** 2


def read_log(path, rest_before):
    t, q, moving = [], [], []
    with open(path) as f:
        for r in csv.DictReader(f):
            if not r.get("ref_qw") or not r.get("mx"):
                continue
            t.append(float(r["t"]))
            q.append([float(r[k]) for k in ("ref_qw", "ref_qx", "ref_qy", "ref_qz")])
            moving.append(r.get("moving", "1" if float(r["t"]) >= rest_before else "0") == "1")
    return np.array(t), np.array(q), np.array(moving)


# Distinct, valid readings: every method outputs a calibrated value for them, whatever it then did with
# the reading (a gate's or the field-range check's skip is the method's choice, not the row's).
SCORED = ("used", "initialized", "gated_disturbance", "skipped_implausible_field")


def read_rows(path):
    out = {}
    with open(path) as f:
        for r in csv.DictReader(f):
            if r["cal_mx"] and r["status"] in SCORED:
                out[round(float(r["t"]), 6)] = [float(r[k]) for k in ("cal_mx", "cal_my", "cal_mz")]
    return out


def in_part(log, cal, part):
    """Indices of the log's moving rows inside part that cal holds."""
    t, _, moving = log
    return [i for i in range(len(t)) if moving[i] and part[0] <= t[i] <= part[1] and round(t[i], 6) in cal]


def reference_direction(log, fin, part):
    """Mean world direction (unit) of the batch's final calibration over a part."""
    _, q, _ = log
    sel = in_part(log, fin, part)
    v = quat_rot(q[sel], np.array([fin[round(log[0][i], 6)] for i in sel]))
    m = (v / np.linalg.norm(v, axis=1, keepdims=True)).mean(axis=0)
    return m / np.linalg.norm(m)


def score(log, cal, parts, refs):
    """(RMS over the moving phase, RMS over its first 10 s), pooled over parts; cal: {t: reading}."""
    t, q, moving = log
    tot = [0.0, 0, 0.0, 0]
    t_move = t[moving].min() if moving.any() else math.inf
    for part, m in zip(parts, refs):
        sel = in_part(log, cal, part)
        if len(sel) < 10:
            continue
        a2 = sq_angles(quat_rot(q[sel], np.array([cal[round(t[i], 6)] for i in sel])), m)
        ts = t[sel]
        tot[0] += a2.sum()
        tot[1] += len(sel)
        # First 10 s of motion: of the log's motion (and of each later part's first rows).
        first = ts < max(t_move, part[0]) + 10.0
        tot[2] += a2[first].sum()
        tot[3] += int(first.sum())
    rms = lambda s, n: math.sqrt(s / n) if n else math.nan
    return rms(tot[0], tot[1]), rms(tot[2], tot[3])


def part_args(part):
    return [*(("--t-start", str(part[0])) if part[0] > -1e8 else ()),
            *(("--t-end", str(part[1])) if part[1] < 1e8 else ())]


def run(cli, path, method, extra, tmp):
    rows = os.path.join(tmp, f"{os.path.basename(path)}.{method}.rows.csv")
    m = "online" if method.startswith("online") else method.split(".")[0]
    p = subprocess.run([cli, "calibrate", path, "--method", m, "--output", rows, *extra], capture_output=True,
                       text=True)
    if p.returncode not in (0, 3):
        sys.stderr.write(p.stdout + p.stderr)
    return rows


def read_final(path):
    """{t: final calibrated reading} (the fin_* columns) of a per-row CSV."""
    out = {}
    with open(path) as f:
        for r in csv.DictReader(f):
            if r["fin_mx"]:
                out[round(float(r["t"]), 6)] = [float(r[k]) for k in ("fin_mx", "fin_my", "fin_mz")]
    return out


def batch_so_far(cli, path, part, t_end, tmp):
    """W, V of a no-flag batch over the part's data up to t_end; at the part's start (no data of its
    own yet), over everything before it; the prior (W = I, V = 0) where there is no data at all."""
    js = os.path.join(tmp, f"{os.path.basename(path)}.sofar.{part[0]:.1f}.{t_end:.3f}.json")
    span = (part[0], t_end) if t_end > part[0] else (-1e9, t_end)
    subprocess.run([cli, "calibrate", path, "--method", "batch", "--json", js, *part_args(span)],
                   capture_output=True, text=True)
    if not os.path.exists(js):
        return np.eye(3), np.zeros(3)
    with open(js) as f:
        j = json.load(f)
    return np.array(j["W"]), np.array(j["V"])


def raw_readings(path):
    out = {}
    with open(path) as f:
        for r in csv.DictReader(f):
            if r.get("mx"):
                out[round(float(r["t"]), 6)] = [float(r[k]) for k in ("mx", "my", "mz")]
    return out


def causal_batch_first10(log, path, parts, refs, fits, common):
    """First-10-s RMS of the batch-so-far bound; fits[(part index, k)]: W, V over data to start + k s."""
    t, q, moving = log
    raw = raw_readings(path)
    t_move = t[moving].min() if moving.any() else math.inf
    s2, n = 0.0, 0
    for p, (part, m) in enumerate(zip(parts, refs)):
        start = max(t_move, part[0])
        rows = in_part(log, common, part)
        for k in range(10):
            W, V = fits[(p, k)]
            sel = [i for i in rows if start + k <= t[i] < start + k + 1]
            if not sel:
                continue
            B = np.array([raw[round(t[i], 6)] for i in sel])
            a2 = sq_angles(quat_rot(q[sel], np.linalg.solve(W, (B - V).T).T), m)
            s2 += a2.sum()
            n += len(sel)
    return math.sqrt(s2 / n) if n else math.nan


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cli", default="build/ironcal")
    ap.add_argument("--data", default="../shared/data")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--sims", type=int, default=2, help="seeds per simulated motion (0: none)")
    args = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="online_study_")
    logs = []  # (name, path, rest_before, parts)
    b = os.path.join(args.data, "broad")
    for name, parts in (("02_undisturbed_slow_rotation_B.csv", [(-1e9, 1e9)]),
                        ("07_undisturbed_fast_rotation_B.csv", [(-1e9, 1e9)]),
                        ("34_disturbed_attached_magnet_3cm.csv", [(46.0, 99.5), (100.5, 1e9)])):
        if os.path.exists(os.path.join(b, name)):
            logs.append((name[:2], os.path.join(b, name), 0.0, parts))
    for motion in ("phone_call", "walking", "figure8"):
        for seed in range(1, args.sims + 1):
            path = os.path.join(tmp, f"sim_{motion}_{seed}.csv")
            subprocess.run([args.cli, "simulate", path, "--motion", motion, "--duration", "120", "--rest-before",
                            "10", "--seed", str(seed)], check=True)
            logs.append((f"sim {motion} {seed}", path, 10.0, [(-1e9, 1e9)]))
    jobs, fits = {}, {}
    with cf.ThreadPoolExecutor(args.jobs) as ex:
        for name, path, rest, parts in logs:
            for method, extra in METHODS:
                jobs[(name, method)] = ex.submit(run, args.cli, path, method, extra, tmp)
            for p, part in enumerate(parts):
                jobs[(name, "ref", p)] = ex.submit(run, args.cli, path, f"batch.part{p}", part_args(part), tmp)
            log = read_log(path, rest)
            t_move = log[0][log[2]].min()
            for p, part in enumerate(parts):
                for k in range(10):
                    fits[(name, p, k)] = ex.submit(batch_so_far, args.cli, path, part, max(t_move, part[0]) + k,
                                                   tmp)
    print("Per-row world-direction RMS (deg) over the moving phase | over its first 10 s; no flags.\n")
    print("| log | ekf | smoother | online | online, hand-back off | batch so far, first 10 s "
          "| online vs better of ekf, smoother | online vs ekf, first 10 s | ekf vs batch so far, first 10 s |")
    print("|---|---|---|---|---|---|---|---|---|")
    worse, first_short = [], []
    for name, path, rest, parts in logs:
        log = read_log(path, rest)
        cals = {m: read_rows(jobs[(name, m)].result()) for m, _ in METHODS}
        # The same rows for every method.
        common = set.intersection(*(set(c) for c in cals.values()))
        refs = [reference_direction(log, read_final(jobs[(name, "ref", p)].result()), part)
                for p, part in enumerate(parts)]
        s = {m: score(log, {k: v for k, v in cals[m].items() if k in common}, parts, refs) for m, _ in METHODS}
        bound = causal_batch_first10(log, path, parts, refs,
                                     {(p, k): fits[(name, p, k)].result() for p in range(len(parts))
                                      for k in range(10)}, common)
        better = min(s["ekf"][0], s["smoother"][0])
        r_all = s["online"][0] / better
        r_10 = s["online"][1] / s["ekf"][1]
        if r_all > 1.0:
            worse.append(name)
        if r_10 > 0.8:
            first_short.append(name)
        cells = " | ".join(f"{s[m][0]:.2f} \\| {s[m][1]:.2f}" for m, _ in METHODS)
        print(f"| {name} | {cells} | {bound:.2f} | {r_all:.4f} | {r_10:.4f} | {s['ekf'][1] / bound:.2f} |")
    print(f"\ntargets: online <= better of ekf and smoother (ratio <= 1): "
          f"{'met' if not worse else 'NOT MET on ' + ', '.join(worse)}; "
          f"first 10 s at least 20 % better than ekf (ratio <= 0.8): "
          f"{'met' if not first_short else 'NOT MET on ' + ', '.join(first_short)}")


if __name__ == "__main__":
    main()
