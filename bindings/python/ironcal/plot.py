"""Plots of a calibration, drawn from the files `ironcal calibrate --plot DIR` writes.

    python3 -m ironcal.plot DIR        # writes DIR/sphere.png, parameters.png, static_drift.png

DIR holds result.json (the JSON report) and rows.csv (one row per magnetometer
reading: raw and calibrated reading, gyro rate, and for the online methods W, V
and their 1-sigma at that row). Needs NumPy and matplotlib only.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

W_NAMES = ["W11", "W22", "W33", "W12", "W13", "W23"]
V_NAMES = ["V_x", "V_y", "V_z"]


def load(directory: str | Path) -> tuple[dict, dict[str, np.ndarray]]:
    """The JSON report and the rows as a dict of columns (status as strings)."""
    d = Path(directory)
    result = json.loads((d / "result.json").read_text())
    with open(d / "rows.csv") as f:
        header = f.readline().strip().split(",")
    status_col = header.index("status")
    numeric = [i for i in range(len(header)) if i != status_col]
    data = np.genfromtxt(d / "rows.csv", delimiter=",", skip_header=1, usecols=numeric, ndmin=2)
    rows = {header[i]: data[:, k] for k, i in enumerate(numeric)}
    rows["status"] = np.genfromtxt(d / "rows.csv", delimiter=",", skip_header=1, usecols=[status_col], dtype=str, ndmin=1)
    return result, rows


def _sphere(ax, radius: float) -> None:
    u, v = np.mgrid[0 : 2 * np.pi : 36j, 0 : np.pi : 18j]
    ax.plot_wireframe(radius * np.cos(u) * np.sin(v), radius * np.sin(u) * np.sin(v), radius * np.cos(v),
                      color="0.75", linewidth=0.4)


def plot_sphere(result: dict, rows: dict, path: Path, max_points: int = 3000) -> None:
    """Raw and calibrated readings against the ideal sphere (the paper's Figures 2-3)."""
    import matplotlib.pyplot as plt

    used = rows["status"] == "used"
    idx = np.flatnonzero(used if used.any() else np.ones_like(used))
    idx = idx[:: max(1, len(idx) // max_points)]
    raw = np.column_stack([rows["mx"], rows["my"], rows["mz"]])[idx]
    cal = np.column_stack([rows["fin_mx"], rows["fin_my"], rows["fin_mz"]])[idx]
    F = result["field_strength"]
    lim = max(np.abs(raw).max(), np.abs(cal).max(), F) * 1.05
    q = result.get("quality", {})
    fig = plt.figure(figsize=(13, 5.5))
    for k, (pts, title) in enumerate([
        (raw, f"raw: RMS distance to the sphere {result['rms_before']:.2f} uT"),
        (cal, f"calibrated ({result['method']}): {result['rms_after']:.2f} uT"),
    ]):
        ax = fig.add_subplot(1, 3, k + 1, projection="3d")
        _sphere(ax, F)
        ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], s=2, c="C3" if k == 0 else "C0", depthshade=False)
        ax.set(xlim=(-lim, lim), ylim=(-lim, lim), zlim=(-lim, lim), xlabel="x (uT)", ylabel="y (uT)",
               zlabel="z (uT)", title=title)
        ax.set_box_aspect((1, 1, 1))
        ax.title.set_fontsize(10)
    ax = fig.add_subplot(1, 3, 3)
    t = rows["t"][idx]
    ax.plot(t, np.linalg.norm(raw, axis=1), ".", ms=2, color="C3", label="raw |Bp|")
    ax.plot(t, np.linalg.norm(cal, axis=1), ".", ms=2, color="C0", label="calibrated |Bc|")
    ax.axhline(F, color="k", lw=0.8, label=f"field strength {F:.1f} uT")
    ax.set(xlabel="t (s)", ylabel="|B| (uT)", title=f"verdict: {q.get('verdict', '?')}")
    ax.legend(fontsize=8, loc="best")
    fig.suptitle(f"{Path(result['log']).name}: raw and calibrated readings against the ideal sphere", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_parameters(result: dict, rows: dict, path: Path) -> bool:
    """W and V over time with their +-3 sigma bands (online methods). False without a history."""
    if "W11" not in rows:
        return False
    import matplotlib.pyplot as plt

    t = rows["t"]
    fig, axes = plt.subplots(3, 3, figsize=(13, 8), sharex=True)
    final_w = np.array(result["W"])
    final = {"W11": final_w[0, 0], "W22": final_w[1, 1], "W33": final_w[2, 2], "W12": final_w[0, 1],
             "W13": final_w[0, 2], "W23": final_w[1, 2], "V_x": result["V"][0], "V_y": result["V"][1],
             "V_z": result["V"][2]}
    for ax, name in zip(axes.flat, W_NAMES + V_NAMES):
        x, s = rows[name], rows["sigma_" + name]
        ok = np.isfinite(x)
        ax.fill_between(t[ok], (x - 3 * s)[ok], (x + 3 * s)[ok], color="C0", alpha=0.25, lw=0, label="±3σ")
        ax.plot(t[ok], x[ok], color="C0", lw=1, label="estimate")
        ax.axhline(final[name], color="k", lw=0.7, ls="--", label="final")
        if ok.any():  # the start-up σ is wide; frame the settled part
            tail = x[ok][len(x[ok]) // 10 :]
            stail = s[ok][len(x[ok]) // 10 :]
            lo, hi = np.min(tail - 3 * stail), np.max(tail + 3 * stail)
            pad = 0.1 * (hi - lo) + 1e-9
            ax.set_ylim(lo - pad, hi + pad)
        ax.set_title(name + (" (uT)" if name.startswith("V") else ""), fontsize=10)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(f"{Path(result['log']).name}: W and V over time ({result['method']}), ±3σ", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def longest_static(t: np.ndarray, gyro_norm: np.ndarray, threshold: float = 0.05, min_s: float = 2.0):
    """(start, end) indices of the longest stretch with |omega| < threshold rad/s, or None."""
    still = np.isfinite(gyro_norm) & (gyro_norm < threshold)
    best, start = None, None
    for i, s in enumerate(np.append(still, False)):
        if s and start is None:
            start = i
        elif not s and start is not None:
            if t[i - 1] - t[start] >= min_s and (best is None or t[i - 1] - t[start] > t[best[1]] - t[best[0]]):
                best = (start, i - 1)
            start = None
    return best


def plot_static_drift(result: dict, rows: dict, path: Path) -> bool:
    """Drift of the calibrated reading while static (the paper's Figure 4). False without a still stretch."""
    seg = longest_static(rows["t"], rows["gyro_norm"])
    if seg is None:
        return False
    import matplotlib.pyplot as plt

    a, b = seg
    t = rows["t"][a : b + 1] - rows["t"][a]
    fig, ax = plt.subplots(figsize=(8, 4.5))
    p = np.column_stack([rows["cal_mx"], rows["cal_my"], rows["cal_mz"]])[a : b + 1]
    if not np.isfinite(p).all():
        p = np.column_stack([rows["fin_mx"], rows["fin_my"], rows["fin_mz"]])[a : b + 1]
    d = np.linalg.norm(p - p[0], axis=1)
    ax.plot(t, d, lw=0.5, color="0.7", label="each reading (sensor noise included, as the paper's Figure 4)")
    k = max(1, int(round(1.0 / max(np.median(np.diff(t)), 1e-6))))
    if len(d) > k:
        avg = np.column_stack([np.convolve(p[:, j], np.ones(k) / k, mode="valid") for j in range(3)])
        ax.plot(t[k - 1 :], np.linalg.norm(avg - avg[0], axis=1), lw=1.2, color="C0",
                label="readings averaged over 1 s")
    if "W11" in rows:  # the calibration's own drift: one fixed reading through W(t), V(t)
        raw0 = np.array([rows["mx"][a], rows["my"][a], rows["mz"][a]])
        cal = []
        for i in range(a, b + 1):
            w = [rows[n][i] for n in W_NAMES]
            W = np.array([[w[0], w[3], w[4]], [w[3], w[1], w[5]], [w[4], w[5], w[2]]])
            cal.append(np.linalg.solve(W, raw0 - np.array([rows[n][i] for n in V_NAMES])))
        cal = np.array(cal)
        ax.plot(t, np.linalg.norm(cal - cal[0], axis=1), lw=1.5, color="C3",
                label="calibration drift (one fixed reading through W(t), V(t))")
    ax.set(xlabel=f"t - {rows['t'][a]:.1f} s", ylabel="|Bc(t) - Bc(t0)| (uT)",
           title=f"{Path(result['log']).name}: drift of calibrated data while static ({t[-1]:.1f} s, |ω| < 0.05 rad/s)")
    ax.title.set_fontsize(10)
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def plot_all(directory: str | Path) -> list[Path]:
    """Draws every plot the data allow into the directory; returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    d = Path(directory)
    result, rows = load(d)
    written = [d / "sphere.png"]
    plot_sphere(result, rows, written[0])
    if plot_parameters(result, rows, d / "parameters.png"):
        written.append(d / "parameters.png")
    if plot_static_drift(result, rows, d / "static_drift.png"):
        written.append(d / "static_drift.png")
    return written


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print(__doc__, file=sys.stderr)
        return 1
    try:
        written = plot_all(argv[0])
    except (OSError, ValueError, KeyError) as e:
        print(f"ironcal.plot: {argv[0]}: {e}", file=sys.stderr)
        return 2
    print("  plots: " + ", ".join(str(p) for p in written))
    if not any(p.name == "parameters.png" for p in written):
        print("  (no W, V history: the method is not online)")
    if not any(p.name == "static_drift.png" for p in written):
        print("  (no static stretch of 2 s or more: no drift plot)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
