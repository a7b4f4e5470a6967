"""PX4's magnetometer calibration: the ``CAL_MAGn_*`` parameters, the
correction PX4 applies with them, its inverse, and ironcal's W, V as those
parameters.

PX4 (``src/lib/sensor_calibration/Magnetometer.hpp``) corrects a raw reading
in the sensor's frame as ``R·S·(raw − off)``: ``off`` = ``CAL_MAGn_[XYZ]OFF``
(gauss), ``S`` symmetric with diagonal ``CAL_MAGn_[XYZ]SCALE`` and
off-diagonal ``CAL_MAGn_[XYZ]ODIAG`` (S01, S02, S12), ``R`` the sensor-to-body
rotation: ``CAL_MAGn_ROT`` for an external device, the board rotation
(``SENS_BOARD_ROT`` then ``SENS_BOARD_[XYZ]_OFF`` degrees) for an internal
one (``CAL_MAGn_ROT`` = −1). Power compensation (``CAL_MAG_COMP_TYP``) is not
modelled; a log that uses it is reported as such.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

GAUSS = 100.0  # µT per gauss

# PX4's Rotation enum (src/lib/conversion/rotation.h): roll, pitch, yaw in degrees.
_ROTATIONS = [
    (0, 0, 0), (0, 0, 45), (0, 0, 90), (0, 0, 135), (0, 0, 180), (0, 0, 225), (0, 0, 270), (0, 0, 315),
    (180, 0, 0), (180, 0, 45), (180, 0, 90), (180, 0, 135), (0, 180, 0), (180, 0, 225), (180, 0, 270),
    (180, 0, 315), (90, 0, 0), (90, 0, 45), (90, 0, 90), (90, 0, 135), (270, 0, 0), (270, 0, 45), (270, 0, 90),
    (270, 0, 135), (0, 90, 0), (0, 270, 0), (0, 180, 90), (0, 180, 270), (90, 90, 0), (180, 90, 0), (270, 90, 0),
    (90, 180, 0), (270, 180, 0), (90, 270, 0), (180, 270, 0), (270, 270, 0), (90, 180, 90), (90, 0, 270),
    (90, 68, 293), (0, 315, 0), (90, 315, 0), (270, 0, 180), (270, 0, 270), (0, 90, 180), (0, 9, 180), (0, 45, 0),
    (270, 0, 225), (270, 0, 315),
]


def euler_dcm(roll_deg: float, pitch_deg: float, yaw_deg: float) -> np.ndarray:
    """PX4's Dcm(Euler): Rz(yaw)·Ry(pitch)·Rx(roll)."""
    r, p, y = np.radians([roll_deg, pitch_deg, yaw_deg])
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def rotation_matrix(enum: int) -> np.ndarray:
    if not 0 <= enum < len(_ROTATIONS):
        raise ValueError(f"PX4 rotation {enum} is not one ironcal knows (0..{len(_ROTATIONS) - 1})")
    return euler_dcm(*_ROTATIONS[enum])


@dataclass
class Px4MagCalibration:
    index: int  # n of CAL_MAGn
    device_id: int
    offset: np.ndarray  # µT, sensor frame
    scale: np.ndarray  # S, 3×3 symmetric
    rotation: np.ndarray  # R, sensor to body
    rotation_from: str  # "CAL_MAGn_ROT k" or "board rotation k + offsets"
    power_compensation: bool

    def is_identity(self) -> bool:
        return (not np.any(self.offset) and np.array_equal(self.scale, np.eye(3)) and
                np.allclose(self.rotation, np.eye(3), atol=1e-12))

    def correct(self, raw: np.ndarray) -> np.ndarray:
        """PX4's correction of raw sensor-frame readings (N, 3) µT."""
        return (raw - self.offset) @ self.scale.T @ self.rotation.T

    def undo(self, corrected: np.ndarray) -> np.ndarray:
        """Raw sensor-frame readings from corrected ones."""
        return corrected @ self.rotation @ np.linalg.inv(self.scale).T + self.offset

    def parameters(self, W: np.ndarray, V: np.ndarray) -> dict:
        """ironcal's W, V (for readings in the body frame, ``R·raw``) as this
        device's CAL_MAGn parameters: with S = Rᵀ·W⁻¹·R and off = Rᵀ·V,
        R·S·(raw − off) = W⁻¹·(R·raw − V)."""
        R = self.rotation
        S = R.T @ np.linalg.inv(W) @ R
        off = R.T @ np.asarray(V) / GAUSS
        n = self.index
        p = {f"CAL_MAG{n}_ID": self.device_id}
        for i, a in enumerate("XYZ"):
            p[f"CAL_MAG{n}_{a}OFF"] = float(off[i])
            p[f"CAL_MAG{n}_{a}SCALE"] = float(S[i, i])
        p[f"CAL_MAG{n}_XODIAG"], p[f"CAL_MAG{n}_YODIAG"], p[f"CAL_MAG{n}_ZODIAG"] = (
            float(S[0, 1]), float(S[0, 2]), float(S[1, 2]))
        return p


