"""Persistent change on the real BROAD trial 34 (magnet on the board until ~100 s,
removed in the middle of the motion), and the transient disturbance of trial 30.

    python3 tools/change_study.py [--data ../shared/data/broad] [--cli build/ironcal]

Trial 34, moving part (48.3-138.3 s) in two parts: A magnet on (to 99.5 s), B magnet
off (from 100.5 s). World-frame direction error: RMS angle of R_es * Bc (optical
reference attitude) about its mean over the part, for
  - the online EKF's per-row (causal) output with change detection, and without;
  - the best calibration of each part on its own (batch smoother on that part);
  - one constant calibration of the whole moving part (batch smoother, change detection off).
Trial 30: the estimate from the whole log against the same log with the disturbed
stretches cut out, and against control cuts of clean stretches: |d| / sigma.
"""
import argparse
import json
import os
import subprocess
import tempfile

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run(cli, *args):
    p = subprocess.run([cli, *map(str, args)], capture_output=True, text=True)
    if p.returncode not in (0, 3):
        raise SystemExit(p.stderr)
    return p.stdout


def rot(q):
    w, x, y, z = q.T
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                     np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                     np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)


def world_rms_deg(q, cal):
    ok = np.isfinite(cal).all(1) & np.isfinite(q).all(1)
    v = np.einsum("nij,nj->ni", rot(q[ok]), cal[ok])
    u = v / np.linalg.norm(v, axis=1, keepdims=True)
    m = u.mean(0)
    m /= np.linalg.norm(m)
    return float(np.degrees(np.sqrt(np.mean(np.arccos(np.clip(u @ m, -1, 1)) ** 2))))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default=os.path.join(ROOT, "..", "shared", "data", "broad"))
    ap.add_argument("--cli", default=os.path.join(ROOT, "build", "ironcal"))
    a = ap.parse_args()
    log = os.path.join(a.data, "34_disturbed_attached_magnet_3cm.csv")
    d = np.genfromtxt(log, delimiter=",", names=True)
    t = d["t"]
    q = np.column_stack([d["ref_qw"], d["ref_qx"], d["ref_qy"], d["ref_qz"]])
    parts = {"A (magnet on, 48.3-99.5 s)": (48.3, 99.5), "B (magnet off, 100.5-138.3 s)": (100.5, 138.3)}
    with tempfile.TemporaryDirectory() as tmp:
        rows = {}
        for cd in ("on", "off"):
            out = os.path.join(tmp, f"ekf_{cd}.csv")
            js = os.path.join(tmp, f"ekf_{cd}.json")
            run(a.cli, "calibrate", log, "--field-strength", 44.3, "--change-detection", cd, "--output", out, "--json", js)
            o = np.genfromtxt(out, delimiter=",", names=True, dtype=None, encoding=None)
            rows[cd] = (np.column_stack([o["cal_mx"], o["cal_my"], o["cal_mz"]]).astype(float), json.load(open(js)))
        out = os.path.join(tmp, "batch_all.csv")
        # One W, V for both parts: without the detector, the batch solves the
        # last part's surroundings instead.
        run(a.cli, "calibrate", log, "--method", "batch", "--field-strength", 44.3, "--t-start", 48.3, "--t-end", 138.3,
            "--change-detection", "off", "--output", out)
        o = np.genfromtxt(out, delimiter=",", names=True, dtype=None, encoding=None)
        t_all = o["t"].astype(float)
        fin_all = np.column_stack([o["fin_mx"], o["fin_my"], o["fin_mz"]]).astype(float)
        events = rows["on"][1]["change_events"]
        print("trial 34: change detector events (online EKF): " +
              ", ".join(f"{e['kind']} at {e['t']:.2f} s" for e in events))
        print(f"{'part':34s} {'EKF + change det.':>18s} {'EKF, no detection':>18s} {'best of the part':>17s} "
              f"{'one constant cal.':>18s}   (world direction RMS, deg)")
        for name, (t0, t1) in parts.items():
            sel = (t >= t0) & (t <= t1)
            best_json = os.path.join(tmp, "best.json")
            run(a.cli, "calibrate", log, "--method", "batch", "--field-strength", 44.3, "--t-start", t0, "--t-end", t1,
                "--json", best_json)
            best = json.load(open(best_json))["world_rms_angle_deg_after"]
            sel_all = (t_all >= t0) & (t_all <= t1)
            q_all = np.array([q[np.searchsorted(t, x)] for x in t_all[sel_all]])
            const = world_rms_deg(q_all, fin_all[sel_all])
            print(f"{name:34s} {world_rms_deg(q[sel], rows['on'][0][sel]):18.2f} "
                  f"{world_rms_deg(q[sel], rows['off'][0][sel]):18.2f} {best:17.2f} {const:18.2f}")
        # The parts without the first seconds after each detection.
        for label, t0, t1 in [("A from 60 s", 60.0, 99.5), ("A from 70 s", 70.0, 99.5),
                              ("B from 105.5 s", 105.5, 138.3)]:
            sel = (t >= t0) & (t <= t1)
            print(f"{label:34s} {world_rms_deg(q[sel], rows['on'][0][sel]):18.2f} "
                  f"{world_rms_deg(q[sel], rows['off'][0][sel]):18.2f}")

        # Trial 30: whole log against the log with the disturbed stretches cut out
        # (| |m| - 44.3 | > 3 uT, the magnetometer being calibrated in this trial, +-0.5 s),
        # and, as a control, against the log with the same windows cut at other times
        # (shifted; the disturbances stay in both): what removing clean data alone does.
        log30 = os.path.join(a.data, "30_disturbed_stationary_magnet_C.csv")
        with open(log30) as f:
            header = f.readline()
            lines = f.readlines()
        d30 = np.genfromtxt(log30, delimiter=",", names=True)
        t30 = d30["t"]
        m = np.sqrt(d30["mx"] ** 2 + d30["my"] ** 2 + d30["mz"] ** 2)
        bad_t = t30[np.abs(m - 44.3) > 3.0]

        def cut_log(shift):
            keep = np.ones(len(lines), bool)
            span = t30[-1] - t30[0]
            for tb in bad_t:
                tc = (tb + shift - t30[0]) % span + t30[0]
                keep &= ~((t30 >= tc - 0.5) & (t30 <= tc + 0.5))
            path = os.path.join(tmp, f"30_cut_{shift:g}.csv")
            with open(path, "w") as f:
                f.write(header)
                f.writelines(l for l, k in zip(lines, keep) if k)
            return path, int(len(lines) - keep.sum())

        def worst(rf, rc):
            dv = np.max(np.abs(np.array(rf["V"]) - rc["V"]) / np.array(rc["sigma_V"]))
            dw = np.max(np.abs(np.array(rf["W"]) - rc["W"]) / np.array(rc["sigma_W"]))
            return dv, dw

        print(f"\ntrial 30: largest |full - cut| of V and of W in units of the cut log's sigma,"
              f" sigma as reported (inflated for correlated residuals) and the filter's own (--sigma-inflation off)")
        print(f"{'EKF configuration':40s} {'cut':>12s} {'rows cut':>8s} {'dV/sd':>6s} {'dW/sd':>6s} "
              f"{'dV/sd0':>6s} {'dW/sd0':>6s} {'infl.':>5s} {'gated':>6s}  events")
        configs = [("EKF default (change detection)", []),
                   ("EKF, chi2 gate 16.3", ["--chi2-gate", 16.3]),
                   ("batch smoother", ["--method", "batch"])]
        for label, extra in configs:
            rf = json.loads(open(_calib(a.cli, log30, tmp, extra, "full")).read())
            rf0 = json.loads(open(_calib(a.cli, log30, tmp, extra + ["--sigma-inflation", "off"], "full0")).read())
            ev = ", ".join(f"{e['kind']} {e['t']:.1f}" for e in rf["change_events"]) or "none"
            gated = rf["mag_status_counts"].get("gated_disturbance", 0)
            for shift in ([0, 13, 29, 47, 71] if label.startswith("EKF default") or label == "batch smoother" else [0]):
                path, ncut = cut_log(shift)
                rc = json.loads(open(_calib(a.cli, path, tmp, extra, "cut")).read())
                rc0 = json.loads(open(_calib(a.cli, path, tmp, extra + ["--sigma-inflation", "off"], "cut0")).read())
                dv, dw = worst(rf, rc)
                dv0, dw0 = worst(rf0, rc0)
                what = "disturbed" if shift == 0 else f"shifted {shift} s"
                print(f"{label:40s} {what:>12s} {ncut:8d} {dv:6.2f} {dw:6.2f} {dv0:6.2f} {dw0:6.2f} "
                      f"{rc['sigma_inflation']:5.2f} {gated:6d}  {ev if shift == 0 else ''}")


def _calib(cli, log, tmp, extra, tag="r30"):
    js = os.path.join(tmp, f"{tag}.json")
    run(cli, "calibrate", log, "--field-strength", 44.3, "--json", js, *extra)
    return js


if __name__ == "__main__":
    main()
