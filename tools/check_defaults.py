#!/usr/bin/env python3
"""A user's first run, on every shared whole log: `ironcal calibrate LOG --method M`, no flags.

For each log (the shared BROAD trials and the x-io log, whole, and the clean trials 02 and 07
distorted with the paper's Table 2 and with a stronger W, V) and each method, runs the command with
no options but --json and --output, and checks what a user would see:

- every number of the estimate finite and plausible (W, V, field strength, σ, exports);
- usable runs: world-direction RMS (reference attitude) of the final calibration within 0.2° of the
  batch run given --field-strength 44.3, both over the same readings (trial 34, which holds two
  calibrations, is judged per part instead); unusable runs: the prior returned, with a reason, exit 3;
- distorted logs, smoother and batch: |V − (W·V0 + V_true)| (|dV|; V0: the undistorted log's own
  offset, from the batch given the field strength; target 0.3 µT), and the same with V0 from the
  method's own no-flag run on the undistorted log (|dVm|: equivariance under the distortion, shown
  when the undistorted log is among those run);
- the per-row (causal) output's world-direction RMS over the moving phase.

Prints one table; exit 1 if any run breaks the invariant. Usage:
    python3 tools/check_defaults.py [--cli build/ironcal] [--data ../shared/data] [--methods ekf,batch]
                                    [--logs 02,34] [--jobs 2]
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

TABLE2 = ("0.9880,1.0344,0.9800,-0.0373,0.0009,-0.0154", "-8.3567,-11.7763,-70.5351")
STRONG = ("0.9255,0.9693,1.0152,-0.0401,-0.0212,-0.0635", "25,-20,24")  # eigenvalues 0.88-1.06, |V| 40 µT
METHODS = ["ekf", "gyro-ekf", "ellipsoid", "smoother", "batch", "online"]
F_LAB = 44.3


def w_matrix(spec):
    w = [float(x) for x in spec.split(",")]
    return np.array([[w[0], w[3], w[4]], [w[3], w[1], w[5]], [w[4], w[5], w[2]]])


def run(cli, log, method, extra=(), tmp="."):
    base = os.path.join(tmp, f"{os.path.basename(log)}.{method}{'.F' if extra else ''}")
    cmd = [cli, "calibrate", log, "--method", method, "--json", base + ".json", "--output", base + ".rows.csv",
           *extra]
    p = subprocess.run(cmd, capture_output=True, text=True)
    try:
        with open(base + ".json") as f:
            js = json.load(f)
    except (OSError, ValueError):
        js = None
    return p.returncode, js, base + ".rows.csv", p.stdout + p.stderr


def quat_rot(q, v):
    w, x, y, z = q[:, 0:1], q[:, 1:2], q[:, 2:3], q[:, 3:4]
    u = np.hstack([x, y, z])
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def rms_angle_deg(vec_world):
    m = vec_world.mean(axis=0)
    m /= np.linalg.norm(m)
    n = vec_world / np.linalg.norm(vec_world, axis=1, keepdims=True)
    a = np.arccos(np.clip(n @ m, -1, 1))
    return math.degrees(math.sqrt(np.mean(a * a)))


def moving_times(log):
    """The times of a log's rows marked as moving (its `moving` column); None if it has none."""
    with open(log) as f:
        r = csv.DictReader(f)
        if "moving" not in (r.fieldnames or []):
            return None
        return {round(float(row["t"]), 6) for row in r if row["moving"] == "1"}


def per_row_direction(log, rows_csv, moving=None):
    """World-direction RMS (°) of the per-row causal output over the moving phase, and of raw.
    moving: the times of the moving rows (default: the log's own `moving` column, else every row);
    a distorted copy carries only the canonical columns, so its source log's are passed."""
    ref = {}
    if moving is None:
        moving = moving_times(log)
    with open(log) as f:
        r = csv.DictReader(f)
        for row in r:
            if row.get("ref_qw") and (moving is None or round(float(row["t"]), 6) in moving) and row.get("mx"):
                ref[row["t"]] = ([float(row[k]) for k in ("ref_qw", "ref_qx", "ref_qy", "ref_qz")],
                                 [float(row[k]) for k in ("mx", "my", "mz")])
    if not ref:
        return None, None
    q, cal, raw = [], [], []
    with open(rows_csv) as f:
        for row in csv.DictReader(f):
            key = row["t"]
            if key not in ref:
                # the writer prints t with its own precision: match on the float
                key = next((k for k in (f"{float(row['t']):.6f}",) if k in ref), None)
            if key is None or not row["cal_mx"] or row["status"] not in ("used", "initialized"):
                continue
            q.append(ref[key][0])
            raw.append(ref[key][1])
            cal.append([float(row[k]) for k in ("cal_mx", "cal_my", "cal_mz")])
    if not q:
        return None, None
    q = np.array(q)
    return rms_angle_deg(quat_rot(q, np.array(cal))), rms_angle_deg(quat_rot(q, np.array(raw)))


