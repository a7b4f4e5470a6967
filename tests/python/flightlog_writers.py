"""Test logs in the flight-log formats, written from an ironcal Log.

DataFlash: a small writer of the format's FMT / IMU / MAG / PARM messages
(no public sample .bin is at hand), read back through pymavlink in the tests,
so the reader is tested against the real library. ROS 1 and ROS 2 bags:
rosbags' own writers and message classes.

Each writer stores what the format holds: time in integer µs (DataFlash) or
ns (ROS), DataFlash IMU float32 and MAG int16 milligauss. `quantized` gives
the log as a format holds it, so a CSV of the same data can be compared.
"""
from __future__ import annotations

import struct

import numpy as np

import ironcal

_FMT_TYPE = 0x80
_TYPES = {  # name: (type id, DataFlash format, columns)
    "FMT": (_FMT_TYPE, "BBnNZ", "Type,Length,Name,Format,Columns"),
    "PARM": (0x40, "QNf", "TimeUS,Name,Value"),
    "IMU": (0x41, "QBffffff", "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ"),
    "MAG": (0x42, "QBhhhhhhhhh", "TimeUS,I,MagX,MagY,MagZ,OfsX,OfsY,OfsZ,MOX,MOY,MOZ"),
}
_STRUCT = {"Q": "Q", "B": "B", "f": "f", "h": "h", "n": "4s", "N": "16s", "Z": "64s"}


def _pack(name, *values):
    tid, fmt, _ = _TYPES[name]
    vals = [v.encode() if isinstance(v, str) else v for v in values]
    return bytes([0xA3, 0x95, tid]) + struct.pack("<" + "".join(_STRUCT[c] for c in fmt), *vals)


def _length(name):
    return 3 + struct.calcsize("<" + "".join(_STRUCT[c] for c in _TYPES[name][1]))


def quantized(log: ironcal.Log) -> ironcal.Log:
    """The log as DataFlash holds it: t in whole µs from the first row,
    gyro and accelerometer float32, magnetometer whole milligauss."""
    us = np.round((log.t - log.t[0]) * 1e6).astype(np.int64)
    t = (us - us[0]).astype(np.float64) * 1e-6
    f32 = lambda a: a.astype(np.float32).astype(np.float64)  # noqa: E731
    mag = np.where(np.isnan(log.mag), np.nan, np.round(np.nan_to_num(log.mag) * 10.0)) * 0.1
    return ironcal.Log(t, f32(log.gyr), f32(log.acc), mag, log.ref_q)


def ros_quantized(log: ironcal.Log) -> ironcal.Log:
    """The log as a bag written by `write_ros` holds it: t in whole ns from
    the first row, the magnetometer in tesla (µT · 1e-6 · 1e6 is not always
    the same double)."""
    ns = np.round((log.t - log.t[0]) * 1e9).astype(np.int64)
    return ironcal.Log((ns - ns[0]).astype(np.float64) * 1e-9, log.gyr, log.acc, (log.mag * 1e-6) * 1e6, log.ref_q)


def write_dataflash(path, log: ironcal.Log, instances=(0,), ofs=None, mot=None, D=None, scale=1.0,
                    params=None, time_us=None, mags=None, truncate=0):
    """`log` (quantized first) as IMU instance 0 and MAG instance(s), the
    MAG readings corrected the way ArduPilot logs them: D·(scale·(raw +
    ofs)) + mot, rounded to whole mG, with OfsX / MOX logged beside them
    and COMPASS_DIA/ODI/SCALE in PARM. time_us overrides the rows' µs times;
    mags ({instance: (N, 3) µT}) gives an instance readings of its own;
    truncate cuts that many bytes off the end (a log cut off mid-message)."""
    q = quantized(log)
    us = np.round(q.t * 1e6).astype(np.int64) if time_us is None else np.asarray(time_us, dtype=np.int64)
    ofs = np.zeros(3) if ofs is None else np.asarray(ofs, dtype=float)
    mot = np.zeros(3) if mot is None else np.asarray(mot, dtype=float)
    D = np.eye(3) if D is None else np.asarray(D, dtype=float)
    out = bytearray()
    for name, (tid, fmt, cols) in _TYPES.items():
        out += _pack("FMT", tid, _length(name), name, fmt, cols)
    p = dict(params or {})
    for inst in instances:
        x = "" if inst == 0 else str(inst + 1)
        p.update({f"COMPASS_DIA{x}_X": D[0, 0], f"COMPASS_DIA{x}_Y": D[1, 1], f"COMPASS_DIA{x}_Z": D[2, 2],
                  f"COMPASS_ODI{x}_X": D[0, 1], f"COMPASS_ODI{x}_Y": D[0, 2], f"COMPASS_ODI{x}_Z": D[1, 2],
                  f"COMPASS_SCALE{x}": scale})
    for k, v in p.items():
        out += _pack("PARM", int(us[0]), k, float(v))
    has_imu = ~np.isnan(q.gyr[:, 0])
    has_mag = ~np.isnan(q.mag[:, 0])
    mg = {inst: np.round((q.mag if mags is None or inst not in mags else mags[inst]) * 10.0) for inst in instances}
    for i in range(len(us)):
        if has_imu[i]:
            out += _pack("IMU", int(us[i]), 0, *q.gyr[i], *q.acc[i])
        if has_mag[i]:
            for inst in instances:
                logged = D @ (scale * (mg[inst][i] + ofs)) + mot
                out += _pack("MAG", int(us[i]), inst, *np.round(logged).astype(int), *np.round(ofs).astype(int),
                             *np.round(mot).astype(int))
    with open(path, "wb") as f:
        f.write(bytes(out[:len(out) - truncate]))


