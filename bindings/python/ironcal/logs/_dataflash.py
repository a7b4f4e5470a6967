"""ArduPilot DataFlash (.bin), read with `pymavlink`'s DFReader.

``IMU`` (instance ``I``; ``GyrX…`` rad/s, ``AccX…`` m/s², body frame),
``MAG`` (instance ``I``; ``MagX…`` milligauss, body frame, as ArduPilot's
estimator gets it: ``Mag = D·(s·(raw + Ofs)) + MO``, with ``Ofs`` = ``OfsX…``
and ``MO`` = ``MOX…`` logged in the same message, ``D`` the symmetric matrix
of ``COMPASS_DIA*`` / ``COMPASS_ODI*`` and ``s`` ``COMPASS_SCALE*`` from
``PARM``), undone per instance so that ironcal calibrates ``raw``.
"""
from __future__ import annotations

import numpy as np

from ._streams import Stream

MILLIGAUSS = 0.1  # µT per mG


def suffix(instance: int) -> str:
    """ArduPilot's parameter suffix of a compass instance: "", "2", "3"."""
    return "" if instance == 0 else str(instance + 1)


def correction(params: dict, instance: int):
    """(D, s) of a compass instance from its parameters."""
    x = suffix(instance)
    g = lambda k, d: float(params.get(f"COMPASS_{k}", d))  # noqa: E731
    D = np.diag([g(f"DIA{x}_X", 1.0), g(f"DIA{x}_Y", 1.0), g(f"DIA{x}_Z", 1.0)])
    D[0, 1] = D[1, 0] = g(f"ODI{x}_X", 0.0)
    D[0, 2] = D[2, 0] = g(f"ODI{x}_Y", 0.0)
    D[1, 2] = D[2, 1] = g(f"ODI{x}_Z", 0.0)
    if not D.any():  # never set: ArduPilot treats all-zero diagonals as 1
        D = np.eye(3)
    s = g(f"SCALE{x}", 1.0) or 1.0
    return D, s


def apply(raw: np.ndarray, ofs: np.ndarray, mot: np.ndarray, D: np.ndarray, s: float) -> np.ndarray:
    """ArduPilot's correction of body-frame raw readings (N, 3), any unit."""
    return (s * (raw + ofs)) @ D.T + mot


def undo(logged: np.ndarray, ofs: np.ndarray, mot: np.ndarray, D: np.ndarray, s: float) -> np.ndarray:
    return (logged - mot) @ np.linalg.inv(D).T / s - ofs


def parameters(W: np.ndarray, V: np.ndarray, instance: int) -> dict:
    """ironcal's W, V as the instance's COMPASS_* parameters (mG):
    D·(raw + ofs) = W⁻¹·(raw − V) with D = W⁻¹, ofs = −V, scale 1. ironcal
    calibrates the readings with motor compensation undone, so the set turns
    it off (COMPASS_MOTCT 0, a setting shared by every instance)."""
    x = suffix(instance)
    D = np.linalg.inv(W)
    ofs = -np.asarray(V) / MILLIGAUSS
    p = {}
    for i, a in enumerate("XYZ"):
        p[f"COMPASS_OFS{x}_{a}"] = float(ofs[i])
        p[f"COMPASS_DIA{x}_{a}"] = float(D[i, i])
    p[f"COMPASS_ODI{x}_X"], p[f"COMPASS_ODI{x}_Y"], p[f"COMPASS_ODI{x}_Z"] = float(D[0, 1]), float(D[0, 2]), float(D[1, 2])
    p[f"COMPASS_SCALE{x}"] = 1.0
    p["COMPASS_MOTCT"] = 0
    return p


# struct codes of pymavlink's DFFormat.msg_struct as NumPy types.
_NUMPY = {"b": "i1", "B": "u1", "h": "<i2", "H": "<u2", "i": "<i4", "I": "<u4", "q": "<i8", "Q": "<u8",
          "f": "<f4", "d": "<f8", "4s": "S4", "16s": "S16", "64s": "S64", "64s_": "S64"}


def _dtype(fmt) -> np.dtype:
    """A NumPy record type for one message of pymavlink's DFFormat."""
    import re

    codes = re.findall(r"\d*[a-zA-Z]", fmt.msg_struct.lstrip("<"))
    if len(codes) != len(fmt.columns) or any(c not in _NUMPY for c in codes):
        raise ValueError(f"DataFlash {fmt.name}: format {fmt.format!r} not readable in bulk")
    return np.dtype([(c, _NUMPY[k]) for c, k in zip(fmt.columns, codes)])


