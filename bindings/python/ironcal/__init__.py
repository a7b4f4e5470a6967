"""ironcal: real-time magnetometer calibration from the IMU beside it.

The algorithms are the C++ library's (``ironcal._ironcal``); this module
converts NumPy arrays and gathers results. Conventions (see the README):
sensor-to-ENU attitude, quaternions scalar first ``[w, x, y, z]``,
``Bp = W·Bc + V``, units s, rad/s, m/s², µT.

Arrays are rows of a time-ordered log: ``t`` (N,), ``gyr``/``acc``/``mag``
(N, 3), float64 (integer arrays are accepted and converted to float64). A row that is entirely NaN means "no reading of that sensor
in this row" (like an empty CSV cell); any other non-finite value, a wrong
shape or dtype, disagreeing lengths or non-increasing ``t`` raise
``ValueError`` naming the argument.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional, Union

import numpy as np

from . import _ironcal
from ._ironcal import (  # noqa: F401  (re-exported)
    Calibrator,
    CalibratorConfig,
    ChangeDetectionConfig,
    EkfConfig,
    Loss,
    MagEkf,
    MahonyConfig,
    MahonyFilter,
    OnlineCalibrator,
    OnlineConfig,
    SlidingWindowSmoother,
    SmootherConfig,
    SmootherSettings,
    SoftIronModel,
    UpdateStatus,
    WorkerMode,
    apply,
    ellipsoid_fit,
    export_parameters,
)

__all__ = [
    "Calibrator", "CalibratorConfig", "ChangeDetectionConfig", "EkfConfig", "Loss", "MagEkf", "MahonyConfig", "MahonyFilter",
    "OnlineCalibrator", "OnlineConfig", "SlidingWindowSmoother", "SmootherConfig", "SmootherSettings", "SoftIronModel", "UpdateStatus",
    "WorkerMode", "CalibrationResult", "Log",
    "apply", "calibrate", "calibrate_joint", "ellipsoid_fit", "export_parameters", "load_csv", "load_log", "load_logs", "run_calibrator", "simulate",
]

METHODS = ("ekf", "gyro-ekf", "ellipsoid", "smoother", "batch", "online")


class CalibrationResult:
    """What `calibrate` found: every field of the command's JSON report, with
    the same keys, units and values (made from the same C++ description),
    as attributes — ``r.W``, ``r.V``, ``r.usable``, ``r.quality["verdict"]``,
    ``r.world_rms_angle_deg_after`` ... — plus the per-row series the command
    writes to its ``--output`` CSV:

    ``t`` (N,) s; ``cal`` (N, 3) µT, the calibrated reading at each row
    (online methods: causal, with the estimate at that row), NaN where a row
    has none; ``mag_status``, ``imu_status``: per-row status names ("used",
    "skipped_repeated", ..., "absent"); with ``history=True`` ``history``
    (dict of (N, 6) ``w``/``sigma_w`` and (N, 3) ``V``/``sigma_V``); smoother
    methods ``trajectory_t``, ``trajectory_q`` (keyframe attitudes [w x y z]).

    ``units`` maps a field (nested ones dotted: ``quality.rms_residual``) to
    its unit; ``fields()`` lists the report's keys, ``to_dict()`` gives them
    as a dict (as the JSON has them, arrays as NumPy arrays).
    """

    def __init__(self, fields: dict, units: dict, series: dict):
        self.__dict__["_fields"] = fields
        self.__dict__["_series"] = series
        self.__dict__["units"] = units

    def __getattr__(self, name: str) -> Any:
        # Only called for names not found normally; during copy/unpickling
        # the instance may not be filled in yet.
        for key in ("_fields", "_series"):
            d = self.__dict__.get(key, {})
            if name in d:
                return d[name]
        raise AttributeError(f"CalibrationResult has no field {name!r}")

    def __reduce__(self):  # copy and pickle
        return (CalibrationResult, (self._fields, self.units, self._series))

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError("CalibrationResult is read-only")

    def __dir__(self):
        return sorted(set(super().__dir__()) | set(self._fields) | set(self._series))

    def fields(self) -> list:
        return list(self._fields)

    def to_dict(self) -> dict:
        return dict(self._fields)

    @property
    def samples(self) -> int:
        """Rows in the per-row series."""
        return len(self._series["t"])

    def __repr__(self) -> str:
        V = np.array2string(np.asarray(self.V), precision=3, separator=", ")
        return (f"CalibrationResult(method={self.method!r}, usable={self.usable}, V={V} uT, "
                f"field_strength={self.field_strength:.3f} uT, verdict={self.quality['verdict']!r}, "
                f"rms {self.rms_before:.3g} -> {self.rms_after:.3g} uT, {self.samples} rows)")


@dataclass
class Log:
    """A log as arrays (see the module docstring); ``ref_q`` (N, 4) or None;
    ``info``: where the readings came from (flight logs: see `ironcal.logs`)."""

    t: np.ndarray
    gyr: np.ndarray
    acc: np.ndarray
    mag: np.ndarray
    ref_q: Optional[np.ndarray] = None
    truth: dict = field(default_factory=dict)  # simulated logs: W, V, m_e
    info: dict = field(default_factory=dict)


def _config_and_offset(config, field_strength, mag_time_offset):
    """The calibrator config with the field strength (its gauge), and the
    time offset held (seconds) or None: estimated, as the command does by default."""
    cfg = config if config is not None else CalibratorConfig()
    if field_strength is not None:
        cfg.ekf.field_strength = float(field_strength)
    if mag_time_offset is None or isinstance(mag_time_offset, str):
        if mag_time_offset not in (None, "auto"):
            raise ValueError(f"mag_time_offset must be a number or 'auto' (got {mag_time_offset!r})")
        return cfg, None
    return cfg, float(mag_time_offset)


def calibrate(t, gyr, acc, mag, method: str = "ekf", config: Optional[CalibratorConfig] = None,
              field_strength: Optional[float] = None,
              mag_time_offset: Union[float, str, None] = None,
              smoother_config: Optional[SmootherSettings] = None, ref_q=None,
              hold_reference_attitude: bool = False, history: bool = False,
              inflate_sigma: bool = True, unit_check: bool = True,
              t_start: Optional[float] = None, t_end: Optional[float] = None,
              hand_back: bool = True) -> CalibrationResult:
    """Calibrate a whole log; the per-sample loop runs in C++ with the GIL released.

    method: "ekf", "gyro-ekf", "ellipsoid", "smoother" (sliding window), "batch" or
    "online" (the EKF with the window beside it, each window solve handed back;
    run synchronously, the same result run to run; ``hand_backs`` counts them).
    hand_back: online only — off runs the window beside the EKF without
    changing it (the EKF alone's output).
    field_strength (µT): gauge |Bc| = F; otherwise det W = 1.
    mag_time_offset: seconds, or "auto" (the default, as the command's) to
    estimate it (EKF: search over candidates; smoother/batch: a solver unknown).
    ref_q: optional (N, 4) reference attitude [w x y z], for the world-frame metric.
    hold_reference_attitude: batch only — hold the attitudes at ref_q (the
    "oracle" fit of W, V and the earth field).
    Smoother methods also give ``trajectory_t`` and ``trajectory_q``
    (keyframe attitudes [w x y z]; batch: whole log, window: its last window),
    ``earth_field``, ``gyro_bias`` and their σ.
    history: online methods — also return the estimate after every row in
    ``history``: ``w`` (N, 6) [W11 W22 W33 W12 W13 W23], ``V`` (N, 3)
    and their 1-σ, in the result's gauge, NaN before the EKF starts.
    inflate_sigma: scale σ (and the covariances) by ``sigma_inflation``,
    √max(1, long-run variance ratio of the final residuals |W⁻¹(Bp − V)| − F):
    the estimators assume independent readings, real ones come in runs.
    ``residual_variance_ratio`` holds the ratio (NaN: too few readings).
    unit_check: refuse values that look like a unit mistake (ValueError naming
    each: time, accelerometer, magnetometer, gyro), as the command does.
    t_start, t_end (s): calibrate only the rows with t_start <= t <= t_end
    (the per-row arrays of the result are those rows').
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS} (got {method!r})")
    if not hand_back and method != "online":
        raise ValueError("hand_back goes with method='online'")
    cfg, offset = _config_and_offset(config, field_strength, mag_time_offset)
    sc = smoother_config if smoother_config is not None else SmootherSettings()
    if isinstance(sc, SmootherConfig) and (repr(sc.frontend) != repr(CalibratorConfig()) or not sc.estimate_time_offset):
        # One setting, one place: here the frontend is `config` and the
        # offset `mag_time_offset`.
        raise ValueError("smoother_config.frontend / estimate_time_offset are not used by calibrate: give config= and "
                         "mag_time_offset= (a SmootherSettings holds the rest)")
    d = _ironcal._calibrate(t, gyr, acc, mag, method, cfg, offset, sc, ref_q, bool(hold_reference_attitude),
                            bool(history), bool(inflate_sigma), bool(unit_check),
                            -np.inf if t_start is None else float(t_start), np.inf if t_end is None else float(t_end),
                            bool(hand_back))
    return CalibrationResult(*d)


def run_calibrator(t, gyr, acc, mag, config: Optional[CalibratorConfig] = None) -> dict:
    """Stream a log through the C++ Calibrator and return its history per row:
    ``x`` (N, 12) and ``P`` (N, 12, 12) — the EKF state in its internal scale,
    NaN before it starts — ``q_es`` (N, 4), and the statuses. For
    cross-checking against `ironcal.reference`."""
    return _ironcal._run_calibrator(t, gyr, acc, mag, config if config is not None else CalibratorConfig())


def simulate(scenario: str = "figure8", duration: float = 60.0, seed: int = 1, imu_rate: float = 100.0,
             mag_rate: float = 100.0, gyro_bias=(0.0, 0.0, 0.0), mag_delay: float = 0.0,
             rest_after: float = 0.0, W=None, V=None, field_strength: float = 52.6,
             sigma_m: float = 0.83666) -> Log:
    """Seeded simulated log (rows merged by time); truth in ``Log.truth`` and
    ``Log.ref_q``. scenario: figure8, phone_call, walking, shaking, static.
    gyro_bias in rad/s; W, V default to the paper's Table 2."""
    d = _ironcal._simulate(scenario, float(duration), float(rest_after), int(seed), float(imu_rate),
                           float(mag_rate), np.asarray(gyro_bias, dtype=float), float(mag_delay),
                           None if W is None else np.asarray(W, dtype=float),
                           None if V is None else np.asarray(V, dtype=float), float(field_strength),
                           float(sigma_m))
    return Log(d["t"], d["gyr"], d["acc"], d["mag"], d["ref_q"], {"W": d["W"], "V": d["V"], "m_e": d["m_e"]})


def calibrate_joint(logs, names=None, config: Optional[CalibratorConfig] = None,
                    field_strength: Optional[float] = None, mag_time_offset: Union[float, str, None] = None,
                    smoother_config: Optional[SmootherSettings] = None, inflate_sigma: bool = True,
                    unit_check: bool = True) -> CalibrationResult:
    """Several logs of one device, one calibration: the batch over all of
    them with one W, V, each log with its own attitudes, gyro bias, time
    offset and earth field (``joint_logs``: one dict per log). It determines
    what logs too gentle alone do not, and says so through the covariance
    (``sigma_W``, ``sigma_V``, the quality report). logs: `Log` objects (or
    (t, gyr, acc, mag[, ref_q]) tuples); names label them (default log1 ...).
    The per-row arrays cover the logs one after the other, each starting 1 s
    after the previous one ends. Other arguments as `calibrate`'s."""
    items = []
    for lg in logs:
        if isinstance(lg, Log):
            items.append((lg.t, lg.gyr, lg.acc, lg.mag, lg.ref_q))
        else:
            lg = tuple(lg)
            items.append(lg + (None,) * (5 - len(lg)))
    names = [f"log{k + 1}" for k in range(len(items))] if names is None else [str(n) for n in names]
    if len(names) != len(items):
        raise ValueError(f"{len(names)} names for {len(items)} logs")
    cfg, offset = _config_and_offset(config, field_strength, mag_time_offset)
    sc = smoother_config if smoother_config is not None else SmootherSettings()
    d = _ironcal._calibrate_joint(items, names, cfg, offset, sc, bool(inflate_sigma), bool(unit_check))
    return CalibrationResult(*d)


def load_csv(path: str, columns: Optional[dict] = None, time_unit: Optional[str] = None,
             gyro_unit: Optional[str] = None, acc_unit: Optional[str] = None, mag_unit: Optional[str] = None,
             unit_check: bool = True) -> Log:
    """Read a log the way the ``ironcal`` command does: the native header
    t,gx,gy,gz,ax,ay,az,mx,my,mz[,ref_qw..ref_qz], headers with units such as
    "Gyroscope X (deg/s)" (converted), or any CSV given ``columns``
    ({field: header}) and units (time s/ms/us/ns, gyro rad/s/deg/s, acc
    m/s^2/g, mag uT/nT/mG/G/T); plain or gzip. Empty cells become NaN rows.
    Likely unit mistakes raise ValueError unless ``unit_check=False``."""
    d = _ironcal._load_csv(str(path), dict(columns or {}), time_unit, gyro_unit, acc_unit, mag_unit,
                           bool(unit_check))
    ref = d["ref_q"]
    return Log(d["t"], d["gyr"], d["acc"], d["mag"], None if np.isnan(ref).all() else ref)


from .logs import load_log, load_logs  # noqa: E402  (the readers use Log and load_csv above)
