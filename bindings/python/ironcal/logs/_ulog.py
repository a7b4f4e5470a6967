"""PX4 ULog, read with `pyulog`.

IMU, the fastest of: ``sensor_combined`` (gyro and accelerometer in the
body frame, the accelerometer at ``timestamp +
accelerometer_timestamp_relative``), ``vehicle_imu`` (delta angle and
velocity over ``delta_*_dt``), and ``sensor_gyro[i]`` with ``sensor_accel[i]``
(raw, in the sensor's frame, as a high-rate logging profile records them:
PX4's ``CAL_GYROn`` / ``CAL_ACCn`` correction and rotation applied here, the
accelerometer interpolated to the gyro's times).

Magnetometers, one per device id: ``sensor_mag`` (raw, in the sensor's frame;
one topic instance per device), ``vehicle_magnetometer`` (the estimator's
input: in current PX4 ``Correct(raw) = R·S·(raw − off)`` with the
``CAL_MAGn_*`` of the matching device, R the board rotation for an internal
device, ``CAL_MAGn_ROT`` for an external one), and old logs'
``magnetometer_ga`` inside ``sensor_combined``. Per device the source with
the highest rate is used. What the vehicle applied to it is established from
the data (`establish_applied`), undone, and said in ``Log.info``.
"""
from __future__ import annotations

import numpy as np

from ._px4 import GAUSS, Px4MagCalibration, correct_imu, find_calibration
from ._streams import Stream

_INVALID_RELATIVE = 0x7FFFFFFF  # PX4's RELATIVE_TIMESTAMP_INVALID


def _xyz(d: dict, prefix: str) -> np.ndarray:
    return np.column_stack([d[f"{prefix}[{i}]"] for i in range(3)]).astype(np.float64)


def _time(d: dict) -> np.ndarray:
    return np.asarray(d["timestamp_sample"] if "timestamp_sample" in d else d["timestamp"], dtype=np.int64)


def imu_streams(ulog) -> list:
    out = []
    for ds in ulog.data_list:
        d = ds.data
        if ds.name == "sensor_combined" and "gyro_rad[0]" in d:
            t = np.asarray(d["timestamp"], dtype=np.int64)
            rel = np.asarray(d.get("accelerometer_timestamp_relative", np.zeros(len(t))), dtype=np.int64)
            # A row whose accelerometer sample is not the gyro's moment: the
            # accelerometer varies slowly at these rates, so it stays in the row.
            out.append(Stream(f"sensor_combined[{ds.multi_id}]", t,
                              np.column_stack([_xyz(d, "gyro_rad"), _xyz(d, "accelerometer_m_s2")]), 1e-6,
                              meta={"accelerometer_offset_max_us": int(np.abs(rel[rel != _INVALID_RELATIVE]).max(initial=0))}))
        elif ds.name == "vehicle_imu" and "delta_angle[0]" in d:
            dta = np.asarray(d["delta_angle_dt"], dtype=np.float64) * 1e-6
            dtv = np.asarray(d["delta_velocity_dt"], dtype=np.float64) * 1e-6
            ok = (dta > 0) & (dtv > 0)
            with np.errstate(divide="ignore", invalid="ignore"):
                gyr = _xyz(d, "delta_angle") / dta[:, None]
                acc = _xyz(d, "delta_velocity") / dtv[:, None]
            vals = np.column_stack([gyr, acc])
            vals[~ok] = np.nan  # counted as non-finite when the streams are merged
            out.append(Stream(f"vehicle_imu[{ds.multi_id}]", _time(d), vals, 1e-6,
                              device=int(d["gyro_device_id"][0]) if "gyro_device_id" in d else None))
    return out + _raw_imu_streams(ulog)


