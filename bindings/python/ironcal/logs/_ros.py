"""ROS 1 and ROS 2 bags (sqlite3 and MCAP), read with `rosbags`' AnyReader.

``sensor_msgs/Imu`` (``angular_velocity`` rad/s, ``linear_acceleration``
m/s²) and ``sensor_msgs/MagneticField`` (tesla), each reading at its
``header.stamp``. Topics are given (``{"imu": TOPIC, "mag": TOPIC or
[TOPICS]}``) or found by message type: the IMU topic with the most messages,
every magnetometer topic (one log each, the device named by its topic).
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ._streams import Stream

IMU_TYPES = ("sensor_msgs/msg/Imu", "sensor_msgs/Imu")
MAG_TYPES = ("sensor_msgs/msg/MagneticField", "sensor_msgs/MagneticField")
TESLA = 1e6  # µT per T


def _bag_path(path: str, fmt: str) -> Path:
    p = Path(path)
    # A ROS 2 bag is its directory; given its .db3 / .mcap file, its folder.
    return p.parent if fmt == "ros2" and p.is_file() else p


def _open(bag: Path):
    from rosbags.highlevel import AnyReader

    reader = AnyReader([bag])
    reader.open()
    return reader


def read(path: str, fmt: str, topics: dict, jobs: int = 1) -> list:
    """jobs > 1: a long bag is deserialized in that many processes, each a
    stretch of its time (rosbags' per-message deserialization is ~80 % of
    the read)."""
    unknown = set(topics) - {"imu", "mag"}
    if unknown:
        raise ValueError(f"topics takes 'imu' and 'mag' (got {', '.join(sorted(unknown))})")
    bag = _bag_path(os.fspath(path), fmt)
    try:
        reader = _open(bag)
    except Exception as e:  # rosbags raises its own errors for broken bags
        raise ValueError(f"{path}: not a readable ROS bag ({e})") from e
    try:
        imu_topic, mag_topics, counts = _choose(reader, topics)
        total = sum(c.msgcount for c in reader.connections if c.topic in {imu_topic, *mag_topics})
        if jobs > 1 and total > _PARALLEL_FROM:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            # integer ns (a float at 1.6e18 ns is 256 ns coarse)
            lo, hi = int(reader.start_time), int(reader.end_time) + 1
            edges = [lo + (hi - lo) * k // jobs for k in range(jobs + 1)]
            spans = [(bag, imu_topic, mag_topics, a, b) for a, b in zip(edges[:-1], edges[1:])]
            # The first stretch here, with the reader already open; the others
            # in forked processes, which inherit it (see _collect_span).
            global _INHERITED
            _INHERITED = reader
            try:
                with ProcessPoolExecutor(jobs - 1, mp_context=multiprocessing.get_context("fork")) as ex:
                    rest = ex.map(_collect_span, spans[1:])
                    parts = [_collect(reader, imu_topic, mag_topics, edges[0], edges[1])] + list(rest)
            finally:
                _INHERITED = None
        else:
            parts = [_collect(reader, imu_topic, mag_topics, None, None)]
    finally:
        reader.close()
    return _assemble(parts, path, fmt, imu_topic, mag_topics, counts)


_PARALLEL_FROM = 200_000  # messages; below, starting processes costs more than it saves


def _pick(reader, types, given, what):
    conns = [c for c in reader.connections if c.msgtype in types]
    if given is not None:
        names = [given] if isinstance(given, str) else list(given)
        chosen = [c for c in reader.connections if c.topic in names]
        missing = set(names) - {c.topic for c in chosen}
        if missing:
            raise ValueError(f"no {what} topic {', '.join(sorted(missing))} (topics of that type: "
                             f"{', '.join(sorted({c.topic for c in conns})) or 'none'})")
        bad = [c.topic for c in chosen if c.msgtype not in types]
        if bad:
            raise ValueError(f"topic {', '.join(bad)} is not a {types[0]}")
        return chosen
    if not conns:
        raise ValueError(f"no {types[0]} topic in the bag")
    return conns


def _choose(reader, topics):
    imu_conns = _pick(reader, IMU_TYPES, topics.get("imu"), "IMU")
    counts = {}
    for c in imu_conns:
        counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
    imu_topic = max(counts, key=counts.get) if topics.get("imu") is None else topics["imu"]
    mag_topics = sorted({c.topic for c in _pick(reader, MAG_TYPES, topics.get("mag"), "magnetometer")})
    return imu_topic, mag_topics, counts


_INHERITED = None  # the parent's open reader, seen by the processes forked from it


def _collect_span(args):
    bag, imu_topic, mag_topics, start, stop = args
    reader = _inherited_ros1(bag)
    if reader is None:
        reader = _open(bag)
    try:
        return _collect(reader, imu_topic, mag_topics, start, stop)
    finally:
        reader.close()


def _inherited_ros1(bag):
    """The parent's reader of a ROS 1 bag with a file handle of this
    process's own (a forked process shares the parent's file offset):
    opening a ROS 1 bag reads its whole index, ~2 s an hour. None for
    ROS 2 (an SQLite connection must not cross a fork) or when rosbags
    keeps its state otherwise than this expects: then the bag is opened."""
    r = _INHERITED
    if r is None or r.is2 or len(r.readers) != 1 or not hasattr(r.readers[0], "bio"):
        return None
    inner = r.readers[0]
    if Path(inner.path) != Path(bag) or getattr(inner, "current_chunk", (-1,))[0] != -1:
        return None
    inner.bio = open(inner.path, "rb")
    return r


def _collect(reader, imu_topic, mag_topics, start, stop):
    """(imu ticks, imu values, {topic: [ticks, values µT·1e-6, n]}, stamps
    missing) of the messages recorded in [start, stop) (None: all)."""
    imu_conns = [c for c in reader.connections if c.topic == imu_topic]
    mag_conns = [c for c in reader.connections if c.topic in mag_topics]
    # Arrays sized from the bag's message counts (grown if an index
    # undercounts), filled in place.
    imu_t = np.zeros(max(sum(c.msgcount for c in imu_conns), 1), dtype=np.int64)
    imu_v = np.zeros((len(imu_t), 6))
    mags = {}
    for tp in mag_topics:
        n = max(sum(c.msgcount for c in mag_conns if c.topic == tp), 1)
        mags[tp] = [np.zeros(n, dtype=np.int64), np.zeros((n, 3)), 0]
    i = 0
    stamp_zero = 0
    deserialize = reader.deserialize
    for conn, bag_time, raw in reader.messages(connections=imu_conns + mag_conns, start=start, stop=stop):
        msg = deserialize(raw, conn.msgtype)
        st = msg.header.stamp
        ns = st.sec * 1_000_000_000 + st.nanosec
        if ns == 0:  # no stamp: the time it was recorded
            ns, stamp_zero = bag_time, stamp_zero + 1
        if conn.msgtype in IMU_TYPES:
            w, a = msg.angular_velocity, msg.linear_acceleration
            if i == len(imu_t):
                imu_t, imu_v = np.resize(imu_t, 2 * i), np.resize(imu_v, (2 * i, 6))
            imu_t[i] = ns
            imu_v[i] = (w.x, w.y, w.z, a.x, a.y, a.z)
            i += 1
        else:
            f = msg.magnetic_field
            m = mags[conn.topic]
            if m[2] == len(m[0]):
                m[0], m[1] = np.resize(m[0], 2 * m[2]), np.resize(m[1], (2 * m[2], 3))
            m[0][m[2]] = ns
            m[1][m[2]] = (f.x, f.y, f.z)
            m[2] += 1
    return imu_t[:i], imu_v[:i], {tp: (m[0][:m[2]], m[1][:m[2]]) for tp, m in mags.items()}, stamp_zero


def _assemble(parts, path, fmt, imu_topic, mag_topics, counts):
    imu_t = np.concatenate([p[0] for p in parts])
    if len(imu_t) == 0:
        raise ValueError(f"{path}: no messages on {imu_topic}")
    imu = _sorted(Stream(imu_topic, imu_t, np.concatenate([p[1] for p in parts]), 1e-9))
    stamp_zero = sum(p[3] for p in parts)
    out = []
    for topic in mag_topics:
        t = np.concatenate([p[2][topic][0] for p in parts])
        if len(t) == 0:
            continue
        mag = _sorted(Stream(topic, t, np.concatenate([p[2][topic][1] for p in parts]) * TESLA, 1e-9))
        info = {"format": fmt, "device": topic, "mag_source": topic, "mag_rate_hz": round(mag.rate_hz, 2),
                "imu_source": imu_topic, "imu_rate_hz": round(imu.rate_hz, 2),
                "other_sources": {t2: k for t2, k in counts.items() if t2 != imu_topic},
                "calibration_parameters": None, "units": "tesla (x1e6 to uT); header.stamp ns",
                "undone": "nothing (ROS messages carry what the driver published)",
                "stamps_missing": stamp_zero, "gps": None}
        out.append({"imu": imu, "mag": mag, "info": info})
    if not out:
        raise ValueError(f"{path}: no messages on {', '.join(mag_topics)}")
    return out


def _sorted(s: Stream) -> Stream:
    # Bags are in recording order; header stamps may interleave differently.
    order = np.argsort(s.ticks, kind="stable")
    return Stream(s.name, s.ticks[order], s.values[order], s.tick, s.device, s.meta)
