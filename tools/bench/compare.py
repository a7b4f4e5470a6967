"""ironcal beside the tools a user would pick instead, measured side by side in one run.

    python3 tools/bench/compare.py [--log BROAD.csv] [--minutes 10] [--repeats 5] [--quick]

Run by tools/bench/run.sh (which installs the comparison packages and builds in
Release). Prints one table of medians and ratios:
  - per-sample cost: ironcal's filter step and whole per-sample step (Google
    Benchmark, C++) and its Python batch API, against VQF's updateBatch (its C++
    filter over whole arrays) on the same real log, and against the same 12-state
    EKF written with filterpy;
  - ellipsoid fit on 1 000 / 100 000 points: ironcal (C++) against NumPy/SciPy
    least squares;
  - batch smoother: the 3-minute 286 Hz real log and the 10-minute 100 Hz
    simulated log (time, accuracy, peak RSS), and the same batch problem solved by
    GTSAM (Rot3 per keyframe, gyro between-factors, attitude factors, a custom
    magnetometer factor, Levenberg-Marquardt);
  - the sliding-window update; Python batch API against the command.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import re
import statistics
import subprocess
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "tools", "bench"))

import ironcal  # noqa: E402

TABLE2_W = np.array([[0.9880, -0.0373, 0.0009], [-0.0373, 1.0344, -0.0154], [0.0009, -0.0154, 0.9800]])
TABLE2_V = np.array([-8.3567, -11.7763, -70.5351])
RESULTS: list[tuple[str, str, str, str, str]] = []  # what, ironcal, alternative, ratio, target


def median_time(fn, repeats: int, warmup: bool = True) -> float:
    if warmup:
        fn()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def row(what, ours, other="", ratio="", target=""):
    RESULTS.append((what, ours, other, ratio, target))
    print(f"  {what}: {ours} | {other} | {ratio} | {target}", flush=True)


def load_real(path):
    log = ironcal.load_csv(path)
    ok = np.isfinite(log.gyr).all(1) & np.isfinite(log.acc).all(1) & np.isfinite(log.mag).all(1)
    mag = log.mag.copy()
    mag[ok] = mag[ok] @ TABLE2_W.T + TABLE2_V  # the distortion the C++ benchmark applies too
    return log, ok, mag


# ---------------------------------------------------------------- per sample
def cpp_core(build, log_path, repeats, only="."):
    env = dict(os.environ, IRONCAL_BENCH_LOG=log_path)
    out = subprocess.run([os.path.join(build, "ironcal_bench_core"), f"--benchmark_repetitions={repeats}",
                          f"--benchmark_filter={only}",
                          "--benchmark_format=json", "--benchmark_report_aggregates_only=true"],
                         check=True, capture_output=True, text=True, env=env).stdout
    med = {}
    for b in json.loads(out)["benchmarks"]:
        if b.get("aggregate_name") == "median":
            unit = {"ns": 1.0, "us": 1e3, "ms": 1e6}[b["time_unit"]]
            med[b["run_name"]] = b["real_time"] * unit  # ns
    return med


def vqf_per_sample(log, ok, mag, repeats):
    from vqf import VQF

    gyr, acc, m = (np.ascontiguousarray(a[ok]) for a in (log.gyr, log.acc, mag))
    Ts = float(np.median(np.diff(log.t)))
    out = {}
    for name, with_mag in [("6D", False), ("9D", True)]:
        t = median_time(lambda: VQF(Ts).updateBatch(gyr, acc, m if with_mag else None), repeats)
        out[name] = 1e9 * t / len(gyr)
    return out


def filterpy_ekf_per_sample(log, ok, mag, n, repeats):
    """The paper's 12-state EKF as a Python user would write it with filterpy.

    dR from the gyro (Rodrigues), F = blkdiag(dR, I9), Q on Bc from the rotation
    noise, H = [W, dW·Bc/dw, I], R = sigma_m^2 I."""
    from filterpy.kalman import ExtendedKalmanFilter

    idx = np.flatnonzero(ok)[: n + 1]
    t, gyr, Bp = log.t[idx], log.gyr[idx], mag[idx]

    def Wm(w):
        return np.array([[w[0], w[3], w[4]], [w[3], w[1], w[5]], [w[4], w[5], w[2]]])

    def hx(x):
        return Wm(x[3:9]) @ x[0:3] + x[9:12]

    def HJ(x):
        b = x[0:3]
        M = np.array([[b[0], 0, 0, b[1], b[2], 0], [0, b[1], 0, b[0], 0, b[2]], [0, 0, b[2], 0, b[0], b[1]]])
        return np.hstack([Wm(x[3:9]), M, np.eye(3)])

    # filterpy's predict() applies x = F·x itself (F holds the linear dR).
    def run_exact():
        ekf = ExtendedKalmanFilter(dim_x=12, dim_z=3)
        ekf.x = np.concatenate([Bp[0], [1, 1, 1, 0, 0, 0], [0, 0, 0]])
        ekf.P = np.diag([1.0] * 3 + [0.04] * 3 + [0.01] * 3 + [1e4] * 3)
        ekf.R = 0.7 * np.eye(3)
        for k in range(1, len(t)):
            dt = t[k] - t[k - 1]
            th = gyr[k] * dt
            a = np.linalg.norm(th)
            Kx = np.array([[0, -th[2], th[1]], [th[2], 0, -th[0]], [-th[1], th[0], 0]])
            R = np.eye(3) + (np.sin(a) / a if a > 1e-12 else 1.0) * Kx + \
                ((1 - np.cos(a)) / a**2 if a > 1e-12 else 0.5) * Kx @ Kx
            F = np.eye(12)
            F[0:3, 0:3] = R.T
            ekf.F = F
            b = ekf.x[0:3]
            Q = np.zeros((12, 12))
            Q[0:3, 0:3] = 1e-6 * dt * (b @ b * np.eye(3) - np.outer(b, b))
            ekf.Q = Q
            ekf.predict()
            ekf.update(Bp[k], HJ, hx)
        return ekf

    return 1e9 * median_time(run_exact, repeats, warmup=False) / n


# ---------------------------------------------------------------- ellipsoid
def scipy_ellipsoid(points, F):
    """Ellipsoid fit as a NumPy/SciPy user would: least squares on | |S(m - h)| - F | over S (sym), h."""
    from scipy.optimize import least_squares

    h0 = points.mean(axis=0)
    x0 = np.concatenate([[1, 1, 1, 0, 0, 0], h0])

    def res(x):
        S = np.array([[x[0], x[3], x[4]], [x[3], x[1], x[5]], [x[4], x[5], x[2]]])
        return np.linalg.norm((points - x[6:]) @ S.T, axis=1) - F

    return least_squares(res, x0, method="lm")


# ---------------------------------------------------------------- batch
def sim_log(minutes, seed=1):
    return ironcal.simulate("figure8", duration=60.0 * minutes, seed=seed)


def keyframe_rows(log, rate=20.0):
    """Keyframe row indices: every n-th row, n = log rate / keyframe rate."""
    step = int(round(1.0 / (rate * float(np.median(np.diff(log.t))))))
    return np.arange(0, len(log.t), step)


def gtsam_batch(log, kf, W0, V0, attitudes, F=52.6, sigma_m=0.83666, gyro_noise=0.001, floor=0.002,
                sigma_g=0.05, max_iter=100):
    import gtsam

    X = lambda k: gtsam.symbol("x", k)  # noqa: E731
    Kw, KV, Km = gtsam.symbol("w", 0), gtsam.symbol("v", 0), gtsam.symbol("m", 0)
    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()

    def Wm(w):
        return np.array([[w[0], w[3], w[4]], [w[3], w[1], w[5]], [w[4], w[5], w[2]]])

    mag_noise = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Cauchy.Create(3.0),
                                               gtsam.noiseModel.Isotropic.Sigma(3, sigma_m))

    def mag_factor(Bp):
        def err(this, v, H):
            R = v.atRot3(this.keys()[0]).matrix()
            w, V, m = v.atVector(this.keys()[1]), v.atVector(this.keys()[2]), v.atVector(this.keys()[3])
            W = Wm(w)
            Bc = R.T @ m
            if H is not None:
                cx = np.array([[0, -Bc[2], Bc[1]], [Bc[2], 0, -Bc[0]], [-Bc[1], Bc[0], 0]])
                H[0] = W @ cx  # right perturbation R·Exp(ξ): d(Rᵀm) = [Rᵀm]× ξ
                H[1] = np.array([[Bc[0], 0, 0, Bc[1], Bc[2], 0], [0, Bc[1], 0, Bc[0], 0, Bc[2]],
                                 [0, 0, Bc[2], 0, Bc[0], Bc[1]]])
                H[2] = np.eye(3)
                H[3] = W @ R.T
            return W @ Bc + V - Bp

        return err

    sig_th = np.sqrt(gyro_noise**2 * 0.05 + floor**2)
    between_noise = gtsam.noiseModel.Isotropic.Sigma(3, sig_th)
    att_noise = gtsam.noiseModel.Isotropic.Sigma(2, sigma_g)
    up = gtsam.Unit3(np.array([0.0, 0.0, 1.0]))
    for j, i in enumerate(kf):
        values.insert(X(j), gtsam.Rot3(attitudes[j]))
        graph.add(gtsam.CustomFactor(mag_noise, [X(j), Kw, KV, Km], mag_factor(log.mag[i].copy())))
        a = log.acc[i]
        graph.add(gtsam.AttitudeFactorRot3(X(j), up, att_noise, gtsam.Unit3(a / np.linalg.norm(a))))
        if j > 0:
            dR = np.eye(3)
            for r in range(kf[j - 1] + 1, i + 1):
                dR = dR @ gtsam.Rot3.Expmap(log.gyr[r] * (log.t[r] - log.t[r - 1])).matrix()
            graph.add(gtsam.BetweenFactorRot3(X(j - 1), X(j), gtsam.Rot3(dR), between_noise))
    # Priors on w and V as the EKF's; gauges as stiff factors (sigma 1e-3 of the unit).
    graph.add(gtsam.PriorFactorVector(Kw, np.array([1, 1, 1, 0, 0, 0.0]),
                                      gtsam.noiseModel.Diagonal.Sigmas(np.array([0.2] * 3 + [0.1] * 3))))
    graph.add(gtsam.PriorFactorVector(KV, np.zeros(3), gtsam.noiseModel.Isotropic.Sigma(3, 100.0)))

    def gauge(this, v, H):
        m = v.atVector(this.keys()[0])
        n = np.linalg.norm(m)
        if H is not None:
            H[0] = np.vstack([[1e3, 0, 0], 1e3 / F * m / n])
        return np.array([m[0] * 1e3, (n - F) * 1e3 / F])

    graph.add(gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(2), [Km], gauge))
    # m_e: the mean world-frame field of the initial calibration, east component zeroed.
    Bc0 = (np.linalg.inv(W0) @ (log.mag[kf] - V0).T).T
    me = np.mean([attitudes[j] @ Bc0[j] for j in range(len(kf))], axis=0)
    me = np.array([0.0, np.hypot(me[0], me[1]), me[2]])
    me *= F / np.linalg.norm(me)
    values.insert(Kw, np.array([W0[0, 0], W0[1, 1], W0[2, 2], W0[0, 1], W0[0, 2], W0[1, 2]]))
    values.insert(KV, np.asarray(V0, float))
    values.insert(Km, me)
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iter)
    params.setRelativeErrorTol(1e-10)
    params.setAbsoluteErrorTol(1e-10)
    t0 = time.perf_counter()
    opt = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
    result = opt.optimize()
    elapsed = time.perf_counter() - t0
    w = result.atVector(Kw)
    return elapsed, Wm(w), result.atVector(KV), opt.iterations()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--build", default=os.path.join(ROOT, "build-bench"))
    ap.add_argument("--log", default=os.path.join(ROOT, "..", "shared", "data", "broad",
                                                  "02_undisturbed_slow_rotation_B.csv"))
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--gtsam-minutes", type=float, default=3.0,
                    help="length of the simulated log for the GTSAM comparison (its Python factors are slow: "
                         "the 10-minute log takes GTSAM ~8 min)")
    ap.add_argument("--quick", action="store_true", help="fewer repetitions and smaller logs (a smoke run)")
    a = ap.parse_args()
    reps = 2 if a.quick else a.repeats
    minutes = 1.0 if a.quick else a.minutes
    print(f"machine: {platform.node()}, {os.cpu_count()} cores, {platform.processor() or platform.machine()}, "
          f"Python {platform.python_version()}; medians of {reps} unless stated", flush=True)

    log, ok, mag = load_real(a.log)
    print(f"real log: {a.log}: {ok.sum()} rows with IMU and magnetometer, "
          f"{log.t[-1] - log.t[0]:.0f} s at {1 / np.median(np.diff(log.t)):.0f} Hz", flush=True)
    core = cpp_core(a.build, a.log, reps)
    # The per-sample comparison alternates the two, round by round, so that both see the same
    # machine: a shared VM's speed drifts between minutes (one VQF measurement came out 2.5x
    # slower than the next). Medians of the rounds, and the median of the per-round ratios.
    rounds = []
    for _ in range(reps):
        c = cpp_core(a.build, a.log, 3, "BM_FilterStep|BM_WholeStep")
        rounds.append((c["BM_FilterStep"], c["BM_WholeStep"], vqf_per_sample(log, ok, mag, 3)))
    filt = statistics.median(r[0] for r in rounds)
    whole = statistics.median(r[1] for r in rounds)
    v = {k: statistics.median(r[2][k] for r in rounds) for k in ("6D", "9D")}
    ratio6 = statistics.median(r[0] / r[2]["6D"] for r in rounds)
    ratio9 = statistics.median(r[1] / r[2]["9D"] for r in rounds)
    print(f"  per-sample rounds (filter, whole step, VQF 6D, VQF 9D; ns): "
          + "; ".join(f"{r[0]:.0f} {r[1]:.0f} {r[2]['6D']:.0f} {r[2]['9D']:.0f}" for r in rounds))
    row(f"filter step (C++) vs VQF 6D updateBatch, per sample ({reps} alternating rounds)", f"{filt:.0f} ns",
        f"{v['6D']:.0f} ns", f"{ratio6:.2f}x", "")
    row(f"whole per-sample step (filter + EKF, C++) vs VQF 9D updateBatch ({reps} alternating rounds)",
        f"{whole:.0f} ns", f"{v['9D']:.0f} ns", f"{ratio9:.2f}x", "<= 0.5x VQF")
    row("EKF predict / magnetometer update / both (C++)", f"{core['BM_EkfPredict']:.0f} / "
        f"{core['BM_EkfUpdate']:.0f} / {core['BM_EkfPredictUpdate']:.0f} ns", "", "", "")
    t_py = median_time(lambda: ironcal.calibrate(log.t, log.gyr, log.acc, np.where(ok[:, None], mag, np.nan),
                                                 mag_time_offset=0.0), reps)
    py_ns = 1e9 * t_py / len(log.t)
    row("Python batch API ironcal.calibrate (per row, arrays in memory) vs VQF 9D", f"{py_ns:.0f} ns",
        f"{v['9D']:.0f} ns", f"{py_ns / v['9D']:.2f}x", "")
    n_fp = 500 if a.quick else 3000
    fp = filterpy_ekf_per_sample(log, ok, mag, n_fp, max(1, reps // 2))
    row(f"whole per-sample step vs the same EKF in filterpy ({n_fp} samples)", f"{whole:.0f} ns",
        f"{fp / 1e3:.0f} us", f"{fp / whole:.0f}x faster", ">= 100x")

    sim = sim_log(1.0)
    for n in (1000, 100000):
        pts = np.tile(sim.mag, (n // len(sim.mag) + 1, 1))[:n]
        ours = core[f"BM_EllipsoidFit/{n}"]
        ts = median_time(lambda: scipy_ellipsoid(pts, 52.6), max(1, reps // 2 if n > 1000 else reps))
        row(f"ellipsoid fit, {n} points: ironcal (C++) vs SciPy least_squares", f"{ours / 1e6:.3f} ms",
            f"{ts * 1e3:.1f} ms", f"{ts * 1e9 / ours:.0f}x faster", "")

    # Batch smoother: real log (C++ harness: medians, window update too).
    out = subprocess.run([os.path.join(a.build, "ironcal_bench_smoother"), a.log, str(max(1, reps // 2))],
                         check=True, capture_output=True, text=True).stdout
    for line in out.splitlines():
        print("  " + line)
        if line.startswith("batch"):
            row("batch, 3-min 286 Hz real log (defaults, all readings)", line.split("median ")[1].split(" total")[0] + " total",
                "", "", "< 0.5 s")
        if line.startswith("window update") and "keyframe readings only" in line:
            row("sliding-window update, 10 s at 20 Hz keyframes, keyframe readings", line.split("median ")[1].split(",")[0],
                "", "", "< 5 ms median")
        if line.startswith("window update") and "all readings attached" in line:
            ms = float(line.split("median ")[1].split(" ms")[0])
            row("sliding-window solve, 10 s at 20 Hz keyframes, all readings", f"{ms:.2f} ms", "", "", "")
        if line.startswith("window over the whole log"):
            every = re.search(r"a solve every (.*?keyframes?)", line).group(1)
            rt = re.search(r"\(([0-9.]+x) real time\)", line).group(1)
            extra = (", |dV| " + line.split("|V - V(every keyframe)| ")[1].split(",")[0]) if "|V - V" in line else ""
            row(f"sliding window over the whole real log, all readings, a solve every {every}", f"{rt} real time{extra}",
                "", "", ">= 20x real time")
    out = subprocess.run([os.path.join(a.build, "ironcal_bench_smoother"), "--sim-minutes", str(minutes),
                          str(max(1, reps // 2))], check=True, capture_output=True, text=True).stdout.strip()
    print("  " + out)
    t_sim = float(out.split("median ")[1].split(" s")[0])
    rss = out.split("peak RSS ")[1].split(" MB")[0]
    row(f"batch, {minutes:.0f}-min 100 Hz simulated log (all readings): time, peak RSS", f"{t_sim:.2f} s, {rss} MB",
        "", "", "< 2 s")

    # The online pair's real-time side: latency with the worker running (rows of
    # the real log replayed at 4x real time; recursive rows: after the EKF's
    # start-up window, whose solves dominate the tail of all rows).
    rounds = 5
    out = subprocess.run([os.path.join(a.build, "ironcal_bench_smoother"), "--latency", a.log, "4",
                          "30" if a.quick else "120", str(rounds)], check=True, capture_output=True, text=True).stdout
    for line in out.splitlines():
        print("  " + line)
        # Exact labels: the pair's recursive rows are also broken down by
        # what each row did ("recursive rows with ..."), not the row wanted.
        if line.startswith("latency ratio pair/alone, recursive rows:"):
            ratios = line.split(": ", 1)[1]
        if line.startswith("latency ratio pair/alone, recursive rows, median of the"):
            per_round = line.split(": ", 1)[1]
        if line.startswith("latency ekf alone, recursive rows:"):
            alone = line.split(": ", 1)[1].split(" (")[0]
        if line.startswith("latency pair with worker, recursive rows:"):
            pair = line.split(": ", 1)[1].split(" (")[0]
    row("online pair: real-time thread per row, worker running (4x real time, recursive rows) vs the EKF alone",
        pair, alone, f"median of {rounds} rounds' ratios: {per_round}; all rounds' rows pooled: {ratios}",
        "p99.9 <= 1.5x")

    # The same batch problem in GTSAM: keyframe readings only, no bias, no time offset.
    g_minutes = 1.0 if a.quick else a.gtsam_minutes
    s = sim_log(g_minutes)
    kf = keyframe_rows(s)
    cfg = ironcal.SmootherSettings()  # the time offset is held: mag_time_offset=0.0 below
    cfg.attach_readings = False
    cfg.sigma_bias = 1e-9  # GTSAM's problem has no bias: hold it at 0
    ours = {}

    def run_ours():
        ours["r"] = ironcal.calibrate(s.t, s.gyr, s.acc, s.mag, method="batch", field_strength=52.6,
                                      mag_time_offset=0.0, smoother_config=cfg)

    t_ours = median_time(run_ours, max(1, reps // 2))
    r = ours["r"]
    e_ours = (np.linalg.norm(r.V - s.truth["V"]), np.linalg.norm(r.W - s.truth["W"]))
    ekf = ironcal.calibrate(s.t, s.gyr, s.acc, s.mag, field_strength=52.6, mag_time_offset=0.0)
    att = [_rot(q) for q in ironcal.run_calibrator(s.t, s.gyr, s.acc, s.mag)["q_es"][kf]]
    t_g, Wg, Vg, it = gtsam_batch(s, kf, ekf.W, ekf.V, att)
    e_g = (np.linalg.norm(Vg - s.truth["V"]), np.linalg.norm(Wg - s.truth["W"]))
    row(f"same batch problem, {g_minutes:.0f}-min sim, {len(kf)} keyframes: ironcal (Python API, incl. frontend) "
        f"vs GTSAM LM ({it} iterations, from the same EKF start)",
        f"{t_ours:.2f} s, |dV| {e_ours[0]:.3f} uT, |dW| {e_ours[1]:.4f}",
        f"{t_g:.2f} s, |dV| {e_g[0]:.3f} uT, |dW| {e_g[1]:.4f}", f"{t_ours / t_g:.4f}x", "<= 0.5x GTSAM")

    import python_vs_cli

    n_rows = 100_000 if a.quick else 1_000_000
    t = python_vs_cli.measure(n_rows, max(1, reps // 2))
    row(f"Python load_csv + calibrate vs the command, {n_rows} rows", f"{t['py+load']:.2f} s", f"{t['cli']:.2f} s",
        f"{t['py+load'] / t['cli']:.2f}x", "")
    row(f"Python calibrate on arrays vs the command, {n_rows} rows", f"{t['py']:.2f} s", f"{t['cli']:.2f} s",
        f"{t['py'] / t['cli']:.2f}x", "")

    print("\n| measured | ironcal | alternative | ratio | target |\n|---|---|---|---|---|")
    for r_ in RESULTS:
        print("| " + " | ".join(r_) + " |")


def _rot(q):
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


if __name__ == "__main__":
    main()