def _table(df, name: str):
    """Every `name` message as a NumPy record array, in file order, from
    pymavlink's index (its offsets per message type) and its formats, with
    its multipliers applied; None if the log has none. Reading message by
    message through pymavlink costs ~100 µs each, an hour of IMU and
    magnetometer minutes."""
    mtype = df.name_to_id.get(name)
    if mtype is None or not df.offsets[mtype]:
        return None
    fmt = df.formats[mtype]
    dt = _dtype(fmt)
    offs = np.asarray(df.offsets[mtype], dtype=np.int64) + 3  # after the 3-byte header
    offs = offs[offs + dt.itemsize <= df.data_len]  # a message cut off at the end of the file
    buf = np.frombuffer(df.data_map, dtype=np.uint8)
    rec = buf[offs[:, None] + np.arange(dt.itemsize)].view(dt).ravel()
    out = {}
    for col, mult in zip(fmt.columns, fmt.msg_mults):
        v = rec[col]
        out[col] = v * mult if mult is not None and v.dtype.kind in "iuf" else v
    return out


def _reader(path: str):
    """pymavlink's binary reader (its index of offsets per message type and
    its formats), without its clock search: ironcal takes each message's
    TimeUS itself, and in a log without GPS that search parses every
    message one by one (8 s for 5 minutes of IMU and magnetometer)."""
    from pymavlink import DFReader

    class IndexOnly(DFReader.DFReader_binary):
        def init_clock(self):
            self.clock = DFReader.DFReaderClock_usec()

    return IndexOnly(path, zero_time_base=True)


def read(path: str) -> list:
    try:
        df = _reader(str(path))
    except Exception as e:  # DFReader raises whatever its parsing hits
        raise ValueError(f"{path}: not a readable DataFlash log ({e})") from e
    params: dict = {}
    parm = _table(df, "PARM")
    if parm is not None:
        for k, v in zip(parm["Name"], parm["Value"]):
            params.setdefault(k.split(b"\0")[0].decode("ascii", "replace"), float(v))  # the value at the start
    imu, mag = {}, {}
    for name, cols, into in (("IMU", ("GyrX", "GyrY", "GyrZ", "AccX", "AccY", "AccZ"), imu),
                             ("MAG", ("MagX", "MagY", "MagZ", "OfsX", "OfsY", "OfsZ", "MOX", "MOY", "MOZ"), mag)):
        tab = _table(df, name)
        if tab is None:
            continue
        missing = [c for c in ("TimeUS",) + cols if c not in tab]
        if missing:
            raise ValueError(f"{path}: {name} messages without {', '.join(missing)}")
        inst = tab["I"].astype(int) if "I" in tab else np.zeros(len(tab["TimeUS"]), dtype=int)
        for i in np.unique(inst):
            sel = inst == i
            into[int(i)] = (tab["TimeUS"][sel].astype(np.int64),
                            np.column_stack([tab[c][sel].astype(np.float64) for c in cols]))
    if not imu:
        raise ValueError(f"{path}: no IMU messages")
    if not mag:
        raise ValueError(f"{path}: no MAG messages")
    i0 = min(imu)
    imu_stream = Stream(f"IMU[{i0}]", imu[i0][0], imu[i0][1], 1e-6, i0)
    out = []
    for inst in sorted(mag):
        ticks, b = mag[inst]
        D, s = correction(params, inst)
        logged, ofs, mot = b[:, 0:3], b[:, 3:6], b[:, 6:9]
        raw = undo(logged, ofs, mot, D, s) * MILLIGAUSS
        x = suffix(inst)
        undone = []
        if np.any(ofs):
            undone.append("offsets OfsX/Y/Z")
        if np.any(mot):
            undone.append("motor compensation MOX/Y/Z")
        if not np.array_equal(D, np.eye(3)):
            undone.append(f"COMPASS_DIA{x}/ODI{x}")
        if s != 1.0:
            undone.append(f"COMPASS_SCALE{x}")
        stream = Stream(f"MAG[{inst}]", ticks, raw, 1e-6, inst)
        info = {"format": "dataflash", "device": inst, "mag_source": stream.name, "mag_rate_hz": round(stream.rate_hz, 2),
                "imu_source": imu_stream.name, "imu_rate_hz": round(imu_stream.rate_hz, 2),
                "other_sources": {f"IMU[{k}]": None for k in imu if k != i0},
                "calibration_parameters": f"COMPASS_*{x}", "units": "milligauss (x0.1 to uT); TimeUS us",
                "undone": ", ".join(undone) if undone else "nothing (no offsets, scale or motor compensation applied)",
                "dev_id": params.get(f"COMPASS_DEV_ID{x}"), "gps": None,
                "ardupilot": {"instance": inst, "D": D, "scale": s, "ofs_mG": ofs, "mot_mG": mot,
                              "logged_mG": logged}}
        out.append({"imu": imu_stream, "mag": stream, "info": info})
    return out