def _ros_messages(log, typestore, ros1, frame="imu"):
    Imu = typestore.types["sensor_msgs/msg/Imu"]
    Mag = typestore.types["sensor_msgs/msg/MagneticField"]
    Header = typestore.types["std_msgs/msg/Header"]
    Time = typestore.types["builtin_interfaces/msg/Time"]
    Quat = typestore.types["geometry_msgs/msg/Quaternion"]
    Vec = typestore.types["geometry_msgs/msg/Vector3"]
    cov = np.zeros(9)
    header = (lambda st: Header(seq=0, stamp=st, frame_id=frame)) if ros1 else (  # noqa: E731
        lambda st: Header(stamp=st, frame_id=frame))
    ns = np.round((log.t - log.t[0]) * 1e9).astype(np.int64) + 1_600_000_000 * 1_000_000_000
    for i in range(len(ns)):
        stamp = Time(sec=int(ns[i] // 1_000_000_000), nanosec=int(ns[i] % 1_000_000_000))
        if not np.isnan(log.gyr[i, 0]):
            yield "imu", int(ns[i]), Imu(header=header(stamp),
                                         orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0), orientation_covariance=cov,
                                         angular_velocity=Vec(x=log.gyr[i, 0], y=log.gyr[i, 1], z=log.gyr[i, 2]),
                                         angular_velocity_covariance=cov,
                                         linear_acceleration=Vec(x=log.acc[i, 0], y=log.acc[i, 1], z=log.acc[i, 2]),
                                         linear_acceleration_covariance=cov)
        if not np.isnan(log.mag[i, 0]):
            m = log.mag[i] * 1e-6
            yield "mag", int(ns[i]), Mag(header=header(stamp),
                                         magnetic_field=Vec(x=m[0], y=m[1], z=m[2]), magnetic_field_covariance=cov)


def write_ros(path, log: ironcal.Log, version: int, storage: str = "sqlite3", imu_topic="/imu/data",
              mag_topic="/imu/mag"):
    """A ROS 1 bag (version 1) or ROS 2 bag directory (version 2; storage
    sqlite3 or mcap) with sensor_msgs Imu and MagneticField, stamped from
    1.6e9 s on."""
    from rosbags.typesys import Stores, get_typestore

    if version == 1:
        from rosbags.rosbag1 import Writer

        ts = get_typestore(Stores.ROS1_NOETIC)
        writer = Writer(path)
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        ts = get_typestore(Stores.ROS2_HUMBLE)
        writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP if storage == "mcap" else
                        StoragePlugin.SQLITE3)
    with writer:
        conns = {"imu": writer.add_connection(imu_topic, "sensor_msgs/msg/Imu", typestore=ts),
                 "mag": writer.add_connection(mag_topic, "sensor_msgs/msg/MagneticField", typestore=ts)}
        ser = ts.serialize_ros1 if version == 1 else ts.serialize_cdr
        for kind, ns, msg in _ros_messages(log, ts, version == 1):
            writer.write(conns[kind], ns, ser(msg, msg.__msgtype__))