def sensor_rotation(params: dict, kind: str, n: int) -> tuple:
    """(R, how): the sensor-to-body rotation PX4 gives calibration slot
    ``CAL_{kind}{n}`` (kind MAG, GYRO or ACC): its ``_ROT`` for an external
    device, the board rotation (``SENS_BOARD_ROT`` then ``SENS_BOARD_[XYZ]_OFF``
    degrees) for an internal one (``_ROT`` = −1)."""
    rot = int(params.get(f"CAL_{kind}{n}_ROT", -1))
    if rot >= 0:
        return rotation_matrix(rot), f"CAL_{kind}{n}_ROT {rot}"
    b = int(params.get("SENS_BOARD_ROT", 0))
    R = euler_dcm(float(params.get("SENS_BOARD_X_OFF", 0.0)), float(params.get("SENS_BOARD_Y_OFF", 0.0)),
                  float(params.get("SENS_BOARD_Z_OFF", 0.0))) @ rotation_matrix(b)
    return R, f"board rotation SENS_BOARD_ROT {b} and SENS_BOARD_*_OFF"


def calibration_slot(params: dict, kind: str, device_id: Optional[int]) -> Optional[int]:
    """The n whose ``CAL_{kind}n_ID`` is device_id, or None."""
    if not device_id:
        return None
    return next((n for n in range(4) if int(params.get(f"CAL_{kind}{n}_ID", 0)) == device_id), None)


def find_calibration(params: dict, device_id: Optional[int]) -> Optional[Px4MagCalibration]:
    """The CAL_MAGn whose CAL_MAGn_ID is device_id, or None."""
    n = calibration_slot(params, "MAG", device_id)
    if n is None:
        return None
    g = lambda k, d=0.0: float(params.get(f"CAL_MAG{n}_{k}", d))  # noqa: E731
    S = np.diag([g("XSCALE", 1.0), g("YSCALE", 1.0), g("ZSCALE", 1.0)])
    S[0, 1] = S[1, 0] = g("XODIAG")
    S[0, 2] = S[2, 0] = g("YODIAG")
    S[1, 2] = S[2, 1] = g("ZODIAG")
    R, how = sensor_rotation(params, "MAG", n)
    off = np.array([g("XOFF"), g("YOFF"), g("ZOFF")]) * GAUSS
    return Px4MagCalibration(n, device_id, off, S, R, how, int(params.get("CAL_MAG_COMP_TYP", 0)) != 0)


def correct_imu(params: dict, gyro_id: int, accel_id: int, gyr: np.ndarray, acc: np.ndarray) -> tuple:
    """PX4's correction of raw ``sensor_gyro`` / ``sensor_accel`` readings
    (N, 3), as its sensors module applies it before ``vehicle_imu``:
    ``R·((raw − off)∘scale)`` with the ``CAL_GYROn`` / ``CAL_ACCn`` of the
    device ids (current PX4 has no gyro scale: ``CAL_GYROn_*SCALE`` absent,
    1). Returns ((gyr, acc), how), or (None, reason) when the log does not
    say what to apply: no calibration slot for a device, or thermal
    compensation on (``TC_G_ENABLE`` / ``TC_A_ENABLE``: its offsets are not
    logged)."""
    out, how = [], []
    for kind, dev, tc, data in (("GYRO", gyro_id, "TC_G_ENABLE", gyr), ("ACC", accel_id, "TC_A_ENABLE", acc)):
        if int(params.get(tc, 0)):
            return None, f"{tc} is on: its thermal offsets are not in the log"
        n = calibration_slot(params, kind, dev)
        if n is None:
            return None, f"no CAL_{kind}n_ID for device {dev}: its rotation to the body frame is unknown"
        g = lambda k, d=0.0: float(params.get(f"CAL_{kind}{n}_{k}", d))  # noqa: E731
        off = np.array([g("XOFF"), g("YOFF"), g("ZOFF")])
        scale = np.array([g("XSCALE", 1.0), g("YSCALE", 1.0), g("ZSCALE", 1.0)])
        R, rhow = sensor_rotation(params, kind, n)
        out.append(((data - off) * scale) @ R.T)
        how.append(f"CAL_{kind}{n} offsets and scales, {rhow}")
    return (out[0], out[1]), "applied: " + "; ".join(how)