def trial34_parts(cli, log, ekf_rows, tmp):
    """Whole trial 34, EKF with no flags: per-row world direction over the moving phase against the
    best calibration of each part (batch given F, magnet on 46-99.5 s, off 100.5 s-end) on its part."""
    parts = [(46.0, 99.5), (100.5, 1e9)]
    best = {}
    for k, (t0, t1) in enumerate(parts):
        rows = os.path.join(tmp, f"34_part{k}.rows.csv")
        subprocess.run([cli, "calibrate", log, "--method", "batch", "--field-strength", str(F_LAB), "--t-start",
                        str(t0), "--t-end", str(t1), "--output", rows], capture_output=True)
        for r in csv.DictReader(open(rows)):
            if r["fin_mx"]:
                best[f"{float(r['t']):.6f}"] = [float(r[c]) for c in ("fin_mx", "fin_my", "fin_mz")]
    ref, ekf = {}, {}
    for r in csv.DictReader(open(log)):
        if r.get("ref_qw") and r.get("moving") == "1" and r.get("mx"):
            ref[f"{float(r['t']):.6f}"] = [float(r[c]) for c in ("ref_qw", "ref_qx", "ref_qy", "ref_qz")]
    for r in csv.DictReader(open(ekf_rows)):
        if r["cal_mx"] and r["status"] in ("used", "initialized"):
            ekf[f"{float(r['t']):.6f}"] = [float(r[c]) for c in ("cal_mx", "cal_my", "cal_mz")]
    keys = [k for k in ref if k in best and k in ekf]
    q = np.array([ref[k] for k in keys])
    # Each part's own world field: the direction RMS is taken per part, then pooled.
    sq_best, sq_ekf, n = 0.0, 0.0, 0
    for t0, t1 in parts:
        sel = [i for i, k in enumerate(keys) if t0 <= float(k) <= t1]
        for table, acc in ((best, "b"), (ekf, "e")):
            v = quat_rot(q[sel], np.array([table[keys[i]] for i in sel]))
            d = rms_angle_deg(v) ** 2 * len(sel)
            if acc == "b":
                sq_best += d
            else:
                sq_ekf += d
        n += len(sel)
    rb, re_ = math.sqrt(sq_best / n), math.sqrt(sq_ekf / n)
    ok = re_ <= 1.5 * rb
    print(f"\ntrial 34, moving phase, per part: EKF per-row (no flags) {re_:.2f} deg, best calibration of each part "
          f"{rb:.2f} deg, ratio {re_ / rb:.2f} (target <= 1.5){'' if ok else '  NOT MET'}")
    return 0 if ok else 1


def final_directions(log, rows_a, rows_b):
    """World-direction RMS (°) of the final calibrations (fin_* columns) of two runs, over the rows
    both calibrated and the log's reference covers: the same readings for both."""
    ref = {}
    with open(log) as f:
        for r in csv.DictReader(f):
            if r.get("ref_qw") and r.get("mx"):
                ref[f"{float(r['t']):.6f}"] = [float(r[k]) for k in ("ref_qw", "ref_qx", "ref_qy", "ref_qz")]
    def fin(path):
        out = {}
        with open(path) as f:
            for r in csv.DictReader(f):
                k = f"{float(r['t']):.6f}"
                if k in ref and r["fin_mx"]:
                    out[k] = [float(r[c]) for c in ("fin_mx", "fin_my", "fin_mz")]
        return out
    a, b = fin(rows_a), fin(rows_b)
    keys = [k for k in a if k in b]
    if not keys:
        return None, None
    q = np.array([ref[k] for k in keys])
    return tuple(rms_angle_deg(quat_rot(q, np.array([t[k] for k in keys]))) for t in (a, b))


