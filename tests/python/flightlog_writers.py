"""Test logs in the flight-log formats, written from an ironcal Log.

DataFlash: a small writer of the format's FMT / IMU / MAG / PARM messages
(no public sample .bin is at hand), read back through pymavlink in the tests,
so the reader is tested against the real library. ULog: pyulog's writer, with
the message definitions of a shared PX4 log, and the two variants it does not
write (tagged logging messages, data appended after a cut) put in by hand.
ROS 1 and ROS 2 bags: rosbags' own writers and message classes.

Each writer stores what the format holds: time in integer µs (DataFlash) or
ns (ROS), DataFlash IMU float32 and MAG int16 milligauss. `quantized` gives
the log as a format holds it, so a CSV of the same data can be compared.
"""
from __future__ import annotations

import io
import pathlib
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


ULOG_TEMPLATE = pathlib.Path(__file__).resolve().parents[1] / "data" / "ulog" / "sample_log_small.ulg"
ULOG_DEVICES = {"gyro": 2424842, "accel": 2424842, "mag": 197388}  # device ids the writer gives


def px4_imu_raw(params: dict, gyr: np.ndarray, acc: np.ndarray) -> tuple:
    """Body-frame gyro and accelerometer readings as the sensors would give
    them before PX4's correction R·((raw − off)∘scale) with CAL_GYRO0 /
    CAL_ACC0: its inverse, written out here so that the reader's correction
    is checked against it (R from the reader's `sensor_rotation`, which the
    magnetometer tests check)."""
    from ironcal.logs import _px4

    out = []
    for kind, body in (("GYRO", gyr), ("ACC", acc)):
        g = lambda k, d=0.0: float(params.get(f"CAL_{kind}0_{k}", d))  # noqa: E731
        R, _ = _px4.sensor_rotation(params, kind, 0)
        scale = np.array([g("XSCALE", 1.0), g("YSCALE", 1.0), g("ZSCALE", 1.0)])
        out.append((body @ R) / scale + np.array([g("XOFF"), g("YOFF"), g("ZOFF")]))
    return out[0], out[1]


def write_ulog(path, log: ironcal.Log, params: dict | None = None, raw_imu: bool = False, combined_every: int = 1,
               tagged: tuple = (), append_at: float | None = None):
    """`log` as a PX4 ULog (pyulog's writer; the definitions of
    sample_log_small.ulg): the magnetometer as ``sensor_mag`` (raw, gauss,
    device ULOG_DEVICES["mag"], in the board frame rotated back by the board
    rotation), the IMU as ``sensor_combined`` (every combined_every-th IMU
    row) and, with raw_imu, as ``sensor_gyro`` / ``sensor_accel`` at every
    row, raw (`px4_imu_raw`). params are the log's parameters (CAL_MAG0,
    CAL_GYRO0, CAL_ACC0 IDs are set to the devices written). tagged:
    (µs, tag, text) tagged logging messages. append_at (s): the log cut
    there mid-message and the rest of its data appended, the way the format
    lets a process append to a log (flag bits with the offset where the
    appended data starts; a subscription for each topic again, then its
    data), with a hardfault dump (info message ``hardfault_plain``) first."""
    from pyulog import ULog
    from ironcal.logs import _px4

    u = ULog(str(ULOG_TEMPLATE))
    keep = {"sensor_combined", "sensor_mag"} | ({"sensor_gyro", "sensor_accel"} if raw_imu else set())
    u._data_list = [d for d in u.data_list if d.name in keep and d.multi_id == 0]
    p = {"CAL_MAG0_ID": ULOG_DEVICES["mag"], "CAL_MAG0_ROT": -1, "CAL_GYRO0_ID": ULOG_DEVICES["gyro"],
         "CAL_ACC0_ID": ULOG_DEVICES["accel"], "SENS_BOARD_ROT": 0}
    p.update(params or {})
    u._initial_parameters = p
    u._changed_parameters, u._logged_messages, u._logged_messages_tagged, u._dropouts = [], [], {}, []
    us = np.round((log.t - log.t[0]) * 1e6).astype(np.uint64) + np.uint64(1_000_000)
    imu = np.flatnonzero(~np.isnan(log.gyr[:, 0]))
    mag = np.flatnonzero(~np.isnan(log.mag[:, 0]))
    R_mag = _px4.find_calibration(p, ULOG_DEVICES["mag"]).rotation
    gyr_raw, acc_raw = px4_imu_raw(p, log.gyr[imu], log.acc[imu])
    f32 = lambda a: a.astype(np.float32)  # noqa: E731
    full = {}
    for d in u.data_list:
        if d.name == "sensor_combined":
            rows = imu[::combined_every]
            new = {"timestamp": us[rows]}
            for k in range(3):
                new[f"gyro_rad[{k}]"] = f32(log.gyr[rows, k])
                new[f"accelerometer_m_s2[{k}]"] = f32(log.acc[rows, k])
        elif d.name == "sensor_mag":
            rows = mag
            m = (log.mag[mag] @ R_mag) / 100.0  # body to the board's sensor frame, µT to gauss
            new = {"timestamp": us[rows], "timestamp_sample": us[rows], "device_id": ULOG_DEVICES["mag"]}
            new.update({a: f32(m[:, k]) for k, a in enumerate("xyz")})
        else:
            rows = imu
            raw = gyr_raw if d.name == "sensor_gyro" else acc_raw
            new = {"timestamp": us[rows], "timestamp_sample": us[rows],
                   "device_id": ULOG_DEVICES["gyro" if d.name == "sensor_gyro" else "accel"]}
            new.update({a: f32(raw[:, k]) for k, a in enumerate("xyz")})
        full[d.name] = {k: np.broadcast_to(new[k], len(rows)).astype(v.dtype) if k in new else
                        np.zeros(len(rows), dtype=v.dtype) for k, v in d.data.items()}

    def written(select):
        for d in u.data_list:
            ts = full[d.name]["timestamp"]
            d.data = {k: v[select(ts)] for k, v in full[d.name].items()}
        buf = io.BytesIO()
        u.write_ulog(buf)
        return buf.getvalue()

    cut = np.uint64(1 << 62) if append_at is None else us[0] + np.uint64(round(append_at * 1e6))
    header = written(lambda ts: np.zeros(len(ts), dtype=bool))
    before = written(lambda ts: ts < cut)[len(header):]
    after = written(lambda ts: ts >= cut)[len(header):]
    for t_us, tag, text in tagged:  # 'C': log level, tag, timestamp, text
        body = struct.pack("<BHQ", ord("6"), tag, int(t_us)) + text.encode()
        before += struct.pack("<HB", len(body), ord("C")) + body
    out = bytearray(header + before)
    if append_at is not None:
        out += after[:7]  # a data message cut short where the appended data begins
        # Flag bits follow the 16-byte file header: 3-byte message header,
        # compat[8], incompat[8] (bit 0 of incompat[0]: data appended), offsets[3].
        out[16 + 3 + 8] |= 1
        struct.pack_into("<Q", out, 16 + 3 + 16, len(out))
        key = b"char[24] hardfault_plain"
        body = struct.pack("<BB", 0, len(key)) + key + b"HARDFAULT: test dump\n"
        out += struct.pack("<HB", len(body), ord("M")) + body
        for d in u.data_list:  # 'A': multi id, message id, topic name
            body = struct.pack("<BH", d.multi_id, d.msg_id) + d.name.encode()
            out += struct.pack("<HB", len(body), ord("A")) + body
    out += after
    with open(path, "wb") as f:
        f.write(bytes(out))
