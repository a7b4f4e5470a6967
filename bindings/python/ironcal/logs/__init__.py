"""Flight logs as they come off the vehicle, read with the libraries made for
them: PX4 ULog (`pyulog`), ArduPilot DataFlash (`pymavlink`'s DFReader), ROS 1
and ROS 2 bags (`rosbags`), and ironcal's CSV (`ironcal.load_csv`).

`load_logs` gives one `ironcal.Log` per magnetometer (each device calibrated
on its own); `load_log` one of them. The format is found from the file's
first bytes, not its name. A flight log's ``Log.info`` says which topics were
used, at what rate, what the vehicle had applied to the magnetometer and was
undone (ironcal calibrates raw readings), the first GPS fix, and readings
taken out (non-finite, time not increasing) with their counts.
"""
from __future__ import annotations

import os
from typing import Optional, Union

FORMATS = ("csv", "ulog", "dataflash", "ros1", "ros2")

_MAGIC = [
    (b"ULog\x01\x12\x35", "ulog"),
    (b"\xa3\x95", "dataflash"),
    (b"#ROSBAG V2.0", "ros1"),
    (b"SQLite format 3\x00", "ros2"),
    (b"\x89MCAP", "ros2"),
]


# A file named as a flight log whose content is not one is refused by name:
# read as a CSV it would be "binary data, not a CSV log", which hides what
# is wrong with it.
_FLIGHT_LOG_NAMES = {".ulg": "a PX4 ULog", ".bin": "an ArduPilot DataFlash log", ".bag": "a ROS 1 bag",
                     ".db3": "a ROS 2 bag (sqlite3)", ".mcap": "a ROS 2 bag (MCAP)"}


def detect_format(path: Union[str, os.PathLike]) -> str:
    """"csv", "ulog", "dataflash", "ros1" or "ros2", from the content (a ROS 2
    bag is a directory with metadata.yaml, or its .db3 / .mcap file).
    ValueError for a file named as a flight log (.ulg, .bin, .bag, .db3,
    .mcap) that does not begin with that format's header."""
    p = os.fspath(path)
    if os.path.isdir(p):
        if os.path.exists(os.path.join(p, "metadata.yaml")):
            return "ros2"
        raise ValueError(f"{p}: a directory that is not a ROS 2 bag (no metadata.yaml)")
    try:
        with open(p, "rb") as f:
            head = f.read(16)
    except OSError as e:
        raise ValueError(f"{p}: cannot read ({e.strerror})") from e
    for magic, name in _MAGIC:
        if head.startswith(magic):
            return name
    ext = os.path.splitext(p)[1].lower()
    if ext in _FLIGHT_LOG_NAMES:
        what = "it is empty" if not head else "it does not begin with that format's header"
        raise ValueError(f"{p}: named as {_FLIGHT_LOG_NAMES[ext]} ('{ext}'), but {what}"
                         " (a damaged or incomplete copy, or another kind of file?)")
    return "csv"


def load_logs(path: Union[str, os.PathLike], format: Optional[str] = None, topics: Optional[dict] = None,
              jobs: Optional[int] = None, **csv_options) -> list:
    """Every magnetometer of a log, each as an `ironcal.Log` with the IMU rows
    merged in (t in s from the log's first used reading; ``info["t0"]`` is
    that reading's time in the format's tick).

    format: one of FORMATS (default: from the content). topics: ROS bags —
    {"imu": TOPIC, "mag": TOPIC or [TOPICS]} (default: found by message type).
    jobs: ROS bags — processes that deserialize a long bag (default: the
    cores this process may use; 1 inside a worker that has one core).
    csv_options: `ironcal.load_csv`'s (columns, units, unit_check)."""
    from .. import Log, load_csv

    fmt = format or detect_format(path)
    if fmt not in FORMATS:
        raise ValueError(f"format must be one of {FORMATS} (got {fmt!r})")
    if fmt == "csv":
        log = load_csv(os.fspath(path), **csv_options)
        log.info.update({"format": "csv", "device": None})
        return [log]
    if csv_options:
        raise ValueError(f"{', '.join(csv_options)}: CSV options, not for a {fmt} log")
    if fmt == "ulog":
        from . import _ulog as reader
        entries = reader.read(path)
    elif fmt == "dataflash":
        from . import _dataflash as reader
        entries = reader.read(path)
    else:
        from . import _ros as reader
        if jobs is None:
            jobs = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        entries = reader.read(path, fmt, topics or {}, max(1, int(jobs)))
    from ._streams import merge

    logs = []
    for e in entries:
        rows = merge(e["imu"], e["mag"])
        info = dict(e["info"])
        info.update({"path": os.fspath(path), "t0": rows["t0"], "skipped": rows["skipped"]})
        logs.append(Log(rows["t"], rows["gyr"], rows["acc"], rows["mag"], info=info))
    return logs


def load_log(path: Union[str, os.PathLike], device: Optional[int] = None, **options):
    """One magnetometer's log: ``device`` (device id or instance, as
    ``Log.info["device"]``), else the first of `load_logs`."""
    logs = load_logs(path, **options)
    if device is None:
        return logs[0]
    for log in logs:
        if log.info.get("device") == device:
            return log
    raise ValueError(f"{os.fspath(path)}: no magnetometer {device} (there are "
                     f"{', '.join(str(x.info.get('device')) for x in logs)})")