def _raw_imu_streams(ulog) -> list:
    """``sensor_gyro[i]`` paired with ``sensor_accel[i]`` (PX4's sensors module
    pairs the instances so for ``vehicle_imu[i]``), corrected as PX4 corrects
    them. A pair the log cannot correct (see `correct_imu`) is a stream
    with ``meta['unusable']`` saying why."""
    sets = {(ds.name, ds.multi_id): ds.data for ds in ulog.data_list if ds.name in ("sensor_gyro", "sensor_accel")}
    out = []
    for (name, i), g in sorted(sets.items()):
        a = sets.get(("sensor_accel", i))
        if name != "sensor_gyro" or a is None or "x" not in g or "x" not in a or len(g["x"]) < 2 or len(a["x"]) < 2:
            continue
        tg, ta = _time(g), _time(a)
        gyr = np.column_stack([g["x"], g["y"], g["z"]]).astype(np.float64)
        acc_raw = np.column_stack([a["x"], a["y"], a["z"]]).astype(np.float64)
        # The accelerometer at the gyro's times; a gyro reading outside the
        # accelerometer's span gets NaN (counted when the streams are merged).
        acc = np.column_stack([np.interp(tg, ta, acc_raw[:, k], left=np.nan, right=np.nan) for k in range(3)])
        corrected, how = correct_imu(ulog.initial_parameters, int(g["device_id"][0]), int(a["device_id"][0]), gyr, acc)
        stream = Stream(f"sensor_gyro[{i}]+sensor_accel[{i}]", tg, np.column_stack(corrected) if corrected else
                        np.column_stack([gyr, acc]), 1e-6, int(g["device_id"][0]), {"calibration": how})
        if corrected is None:
            stream.meta["unusable"] = how
        out.append(stream)
    return out


def mag_streams(ulog) -> list:
    """Every magnetometer source, each with ``meta['kind']`` "raw" or
    "vehicle" (possibly calibrated on board)."""
    params = ulog.initial_parameters
    prime = int(params.get("CAL_MAG_PRIME", 0)) or int(params.get("CAL_MAG0_ID", 0)) or None
    out = []
    for ds in ulog.data_list:
        d = ds.data
        if ds.name == "sensor_mag" and "x" in d:
            vals = np.column_stack([d["x"], d["y"], d["z"]]).astype(np.float64) * GAUSS
            ext = bool(d["is_external"][0]) if "is_external" in d else None
            out.append(Stream(f"sensor_mag[{ds.multi_id}]", _time(d), vals, 1e-6, int(d["device_id"][0]),
                              {"kind": "raw", "external": ext}))
        elif ds.name == "vehicle_magnetometer" and "magnetometer_ga[0]" in d:
            dev = int(d["device_id"][0]) if "device_id" in d else None
            out.append(Stream(f"vehicle_magnetometer[{ds.multi_id}]", _time(d), _xyz(d, "magnetometer_ga") * GAUSS,
                              1e-6, dev, {"kind": "vehicle", "device_from": "device_id" if dev else None}))
        elif ds.name == "sensor_combined" and "magnetometer_ga[0]" in d:
            rel = np.asarray(d["magnetometer_timestamp_relative"], dtype=np.int64)
            ok = rel != _INVALID_RELATIVE
            t = np.asarray(d["timestamp"], dtype=np.int64)[ok] + rel[ok]
            vals = _xyz(d, "magnetometer_ga")[ok] * GAUSS
            # Each reading repeats on every IMU row until the next one: one per time.
            t, first = np.unique(t, return_index=True)
            out.append(Stream(f"sensor_combined[{ds.multi_id}].magnetometer_ga", t, vals[first], 1e-6, prime,
                              {"kind": "vehicle", "device_from": "CAL_MAG_PRIME" if params.get("CAL_MAG_PRIME") else
                               "CAL_MAG0_ID"}))
    raws = [s for s in out if s.meta["kind"] == "raw"]
    for s in out:
        if s.meta["kind"] == "vehicle" and s.device is None:
            # No device id in the topic: the raw device it equals, else the prime.
            match = _equal_raw(s, raws)
            s.device = match.device if match is not None else prime
            s.meta["device_from"] = f"equals {match.name}" if match is not None else "CAL_MAG_PRIME"
    return out


def _pairs(vehicle: Stream, raw: Stream, window_us: int = 5000):
    """(vehicle, raw) readings matched in time: for each raw reading, the
    first vehicle reading at or after it, within window_us."""
    j = np.searchsorted(vehicle.ticks, raw.ticks)
    ok = j < len(vehicle.ticks)
    ok[ok] &= (vehicle.ticks[j[ok]] - raw.ticks[ok]) <= window_us
    return vehicle.values[j[ok]], raw.values[ok]


def _equal_raw(vehicle: Stream, raws: list):
    for r in raws:
        v, w = _pairs(vehicle, r)
        if len(v) and np.array_equal(v, w):
            return r
    return None