def bad_values(js):
    """Non-finite or absurd numbers reported as an estimate."""
    bad = []
    if js is None:
        return ["no JSON"]
    vals = {"W": [x for r in js.get("W") or [] for x in r], "V": js.get("V") or [],
            "field_strength": [js.get("field_strength")]}
    for k in ("sigma_W", "sigma_V"):
        if js.get(k) is not None:
            vals[k] = np.ravel(js[k]).tolist()
    for k, vs in vals.items():
        for v in vs:
            if v is None or not isinstance(v, (int, float)) or not math.isfinite(v):
                bad.append(f"{k} not finite")
                break
    if not bad:
        W = np.array(js["W"])
        ev = np.linalg.eigvalsh(0.5 * (W + W.T))
        if ev.min() <= 0 or ev.max() / ev.min() > 10:
            bad.append(f"W eigenvalues {ev.min():.3g}..{ev.max():.3g}")
        if np.abs(js["V"]).max() > 1e3:
            bad.append("|V| > 1000 uT")
        if not (1.0 < js["field_strength"] < 1e3):
            bad.append(f"field strength {js['field_strength']}")
    return bad


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cli", default="build/ironcal")
    ap.add_argument("--data", default="../shared/data")
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--logs", default="")
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args()
    broad = os.path.join(a.data, "broad")
    tmp = tempfile.mkdtemp(prefix="ironcal_defaults_")
    logs = {n[:2]: os.path.join(broad, n) for n in sorted(os.listdir(broad)) if n.endswith(".csv")}
    logs["xio"] = os.path.join(a.data, "xio", "sensor_data.csv")
    distortions = {}
    for src in ("02", "07"):
        for tag, (w, v) in (("t2", TABLE2), ("strong", STRONG)):
            out = os.path.join(tmp, f"{src}_{tag}.csv")
            subprocess.run([a.cli, "distort", logs[src], out, "--W", w, "--V", v], check=True,
                           capture_output=True)
            logs[f"{src}{tag}"] = out
            distortions[f"{src}{tag}"] = (src, w_matrix(w), np.array([float(x) for x in v.split(",")]), logs[src])
    if a.logs:
        logs = {k: v for k, v in logs.items() if k in a.logs.split(",")}
    methods = a.methods.split(",")

    jobs = {}
    with cf.ThreadPoolExecutor(a.jobs) as ex:
        for name, path in logs.items():
            jobs[(name, "ref")] = ex.submit(run, a.cli, path, "batch", ("--field-strength", str(F_LAB)), tmp)
            for m in methods:
                jobs[(name, m)] = ex.submit(run, a.cli, path, m, (), tmp)
        for src in ("02", "07"):
            if any(d[0] == src for k, d in distortions.items() if k in logs):
                jobs[(src + "_own", "ref")] = ex.submit(run, a.cli, os.path.join(broad, next(
                    n for n in os.listdir(broad) if n.startswith(src))), "batch", ("--field-strength", str(F_LAB)),
                                                        tmp)
        res = {k: f.result() for k, f in jobs.items()}

    failures = 0
    print(f"{'log':9} {'method':9} {'exit':>4} {'usable':>6} {'F uT':>7} {'dir°':>6} {'ref°':>6} {'Δ°':>6} "
          f"{'row°':>6} {'raw°':>6} {'|dV|':>7} {'|dVm|':>7}  notes")
    for name, path in logs.items():
        ref = res[(name, "ref")][1]
        for m in methods:
            rc, js, rows, text = res[(name, m)]
            bad = bad_values(js)
            notes = list(bad)
            usable = bool(js and js.get("usable"))
            # Final calibrations compared on the same readings (the JSON figures of an online method
            # cover only the readings from judged_from_s).
            d, ref_dir = (None, None)
            if js and ref and os.path.exists(rows) and "ref_q" in open(path).readline():
                d, ref_dir = final_directions(path, rows, res[(name, "ref")][2])
            delta = d - ref_dir if (usable and d is not None and ref_dir is not None) else None
            # Trial 34 holds two calibrations (magnet on, then off): one final calibration over the
            # whole log says little; it is judged per part below.
            if usable and delta is not None and delta > 0.2 and name != "34":
                notes.append("direction > ref + 0.2°")
            if js and not usable and (rc != 3 or not js.get("message")):
                notes.append(f"not usable but exit {rc} / no reason")
            if js and usable and rc != 0:
                notes.append(f"usable but exit {rc}")
            dV = dVm = None
            if name in distortions and js and m in ("smoother", "batch"):
                src, W, V, _ = distortions[name]
                own = res[(src + "_own", "ref")][1]
                if own:
                    dV = float(np.linalg.norm(np.array(js["V"]) - (W @ np.array(own["V"]) + V)))
                    if dV > 0.3:
                        notes.append("|dV| > 0.3 uT")
                # The same with V0 from this method's own no-flag run on the undistorted log: whether
                # the method is equivariant under the distortion (the gauge's soundness), apart from
                # how far its estimate is from the batch's on the undistorted log.
                own_m = res.get((src, m))
                if own_m and own_m[1] and own_m[1].get("usable"):
                    dVm = float(np.linalg.norm(np.array(js["V"]) - (W @ np.array(own_m[1]["V"]) + V)))
            row_dir, raw_dir = (None, None)
            if os.path.exists(rows) and m != "ellipsoid":
                moving = moving_times(distortions[name][3]) if name in distortions else None
                row_dir, raw_dir = (per_row_direction(path, rows, moving) if "ref_q" in open(path).readline()
                                    else (None, None))
            if bad or any("exit" in n or "> ref" in n or "dV" in n for n in notes):
                failures += 1
            f = js.get("field_strength") if js else None
            fmt = lambda v, p=2: "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{p}f}"
            print(f"{name:9} {m:9} {rc:>4} {str(usable):>6} {fmt(f, 1):>7} {fmt(d):>6} {fmt(ref_dir):>6} "
                  f"{fmt(delta):>6} {fmt(row_dir):>6} {fmt(raw_dir):>6} {fmt(dV):>7} {fmt(dVm):>7}  {'; '.join(notes)}"
                  + ("" if usable or not js else f"  [{(js.get('message') or '')[:70]}]"))
    if "34" in logs and "ekf" in methods:
        failures += trial34_parts(a.cli, logs["34"], res[("34", "ekf")][2], tmp)
    print(f"\n{failures} runs break the invariant (tmp: {tmp})")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
