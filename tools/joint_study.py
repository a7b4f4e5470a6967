#!/usr/bin/env python3
"""The joint calibration on real logs of one sensor: each log's own batch
against the batch over all of them together, judged on each log's own world
direction (RMS angle of R_es·Bc about its mean over the readings with a
reference attitude, as the report's world_rms_angle).

    python3 tools/joint_study.py [--data ../shared/data] [--distort]

--distort applies the paper's Table 2 distortion to every log first (the
same W, V on each: one device). No field strength is given (det W = 1).
"""
import argparse
import os
import sys

import numpy as np

TRIALS = ["02_undisturbed_slow_rotation_B.csv", "07_undisturbed_fast_rotation_B.csv",
          "11_undisturbed_slow_translation_B.csv"]


def quat_rotate(q, v):
    w, x, y, z = q[:, 0:1], q[:, 1:2], q[:, 2:3], q[:, 3:4]
    u = np.hstack([x, y, z])
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def world_rms_deg(log, W, V):
    import ironcal

    ok = ~np.isnan(log.mag[:, 0]) & ~np.isnan(log.ref_q[:, 0])
    cal = ironcal.apply(np.asarray(W), np.asarray(V), log.mag[ok])
    world = quat_rotate(log.ref_q[ok], cal)
    d = world.mean(axis=0)
    d /= np.linalg.norm(d)
    ang = np.arctan2(np.linalg.norm(np.cross(world, d), axis=1), world @ d)
    return float(np.degrees(np.sqrt(np.mean(ang ** 2))))


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default=os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data"))
    ap.add_argument("--distort", action="store_true")
    ap.add_argument("--trials", default="02,07,11", help="BROAD trial numbers")
    a = ap.parse_args()
    import ironcal

    t2 = ironcal.simulate(duration=1.0).truth  # the simulator's default distortion: the paper's Table 2
    logs, names = [], []
    for f in [t for t in TRIALS if t.split("_")[0] in a.trials.split(",")]:
        p = os.path.join(a.data, "broad", f)
        lg = ironcal.load_csv(p)
        if a.distort:
            lg = ironcal.Log(lg.t, lg.gyr, lg.acc, lg.mag @ t2["W"].T + t2["V"], lg.ref_q)
        logs.append(lg)
        names.append(f.split("_")[0])
    own = [ironcal.calibrate(lg.t, lg.gyr, lg.acc, lg.mag, method="batch", ref_q=lg.ref_q) for lg in logs]
    joint = ironcal.calibrate_joint(logs, names=names)
    print(f"BROAD trials {', '.join(names)}{' distorted (Table 2)' if a.distort else ''}, no field strength; "
          f"joint: {joint.quality['verdict']}, V {np.round(joint.V, 2).tolist()} uT, "
          f"sigma_V {np.round(joint.sigma_V, 2).tolist()}")
    print("| log | own batch verdict | own batch world RMS deg | joint world RMS deg | joint / own |")
    print("|---|---|---|---|---|")
    worst = 0.0
    for lg, n, r in zip(logs, names, own):
        a_own = world_rms_deg(lg, r.W, r.V)
        a_j = world_rms_deg(lg, joint.W, joint.V)
        worst = max(worst, a_j / a_own)
        print(f"| {n} | {r.quality['verdict']} | {a_own:.3f} | {a_j:.3f} | {a_j / a_own:.3f} |")
    print(f"joint no worse than each log's own batch on its own world direction: "
          f"{'met' if worst <= 1.0 else 'NOT MET'} (worst ratio {worst:.3f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