def establish_applied(vehicle: Stream, raws: list, cal: Px4MagCalibration | None) -> dict:
    """What the vehicle applied to a "vehicle" source: "nothing" or "px4"
    (its `Px4MagCalibration`), decided from the data.

    With the device's raw topic in the log, the readings matched in time
    decide: the hypothesis that reproduces them (smaller RMS). Without it,
    the spread of |B|: smaller as logged than with the calibration applied
    to the logged readings means it was applied already (a clear margin,
    0.7x, either way; otherwise PX4's documented behaviour: applied)."""
    if cal is None or cal.is_identity():
        return {"applied": "nothing", "how": "the device's CAL_MAG parameters are the identity" if cal else
                "no CAL_MAG parameters for the device"}
    raw = next((r for r in raws if r.device == vehicle.device), None)
    if raw is not None:
        v, w = _pairs(vehicle, raw)
        if len(v) >= 3:
            rms_nothing = float(np.sqrt(np.mean(np.sum((v - w) ** 2, axis=1))))
            rms_px4 = float(np.sqrt(np.mean(np.sum((v - cal.correct(w)) ** 2, axis=1))))
            applied = "nothing" if rms_nothing <= rms_px4 else "px4"
            return {"applied": applied, "how": f"{len(v)} readings matched with {raw.name}: RMS {rms_nothing:.3g} uT "
                    f"as logged, {rms_px4:.3g} uT with CAL_MAG{cal.index} applied"}
    # Calibrated readings keep a near-constant magnitude as the vehicle turns;
    # the calibration applied a second time spreads it (and raw readings
    # spread it, the calibration applied once gathers it).
    spread_logged = float(np.std(np.linalg.norm(vehicle.values, axis=1)))
    spread_again = float(np.std(np.linalg.norm(cal.correct(vehicle.values), axis=1)))
    how = (f"no raw topic; |B| spread {spread_logged:.3g} uT as logged, {spread_again:.3g} uT with CAL_MAG{cal.index} "
           "applied to it")
    if spread_logged < 0.7 * spread_again:
        return {"applied": "px4", "how": how}
    if spread_again < 0.7 * spread_logged:
        return {"applied": "nothing", "how": how}
    return {"applied": "px4", "how": how + ": too close to tell, assumed applied (PX4 applies CAL_MAG to what it "
            "publishes)"}


