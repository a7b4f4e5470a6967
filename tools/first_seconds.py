#!/usr/bin/env python3
"""The first seconds of motion: a calibration from the first T s of motion of shared trial 34 (magnet
attached), given the field strength, scored over the whole magnet-on part against the oracle floor.

For each method (batch with each soft-iron model, the EKF's final estimate, a plain sphere fit: centre
and radius, 4 parameters) the calibration from the rows 46 s .. motion start + T is applied to every
reading of the magnet-on part (46-99.5 s) and scored by
  - |Bc| RMS: RMS of |W^-1 (Bp - V)| - F, F = 44.3 uT;
  - world direction RMS (deg): the calibrated readings rotated by the optical reference attitude.
The floor is the batch over the whole part with the attitudes held at the reference (the oracle fit).
Targets (per the speed issue): batch |Bc| RMS <= 1.03x the floor, EKF <= 1.05x, world direction
<= floor + 0.1 deg, and no worse than the sphere fit. Usage:
    python3 tools/first_seconds.py [--cli build/ironcal] [--data ../shared/data] [--seconds 5]
"""
import argparse
import json
import math
import os
import subprocess
import sys
import tempfile

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from check_defaults import quat_rot, rms_angle_deg  # noqa: E402

F = 44.3
PART = (46.0, 99.5)


def run(cli, log, args, tmp):
    out = os.path.join(tmp, "r.json")
    p = subprocess.run([cli, "calibrate", log, "--field-strength", str(F), "--json", out, *args],
                       capture_output=True, text=True)
    if p.returncode not in (0, 3):
        raise SystemExit(p.stderr)
    with open(out) as f:
        j = json.load(f)
    return np.array(j["W"]), np.array(j["V"]), j


def sphere_fit(mag):
    # Linear least squares for |Bp|^2 = 2 Bp.V + (r^2 - |V|^2): centre V and radius r.
    A = np.c_[2 * mag, np.ones(len(mag))]
    x, *_ = np.linalg.lstsq(A, (mag * mag).sum(1), rcond=None)
    V = x[:3]
    r = math.sqrt(x[3] + V @ V)
    return np.eye(3) * (r / F), V


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cli", default="build/ironcal")
    ap.add_argument("--data", default="../shared/data")
    ap.add_argument("--seconds", type=float, default=5.0)
    a = ap.parse_args()
    log = os.path.join(a.data, "broad", "34_disturbed_attached_magnet_3cm.csv")
    d = np.genfromtxt(log, delimiter=",", names=True)
    t = d["t"]
    mag = np.c_[d["mx"], d["my"], d["mz"]]
    q = np.c_[d["ref_qw"], d["ref_qx"], d["ref_qy"], d["ref_qz"]]
    moving = d["moving"] == 1
    t_motion = t[np.flatnonzero(moving & (t >= PART[0]))[0]]
    t_end = t_motion + a.seconds
    part = (t >= PART[0]) & (t <= PART[1]) & np.isfinite(mag).all(1)
    scored = part & np.isfinite(q).all(1)

    def score(W, V):
        cal = np.linalg.solve(W, (mag[part] - V).T).T
        bc = math.sqrt(np.mean((np.linalg.norm(cal, axis=1) - F) ** 2))
        cal_s = np.linalg.solve(W, (mag[scored] - V).T).T
        return bc, rms_angle_deg(quat_rot(q[scored], cal_s))

    with tempfile.TemporaryDirectory() as tmp:
        window = ["--t-start", str(PART[0]), "--t-end", f"{t_end:.4f}"]
        floor = score(*run(a.cli, log, ["--method", "batch", "--reference-attitude", "hold", "--t-start",
                                        str(PART[0]), "--t-end", str(PART[1])], tmp)[:2])
        rows = []
        for model in ("auto", "full", "diagonal", "scale"):
            W, V, j = run(a.cli, log, ["--method", "batch", "--soft-iron-model", model, *window], tmp)
            rows.append((f"batch {model}" + (f" -> {j['soft_iron_model']}" if model == "auto" else ""),
                         score(W, V), j["usable"]))
        W, V, j = run(a.cli, log, ["--method", "ekf", *window], tmp)
        rows.append(("ekf", score(W, V), j["usable"]))
        sel = (t >= PART[0]) & (t <= t_end) & np.isfinite(mag).all(1)
        rows.append(("sphere fit (4 parameters)", score(*sphere_fit(mag[sel])), True))
    print(f"trial 34, magnet on: calibrations from {PART[0]:.1f} s to {a.seconds:g} s of motion "
          f"(motion from {t_motion:.2f} s), scored over {PART[0]:.1f}-{PART[1]:.1f} s, F = {F} uT")
    print(f"| calibration | usable | abs Bc RMS uT | x floor | world direction deg | - floor deg |")
    print("|---|---|---|---|---|---|")
    print(f"| oracle floor (reference attitude, whole part) | - | {floor[0]:.3f} | 1.000 | {floor[1]:.2f} | 0.00 |")
    for name, (bc, ang), usable in rows:
        print(f"| {name} | {usable} | {bc:.3f} | {bc / floor[0]:.3f} | {ang:.2f} | {ang - floor[1]:+.2f} |")


if __name__ == "__main__":
    main()
