"""Sensor streams of a flight log and their merge into the rows of a `Log`.

A reader hands over each sensor as a `Stream` (integer timestamps in the
format's own tick, values in ironcal's units); `merge` turns an IMU stream
and one magnetometer stream into time-ordered rows, NaN where a row has no
reading of a sensor, as `load_csv` gives them.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np


@dataclass
class Stream:
    """One sensor's readings: ``ticks`` (N,) int64 in units of ``tick`` seconds
    (ULog, DataFlash: 1e-6; ROS: 1e-9), ``values`` (N, k) float64."""

    name: str  # where it came from, e.g. "sensor_mag[1]" or "MAG[0]"
    ticks: np.ndarray
    values: np.ndarray
    tick: float
    device: Optional[int] = None  # device id (ULog) or instance (DataFlash)
    meta: dict = field(default_factory=dict)

    @property
    def rate_hz(self) -> float:
        """Median sample rate; 0 with fewer than two readings."""
        if len(self.ticks) < 2:
            return 0.0
        return float(1.0 / (np.median(np.diff(self.ticks)) * self.tick))


def clean(s: Stream) -> tuple:
    """The stream with readings that cannot be used taken out, counted: a
    non-finite value (``non_finite``), a time not after the previous kept
    reading's (``time_not_increasing``: repeats and steps backwards)."""
    ok = np.all(np.isfinite(s.values), axis=1)
    counts = {"non_finite": int((~ok).sum())}
    ticks, values = s.ticks[ok], s.values[ok]
    # Keep a reading only if its time is after every kept one before it.
    keep = np.ones(len(ticks), dtype=bool)
    if len(ticks) > 1:
        running = np.maximum.accumulate(ticks)
        keep[1:] = ticks[1:] > running[:-1]
    counts["time_not_increasing"] = int((~keep).sum())
    return Stream(s.name, ticks[keep], values[keep], s.tick, s.device, dict(s.meta)), counts


def merge(imu: Stream, mag: Stream) -> dict:
    """Rows of both streams by time (s from the earliest reading): a reading
    of each at the same tick shares a row. ``imu.values`` is (N, 6)
    [gyr rad/s, acc m/s²], ``mag.values`` (M, 3) µT; both cleaned first."""
    if imu.tick != mag.tick:
        raise ValueError(f"{imu.name} and {mag.name} have different time ticks")
    imu, imu_skips = clean(imu)
    mag, mag_skips = clean(mag)
    if len(imu.ticks) == 0 or len(mag.ticks) == 0:
        raise ValueError(f"no usable readings in {imu.name if len(imu.ticks) == 0 else mag.name}")
    ticks = np.union1d(imu.ticks, mag.ticks)
    t0 = int(ticks[0])
    n = len(ticks)
    gyr = np.full((n, 3), np.nan)
    acc = np.full((n, 3), np.nan)
    m = np.full((n, 3), np.nan)
    i = np.searchsorted(ticks, imu.ticks)
    gyr[i] = imu.values[:, :3]
    acc[i] = imu.values[:, 3:6]
    m[np.searchsorted(ticks, mag.ticks)] = mag.values
    return {"t": (ticks - t0).astype(np.float64) * imu.tick, "gyr": gyr, "acc": acc, "mag": m, "t0": t0,
            "skipped": {"imu": imu_skips, "mag": mag_skips}}