def read(path: str) -> list:
    """One entry per magnetometer device: dict(imu=Stream, mag=Stream,
    info=dict), the device's best source with the vehicle's calibration
    undone and the readings in the body frame."""
    from pyulog import ULog  # imported here: a CSV user need not have it

    try:
        ulog = ULog(str(path))
    except Exception as e:  # pyulog raises bare Exceptions for broken files
        raise ValueError(f"{path}: not a readable ULog ({e})") from e
    _join_appended(ulog)
    params = ulog.initial_parameters
    found = [s for s in imu_streams(ulog) if len(s.ticks) > 1]
    imus = [s for s in found if "unusable" not in s.meta]
    if not imus:
        raise ValueError(f"{path}: no usable IMU topic (sensor_combined, vehicle_imu or sensor_gyro with "
                         "sensor_accel)" + "".join(f"; {s.name}: {s.meta['unusable']}" for s in found))
    # The fastest; at equal rates the one PX4 corrected itself.
    imu = max(imus, key=lambda s: (round(s.rate_hz, 1), not s.name.startswith("sensor_gyro"),
                                   s.name.startswith("sensor_combined")))
    imu_others = {s.name: s.meta.get("unusable", round(s.rate_hz, 2)) for s in found if s is not imu}
    mags = [s for s in mag_streams(ulog) if len(s.ticks) > 0]
    if not mags:
        raise ValueError(f"{path}: no magnetometer topic (sensor_mag, vehicle_magnetometer or "
                         "sensor_combined.magnetometer_ga)")
    raws = [s for s in mags if s.meta["kind"] == "raw"]
    # The prime device first: the one `load_log` gives without a device.
    prime = int(params.get("CAL_MAG_PRIME", 0))
    devices = sorted({s.device for s in mags if s.device is not None}, key=lambda d: (d != prime, d)) or [None]
    gps = _gps(ulog)
    out = []
    for dev in devices:
        candidates = [s for s in mags if s.device == dev]
        src = max(candidates, key=lambda s: (s.rate_hz, s.meta["kind"] == "raw"))
        cal = find_calibration(params, dev)
        info = {"format": "ulog", "device": dev, "mag_source": src.name, "mag_rate_hz": round(src.rate_hz, 2),
                "imu_source": imu.name, "imu_rate_hz": round(imu.rate_hz, 2),
                "imu_other_sources": imu_others,
                "other_sources": {s.name: round(s.rate_hz, 2) for s in candidates if s is not src},
                "calibration_parameters": None if cal is None else f"CAL_MAG{cal.index}",
                "units": "gauss (x100 to uT); timestamps us" + (", timestamp_sample" if src.name.startswith(
                    "sensor_mag") or "timestamp_sample" in src.name else "")}
        values = src.values
        if src.meta["kind"] == "vehicle":
            verdict = establish_applied(src, raws, cal)
            info["vehicle_calibration"] = verdict
            if verdict["applied"] == "px4":
                raw = cal.undo(values)
                values = raw @ cal.rotation.T
                info["undone"] = (f"CAL_MAG{cal.index} offsets, scales and off-diagonals; readings kept in the body "
                                  f"frame ({cal.rotation_from})")
                if cal.power_compensation:
                    info["not_undone"] = "power compensation (CAL_MAG_COMP_TYP != 0)"
            else:
                info["undone"] = "nothing (the readings are raw)"
        else:
            if cal is not None:
                values = values @ cal.rotation.T
                info["undone"] = f"nothing (raw); rotated into the body frame by {cal.rotation_from}"
            else:
                info["undone"] = "nothing (raw); no CAL_MAG parameters for the device: sensor frame taken as body frame"
        if "calibration" in imu.meta:
            info["imu_calibration"] = imu.meta["calibration"]
        if cal is not None:
            info["px4"] = cal
        if ulog.has_data_appended:
            info["appended"] = "data appended to the log (read)" + (
                "; it holds a hardfault dump (hardfault_plain): the autopilot crashed"
                if "hardfault_plain" in ulog.msg_info_multiple_dict else "")
        info["gps"] = gps
        out.append({"imu": imu, "mag": Stream(src.name, src.ticks, values, 1e-6, dev, dict(src.meta)), "info": info})
    return out


def _join_appended(ulog) -> None:
    """Data appended to a log (ULog's appended-data flag) that subscribes to
    a topic again: pyulog gives it as a second data set of the same topic
    and instance; joined here into one, in time order."""
    groups = {}
    for ds in ulog.data_list:
        groups.setdefault((ds.name, ds.multi_id), []).append(ds)
    for sets in groups.values():
        if len(sets) < 2:
            continue
        first = sets[0]
        keys = [k for k in first.data if all(k in ds.data for ds in sets)]
        data = {k: np.concatenate([ds.data[k] for ds in sets]) for k in keys}
        order = np.argsort(data["timestamp"], kind="stable")
        first.data = {k: v[order] for k, v in data.items()}
        for ds in sets[1:]:
            ulog.data_list.remove(ds)


def _gps(ulog):
    """First GPS fix in the log: lat, lon (deg), alt (m above MSL), UTC time
    (s since 1970), or None."""
    for ds in ulog.data_list:
        d = ds.data
        if ds.name not in ("vehicle_gps_position", "sensor_gps"):
            continue
        if "latitude_deg" in d:
            lat, lon, alt = d["latitude_deg"], d["longitude_deg"], d["altitude_msl_m"]
        elif "lat" in d:
            lat, lon, alt = d["lat"] * 1e-7, d["lon"] * 1e-7, d["alt"] * 1e-3
        else:
            continue
        fix = d.get("fix_type", np.full(len(lat), 3))
        ok = (fix >= 3) & (np.abs(lat) > 1e-6) & (np.abs(lon) > 1e-6)
        utc = d.get("time_utc_usec", np.zeros(len(lat)))
        if ok.any():
            i = int(np.argmax(ok))
            return {"lat": float(lat[i]), "lon": float(lon[i]), "alt_m": float(alt[i]),
                    "time_utc": float(utc[i]) * 1e-6 if utc[i] else None, "source": ds.name}
    return None
